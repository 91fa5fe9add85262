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

__all__ = ['BACKENDS', 'BackendError', 'OutputSender']

BACKENDS = ('udp', 'nidaqmx')


class BackendError(RuntimeError):
    """A backend that cannot start or run; the message says what to do."""


class OutputSender:
    """Sends a bridge's command frames through its backend and numbers them (the frame's
    command_counter: frames sent since start)."""

    def __init__(self, backend):
        self.backend = backend
        self.sent = 0

    def send(self, outputs) -> bool:
        """Send every Output; True if the last one left."""
        ok = False
        for out in outputs:
            ok = self.backend.write(out, self.sent)
            if ok:
                self.sent += 1
        return ok
