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

from iso_controller.core.loop import LoopSample

from .backends import OutputSender
from .bridge_core import BridgeEngine

__all__ = ['BridgeLoopIO']


class BridgeLoopIO:
    def __init__(self, engine: BridgeEngine, backend, sender: OutputSender | None = None):
        self.engine = engine
        self.backend = backend
        self.sender = sender or OutputSender(backend)
        self.sample_rate_hz = float(engine.config.sample_rate_hz)

    def wait(self, timeout_s: float) -> list[LoopSample]:
        items = self.backend.poll(timeout_s)
        if not items:
            return []
        engine, samples = self.engine, []
        now = time.monotonic()
        for item, arrival_ns in items:
            if isinstance(item, str):
                engine.reject(item)
                continue
            sample, outputs = engine.on_sensor(item, arrival_ns, now)
            if outputs:
                self.sender.send(outputs)
            if sample is not None:
                samples.append(LoopSample(
                    sample.sequence, sample.stamp_ns, sample.leg_force, sample.applied_force,
                    sample.base_accel, sample.payload_accel, arrival_ns,
                    key=(sample.session, sample.sequence)))
        return samples

    def write(self, sample: LoopSample, force: np.ndarray, safe_state: bool) -> int:
        session, sequence = sample.key
        outputs = self.engine.answer(session, sequence, force, safe_state)
        if outputs and self.sender.send(outputs):
            return time.time_ns()
        return 0
