"""UDP backend: sensor frames from a real-time target, command frames back (protocol.py).

Binds bind_address:port (127.0.0.1 by default). Commands go to target_address:target_port
if both are set, else to the address the last valid sensor frame came from. Arrival times
are the kernel's receive stamps (SO_TIMESTAMPNS, CLOCK_REALTIME ns) where available.
"""

from __future__ import annotations

import select
import socket
import struct
import time

from .. import protocol
from . import BackendError

__all__ = ['UdpBackend']

_SO_TIMESTAMPNS = getattr(socket, 'SO_TIMESTAMPNS', 35)
_SCM_TIMESTAMPNS = _SO_TIMESTAMPNS
_TIMESPEC = struct.Struct('@ll')
_MAX_DATAGRAM = 65535
_MAX_BATCH = 256          # datagrams drained per poll before returning to the ROS side


class UdpBackend:
    #: An open one can be handed to the loop process (its socket is inherited).
    crosses_open = True

    def __init__(self, channel_count: int, bind_address: str = '127.0.0.1', port: int = 0,
                 target_address: str = '', target_port: int = 0):
        self.channel_count = int(channel_count)
        self.bind_address = bind_address
        self.port = int(port)
        self.target = (target_address, int(target_port)) if target_address and target_port \
            else None
        self.reply_to = self.target
        self.sock = None
        self._timestamps = False
        self.busy_poll_s = 0.0        # see poll()
        self.period_s = 0.0           # the sample period, where known: see poll()
        self.max_batch = _MAX_BATCH   # datagrams read per poll at most
        self._last_arrival_ns = 0     # the newest frame's arrival, CLOCK_REALTIME ns

    def open(self) -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 * 1024 * 1024)
            sock.bind((self.bind_address, self.port))
        except OSError as exc:
            sock.close()
            raise BackendError(f'udp: cannot bind {self.bind_address}:{self.port} '
                               f'({exc.strerror}); is another bridge running on that port?') \
                from None
        try:
            sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
            self._timestamps = True
        except OSError:
            self._timestamps = False
        sock.setblocking(False)
        self.sock = sock
        self.port = sock.getsockname()[1]

    def fileno(self) -> int:
        return self.sock.fileno()

    # An open backend crosses into the loop process (core/loop_process.py) as its socket's
    # descriptor number, which that process inherits: the port stays bound throughout.
    def __getstate__(self):
        state = dict(self.__dict__)
        state['sock'] = None if self.sock is None else self.sock.fileno()
        return state

    def __setstate__(self, state):
        fd = state.pop('sock')
        self.__dict__.update(state)
        self.sock = None if fd is None else socket.socket(fileno=fd)

    def describe(self) -> str:
        target = f'{self.target[0]}:{self.target[1]}' if self.target else 'the sender'
        return f'udp {self.bind_address}:{self.port}, commands to {target}'

    def _recv(self):
        if self._timestamps:
            data, ancdata, _flags, address = self.sock.recvmsg(_MAX_DATAGRAM, 64)
            for level, kind, payload in ancdata:
                if level == socket.SOL_SOCKET and kind == _SCM_TIMESTAMPNS:
                    sec, nsec = _TIMESPEC.unpack_from(payload)
                    return data, address, sec * 1_000_000_000 + nsec
            return data, address, time.time_ns()
        data, address = self.sock.recvfrom(_MAX_DATAGRAM)
        return data, address, time.time_ns()

    def poll(self, timeout_s: float):
        """Frames that arrived, waiting up to timeout_s for the first. With busy_poll_s set,
        the socket is polled without sleeping for up to busy_poll_s: a thread that sleeps
        in select() takes tens of microseconds to wake when the datagram comes, a spinning
        one a few, at the cost of a busy core while it spins. Where the period is known
        (period_s), the spin waits for the next frame's due time (the newest frame's
        arrival + one period): the loop sleeps in select() until busy_poll_s before it and
        spins from there to busy_poll_s after it: at 1 kHz with 100 us it spins about a
        tenth of the time (a frame on time ends the spin); at 10 kHz the window covers the
        whole wait. A frame that comes before the window still wakes select()."""
        spin = min(self.busy_poll_s, timeout_s)
        if spin > 0 and self.period_s > 0 and self._last_arrival_ns:
            opens_s = (self._last_arrival_ns - time.time_ns()) / 1e9 + self.period_s - spin
            if opens_s > 0:
                sleep = min(opens_s, timeout_s)
                if select.select([self.sock], [], [], sleep)[0]:
                    return self._read_all()
                timeout_s -= sleep
            spin = min(2 * spin, timeout_s)
        if spin > 0:
            end = time.perf_counter() + spin
            items = self._read_all()
            while not items and time.perf_counter() < end:
                items = self._read_all()
            if items:
                return items
            timeout_s -= spin
        ready, _, _ = select.select([self.sock], [], [], max(0.0, timeout_s))
        if not ready:
            return []
        return self._read_all()

    def _read_all(self):
        items = []
        for _ in range(self.max_batch):
            try:
                data, address, arrival_ns = self._recv()
            except BlockingIOError:
                break
            except OSError:      # e.g. ICMP port unreachable reported on a later recv
                continue
            try:
                frame = protocol.decode_sensor(data, self.channel_count)
            except protocol.ProtocolError as exc:
                items.append((exc.reason, arrival_ns))
                continue
            if self.target is None:
                self.reply_to = address
            items.append((frame, arrival_ns))
            self._last_arrival_ns = arrival_ns
        return items

    def write(self, output, counter: int) -> bool:
        """Send one command frame; False if there is nowhere to send it yet."""
        if self.reply_to is None:
            return False
        data = protocol.encode_command(output.answered_sequence, output.volts,
                                       output.session, output.flags, counter, output.version)
        try:
            self.sock.sendto(data, self.reply_to)
        except OSError:
            return False
        return True

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None
