"""The simulated rig as the in-process loop's hardware side (core/loop.py's LoopIO). No ROS.

The same loop that runs the rig (iso_rig) runs the simulator (iso_sim_rig); only this side
differs. Two clocks:

  lockstep  wait() hands out the current sample at once and write() applies its answer
            over the next interval: the offline loop with no extra delay, as fast as the
            machine goes (stamps n / fs from 0).
  realtime  a free-running target: sample n is taken at its tick, start + n / fs on the
            wall clock, whether the loop is ready or not. The newest command written by
            tick n+1 is held over [n+1, n+2) (so a command answering n in time acts one
            sample later: loop_delay_samples = 1), exactly as iso_rig_emulator does; a
            loop that falls behind finds several samples waiting (core/loop.py's missed
            policy). A watchdog zeroes the actuators after watchdog_samples ticks without
            a fresh command, as a real target's would.

applied_force of each sample is the force the simulated actuators really held over the
interval that ends there (after limits and watchdog): exact, not inferred.
"""

from __future__ import annotations

import time

import numpy as np

from iso_controller.core.loop import LoopSample

from iso_controller.core.simulated_rig import SimulatedRig

__all__ = ['SimLoopIO', 'CLOCKS']

CLOCKS = ('lockstep', 'realtime')
_SPIN_NS = 150_000         # busy-wait the last 150 us before a tick (sleep overshoots)


class SimLoopIO:
    def __init__(self, rig: SimulatedRig, clock: str = 'lockstep', watchdog_samples: int = 20,
                 max_samples: int | None = None):
        if clock not in CLOCKS:
            raise ValueError(f'clock must be one of {list(CLOCKS)}, got {clock!r}')
        self.rig = rig
        self.clock = clock
        self.sample_rate_hz = float(rig.sample_rate_hz)
        self.period_ns = 1e9 / self.sample_rate_hz
        self.watchdog_samples = int(watchdog_samples)
        self.max_samples = max_samples
        self.dropped_legs: frozenset = frozenset()
        self.done = False
        self.start_ns = 0              # stamp (CLOCK_REALTIME ns) of sample 0
        self._start_mono = None        # perf_counter_ns of tick 0
        self._handed = -1              # newest sample index handed to the loop
        self._newest = np.zeros(6)     # newest command written (realtime)
        self._held = np.zeros(6)       # what the actuators hold over the current interval
        self._since_fresh = 0
        self.watchdog_tripped = False
        self.watchdog_trips = 0
        self.commands = 0
        self.gate = None               # lockstep: a core.backpressure.RecorderGate, or None

    # -- LoopIO ----------------------------------------------------------------------------
    def wait(self, timeout_s: float) -> list[LoopSample]:
        if self.done:
            time.sleep(min(timeout_s, 0.01))
            return []
        if self.clock == 'lockstep':
            if self._handed == self.rig.index:
                return []              # unanswered: the loop writes before it waits again
            if self.gate is not None and not self.gate.allows(self.rig.index):
                time.sleep(min(timeout_s, 0.001))     # a recorder is behind: let it catch up
                return []
            return [self._sample(time.time_ns())]
        return self._wait_realtime(timeout_s)

    def write(self, sample: LoopSample, force: np.ndarray, safe_state: bool) -> int:
        self.commands += 1
        if self.clock == 'lockstep':
            if sample.index == self.rig.index:
                self.rig.apply(force)
                self._check_done()
            return time.time_ns()
        self._newest = np.array(force, dtype=float)
        self._since_fresh = 0
        return time.time_ns()

    # -- realtime ----------------------------------------------------------------------------
    def _tick_ns(self, n: int) -> float:
        return self._start_mono + n * self.period_ns

    def _wait_realtime(self, timeout_s: float) -> list[LoopSample]:
        if self._start_mono is None:
            self._start_mono = time.perf_counter_ns()
            self.start_ns = time.time_ns()
            return [self._sample(self.start_ns)]
        due = self._tick_ns(self.rig.index + 1)
        limit = time.perf_counter_ns() + timeout_s * 1e9
        while True:
            now = time.perf_counter_ns()
            if now >= due:
                break
            if now >= limit:
                return []
            remaining = min(due, limit) - now
            if remaining > _SPIN_NS:
                time.sleep((remaining - _SPIN_NS) / 1e9)
        samples = []
        while self.rig.index + 1 <= (now - self._start_mono) / self.period_ns:
            self._advance()
            if self.done:
                break
            n = self.rig.index
            samples.append(self._sample(self.start_ns + int(round(n * self.period_ns))))
        return samples

    def _advance(self) -> None:
        """Tick n+1: the interval [n, n+1) was driven by what was held; then the newest
        command becomes what is held over [n+1, n+2), unless the watchdog says zero."""
        self.rig.apply(self._held)
        self._since_fresh += 1
        limit = self.watchdog_samples
        if limit and self._since_fresh > limit:
            if not self.watchdog_tripped:
                self.watchdog_tripped = True
                self.watchdog_trips += 1
        elif self.watchdog_tripped and self._since_fresh <= 1:
            self.watchdog_tripped = False
        self._held = np.zeros(6) if self.watchdog_tripped else self._newest
        self._check_done()

    # -- both --------------------------------------------------------------------------------
    def _check_done(self) -> None:
        if self.max_samples is not None and self.rig.index >= self.max_samples:
            self.done = True

    def _sample(self, arrival_ns: int) -> LoopSample:
        reading = self.rig.reading()
        n = reading.index
        self._handed = n
        stamp = self.start_ns + int(round(n * self.period_ns))
        leg_force, valid = reading.leg_force, None
        if self.dropped_legs:
            leg_force = leg_force.copy()
            leg_force[list(self.dropped_legs)] = np.nan
            valid = np.ones(6, dtype=bool)
            valid[list(self.dropped_legs)] = False
        sample = LoopSample(n, stamp, leg_force, reading.applied_force, reading.base_accel,
                            reading.payload_accel, arrival_ns if self.clock == 'lockstep'
                            else stamp)
        if valid is not None:
            sample.valid = valid
        return sample
