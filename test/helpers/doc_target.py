"""A free-running protocol version 1 target written from docs/udp_protocol.md alone.

On purpose it uses nothing of iso_daq_bridge (its own struct layouts, its own rules): it is
what a target implementer builds from the page, so a test against it checks the page and
the bridge together. It has no watchdog of its own, so whatever zeroes its outputs came
from the bridge.

Rules kept ("What a target does"): apply an answer only if it answers a newer sample than
the last one applied, except SAFE, applied whatever it answers; zero on SAFE, WATCHDOG or
BIAS; applied at the next sample clock (zero-order hold).
"""
from __future__ import annotations

import math
import socket
import struct
import threading
import time

SENSOR_HEADER = struct.Struct('<4sHHIHHQQ')      # magic, version, flags, session, c, 0, seq, t
COMMAND_HEADER = struct.Struct('<4sHHIHHQQ')     # magic, version, flags, session, m, 0, seq, n
SAFE, WATCHDOG, BIAS, FINAL = 0x0001, 0x0002, 0x0004, 0x0010


class DocumentTarget:
    """Sends `inputs` channels per sample at rate_hz on an absolute schedule to 127.0.0.1:port:
    a sine of force_amplitude_v at force_hz on the first six (the leg forces), zeros on the
    rest; keeps per tick the outputs it holds and the flags of the answer applied."""

    def __init__(self, port: int, rate_hz: float, inputs: int = 18, outputs: int = 6,
                 force_amplitude_v: float = 0.2, force_hz: float = 20.0, session: int = 7,
                 jump_at: int | None = None, jump_by: int = 0):
        self.address = ('127.0.0.1', int(port))
        self.rate_hz, self.inputs, self.outputs = float(rate_hz), int(inputs), int(outputs)
        self.amplitude, self.force_hz, self.session = force_amplitude_v, force_hz, session
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(('127.0.0.1', 0))
        self.sock.setblocking(False)
        self.held = []            # per tick: the outputs held, V
        self.flags = []           # per tick: flags of the newest answer applied
        self.finals = []          # ticks at which a SAFE|FINAL answer was applied
        self.answers = {}         # sequence -> (flags, values) of the first answer to it
        # From tick jump_at on the sequence runs jump_by ahead (a target that jumped).
        self.jump_at, self.jump_by = jump_at, int(jump_by)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self) -> 'DocumentTarget':
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)
        self.sock.close()

    def sequence(self, n: int) -> int:
        """The sequence sent at tick n."""
        return n + (self.jump_by if self.jump_at is not None and n >= self.jump_at else 0)

    def _frame(self, n: int) -> bytes:
        t = n / self.rate_hz
        n = self.sequence(n)
        values = [self.amplitude * math.sin(2 * math.pi * self.force_hz * t)] * 6 \
            + [0.0] * (self.inputs - 6)
        return SENSOR_HEADER.pack(b'ISOS', 1, 0, self.session, self.inputs, 0, n,
                                  round(n * 1e9 / self.rate_hz)) \
            + struct.pack(f'<{self.inputs}f', *values)

    def _answers(self):
        while True:
            try:
                data = self.sock.recv(2048)
            except BlockingIOError:
                return
            if len(data) != 32 + 4 * self.outputs:
                continue
            magic, _version, flags, session, m, _res, answered, _count = \
                COMMAND_HEADER.unpack_from(data)
            if magic != b'ISOC' or session != self.session or m != self.outputs:
                continue
            yield flags, answered, struct.unpack_from(f'<{self.outputs}f', data, 32)

    def _run(self) -> None:
        period = 1.0 / self.rate_hz
        start = time.monotonic()
        held, flags, newest = [0.0] * self.outputs, 0, -1
        n = 0
        while not self._stop.is_set():
            delay = start + n * period - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            for answer_flags, answered, values in self._answers():
                if not answer_flags & FINAL:
                    self.answers.setdefault(answered, (answer_flags, values))
                if answer_flags & SAFE:                 # SAFE wins, whatever it answers
                    held, flags = [0.0] * self.outputs, answer_flags
                    newest = max(newest, answered)
                    if answer_flags & FINAL:
                        self.finals.append(n)
                elif answered > newest:
                    newest, flags = answered, answer_flags
                    held = [0.0] * self.outputs if answer_flags & (WATCHDOG | BIAS) \
                        else list(values)
            self.held.append(held)
            self.flags.append(flags)
            self.sock.sendto(self._frame(n), self.address)
            n += 1
