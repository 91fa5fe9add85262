"""The bridge as the in-process loop's hardware side (core/loop.py's LoopIO). No ROS.

wait() polls the backend (the UDP socket, or the NI boards' sample clock), runs every frame
through the BridgeEngine (stream checks, calibration, bias window, watchdog; the engine's
own answers, such as zeros during the bias window, leave at once) and returns the samples
for the loop; write() answers the very frame it read, by (session, sequence), through the
engine's command checks and output limits.
"""

from __future__ import annotations

import time

import numpy as np

from iso_controller.core.loop import LoopSample, SampleBlock, Written

from . import protocol
from .backends import OutputSender
from .bridge_core import BridgeEngine

#: Answers that put zero at the outputs (docs/udp_protocol.md).
_ZEROING = protocol.FLAG_SAFE | protocol.FLAG_WATCHDOG | protocol.FLAG_BIAS

__all__ = ['BridgeLoopIO', 'bridge_loop_io']

#: Older frames of a wake-up from which they cross as one SampleBlock (BridgeLoopIO's
#: block_from): fewer take the frame-by-frame path, as cheap for so few.
BLOCK_FROM = 8


class BridgeLoopIO:
    def __init__(self, engine: BridgeEngine, backend, sender: OutputSender | None = None,
                 block_from: int = BLOCK_FROM):
        self.engine = engine
        self.block_from = int(block_from)
        self.backend = backend
        self.sender = sender or OutputSender(backend)
        self.sample_rate_hz = float(engine.config.sample_rate_hz)

    def wait(self, timeout_s: float) -> list[LoopSample]:
        items = self.backend.poll(timeout_s)
        if not items:
            return []
        engine, samples = self.engine, []
        now = time.monotonic()
        # The loop answers the newest frame at once: the engine's watchdog answers none of
        # them (BridgeEngine.on_sensor's answer_follows); the older ones get no answer. A
        # backlog of them goes through the engine in arrays where it can (on_backlog).
        if len(items) > self.block_from:
            block = self._backlog(items[:-1], now)
            if block is not None:
                samples.append(block)
                items = items[-1:]
        for item, arrival_ns in items:
            if isinstance(item, str):
                engine.reject(item)
                continue
            sample, outputs = engine.on_sensor(item, arrival_ns, now, answer_follows=True)
            if outputs:
                self.sender.send(outputs)
            if sample is not None:
                samples.append(LoopSample(
                    sample.sequence, sample.stamp_ns, sample.leg_force, sample.applied_force,
                    sample.base_accel, sample.payload_accel, arrival_ns,
                    key=(sample.session, sample.sequence)))
        return samples

    def _backlog(self, items, now_s: float) -> SampleBlock | None:
        """The older frames of a wake-up as one SampleBlock (BridgeEngine.on_backlog), or
        None where they take the frame-by-frame path (a rejected datagram among them, or
        a frame the engine must look at on its own)."""
        if any(isinstance(item, str) for item, _ in items):
            return None
        got = self.engine.on_backlog([item for item, _ in items],
                                     [arrival for _, arrival in items], now_s)
        if got is None:
            return None
        return SampleBlock(got.sequence, got.stamp_ns, got.leg_force, got.applied_force,
                           got.base_accel, got.payload_accel, got.arrival_ns,
                           key=(got.session, int(got.sequence[0])))

    def write(self, sample: LoopSample, force: np.ndarray, safe_state: bool) -> Written:
        """Answer the frame `sample` came from; the Written says what the wire carries for
        it: this command after the output limits, or the engine's own answer sent earlier
        (WATCHDOG or BIAS zeros), or, where the sample got no answer at all (a newer one
        was answered first), the output the target still holds."""
        session, sequence = sample.key
        engine = self.engine
        outputs = engine.answer(session, sequence, force, safe_state)
        if outputs:
            sent_ns = time.time_ns() if self.sender.send(outputs) else 0
            last = outputs[-1]
            if not last.flags and not engine.limiter.limited:
                # the command went out as given: the record is `force` itself (the wire's
                # volts converted back would differ from it by rounding only)
                return Written(sent_ns)
            return self._on_wire(last, sent_ns, answered=True)
        return self.on_wire(sample)

    def status(self) -> dict:
        """The engine's status (bridge/status, the run summary) and the frames sent."""
        return dict(self.engine.status(time.monotonic()), frames_sent=self.sender.sent)

    def on_wire(self, sample: LoopSample) -> Written:
        """What the wire carries for `sample` when the loop sent nothing for it: the engine's
        own answer (WATCHDOG or BIAS zeros), or else the output the target still holds."""
        own = self.engine.answer_to(*sample.key)
        if own is not None:
            return self._on_wire(own, 0, answered=True)
        return self._on_wire(self.engine.held_output(), 0, answered=False)

    def _on_wire(self, output, sent_ns: int, answered: bool) -> Written:
        if output is None:                  # nothing sent yet: the target holds zero
            return Written(sent_ns, np.zeros(6), True, answered)
        return Written(sent_ns, self.engine.newtons_of(output.volts),
                       bool(output.flags & _ZEROING), answered)


class _LoopProcessIO(BridgeLoopIO):
    """BridgeLoopIO as the loop process runs it: it also leaves the outputs safe when the
    loop ends."""

    def close(self) -> None:
        try:
            self.sender.send(self.engine.safe_outputs())    # the final SAFE (protocol doc)
        finally:
            self.backend.close()


def bridge_loop_io(calibration, config, backend, busy_poll_s: float = 0.0,
                   open_backend: bool = False) -> BridgeLoopIO:
    """The bridge IO, made in the loop process (core/loop_process.py's IORecipe): a fresh
    engine on `config` and `backend` as the host opened it (the UDP socket crosses as an
    inherited descriptor), or opened here (open_backend: the NI boards' tasks cannot
    cross)."""
    if open_backend:
        backend.open()
    engine = BridgeEngine(calibration, config, by_stamp=False)
    configure_loop_backend(backend, config.sample_rate_hz, busy_poll_s)
    return _LoopProcessIO(engine, backend)


def configure_loop_backend(backend, sample_rate_hz: float, busy_poll_s: float) -> None:
    """The backend's options for a loop that answers every frame itself."""
    if hasattr(backend, 'busy_poll_s'):
        backend.busy_poll_s = float(busy_poll_s)
        # spin only around the next frame's due time, sleep otherwise
        backend.period_s = 1.0 / float(sample_rate_hz)
    if hasattr(backend, 'max_batch'):
        # the loop drains every frame waiting and answers the newest: a backlog is never
        # worked off a batch per wake-up
        backend.max_batch = 1 << 16
