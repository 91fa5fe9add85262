"""Sources of sensor frames and sinks of output voltages for the bridge.

A backend has
    open()                  acquire the resource; BackendError with a clear message if not
    poll(timeout_s)         -> list of (SensorFrame, arrival_ns) or (reason str, arrival_ns)
                               for a frame it had to drop; waits at most timeout_s
    write(output, counter)  send one Output (answered sequence, session, volts, flags)
    close()
    describe()              one line for logs and diagnostics
"""

from __future__ import annotations

__all__ = ['BACKENDS', 'BackendError']

BACKENDS = ('udp', 'nidaqmx')


class BackendError(RuntimeError):
    """A backend that cannot start or run; the message says what to do."""
