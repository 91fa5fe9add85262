"""Safety logic of the bridge, pure Python (no ROS): stream checks, watchdog, output limits.

  * StreamMonitor: sequence numbers of the incoming sensor frames: accepts the next sample,
    counts gaps (missing samples), drops duplicates and frames out of order, detects a
    target restart (new session) and late frames (arrival behind the target's clock).
  * Watchdog: counts samples since the last fresh, valid command; trips after N.
  * OutputLimiter: clips output volts to each channel's range and limits the slew rate.
  * check_command: refuses NaN/inf or wrongly sized commands.
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ['CommandRefused', 'OutputLimiter', 'StreamMonitor', 'Verdict', 'Watchdog',
           'check_command']


class CommandRefused(ValueError):
    """A command that must not reach the actuators; the message says why."""


def check_command(force, count: int = 6) -> np.ndarray:
    """Leg forces N as a float array, or CommandRefused (wrong size, NaN or inf)."""
    values = np.asarray(force, dtype=float).ravel()
    if values.size != count:
        raise CommandRefused(f'{values.size} forces, expected {count}')
    if not np.isfinite(values).all():
        raise CommandRefused(f'non-finite force in legs '
                             f'{[int(i) + 1 for i in np.flatnonzero(~np.isfinite(values))]}')
    return values


@dataclasses.dataclass
class Verdict:
    """What StreamMonitor.accept decided. accepted: publish it; reason if not."""

    accepted: bool
    reason: str = ''          # 'duplicate' or 'out_of_order' when dropped
    gap: int = 0              # samples missing before this one
    restarted: bool = False   # first frame of a new target session
    late: bool = False


_ACCEPTED = Verdict(True)


class StreamMonitor:
    """Sequence and timing checks of the sensor stream.

    Late: the frame arrived more than late_threshold_ns behind the target's clock, the
    target-to-local clock offset being the smallest arrival - timestamp seen so far (the
    least-delayed frame). 0 disables it; lockstep frames are never late.
    """

    def __init__(self, late_threshold_ns: int = 0):
        self.late_threshold_ns = int(late_threshold_ns)
        self.session = None
        self.last_sequence = None
        self.gaps = 0                # missing samples (sum of gap sizes)
        self.gap_events = 0
        self.duplicates = 0
        self.out_of_order = 0
        self.restarts = 0
        self.late = 0
        self._offset_ns = None

    def accept(self, session: int, sequence: int, timestamp_ns: int, arrival_ns: int,
               lockstep: bool = False) -> Verdict:
        restarted = False
        if self.session is None or session != self.session:
            restarted = self.session is not None
            if restarted:
                self.restarts += 1
            self.session = session
            self.last_sequence = None
            self._offset_ns = None
        if self.last_sequence is not None:
            if sequence == self.last_sequence:
                self.duplicates += 1
                return Verdict(False, 'duplicate')
            if sequence < self.last_sequence:
                self.out_of_order += 1
                return Verdict(False, 'out_of_order')
        gap = 0 if self.last_sequence is None else sequence - self.last_sequence - 1
        if gap:
            self.gaps += gap
            self.gap_events += 1
        self.last_sequence = sequence
        late = False
        if self.late_threshold_ns > 0 and not lockstep:
            offset = arrival_ns - timestamp_ns
            if self._offset_ns is None or offset < self._offset_ns:
                self._offset_ns = offset
            if offset - self._offset_ns > self.late_threshold_ns:
                late = True
                self.late += 1
        if not (gap or restarted or late):
            return _ACCEPTED                 # the common case, without building a Verdict
        return Verdict(True, gap=gap, restarted=restarted, late=late)


class Watchdog:
    """Trips when `limit` samples in a row arrived without a fresh command.

    sample() once per accepted sensor sample, fresh() when a valid command arrives.
    """

    def __init__(self, limit: int):
        if limit < 1:
            raise ValueError(f'watchdog limit must be >= 1 sample, got {limit}')
        self.limit = int(limit)
        self.since_command = 0
        self.tripped = False
        self.trips = 0
        self.armed = False            # only after the first command: no trip at start-up

    def sample(self) -> bool:
        """Count one sample; returns True if the watchdog is (now) tripped."""
        self.since_command += 1
        if self.armed and not self.tripped and self.since_command >= self.limit:
            self.tripped = True
            self.trips += 1
        return self.tripped

    def fresh(self) -> None:
        self.since_command = 0
        self.tripped = False
        self.armed = True


class OutputLimiter:
    """Clip to [low, high] per channel and limit |dV| per sample to slew_v_per_s / fs.

    The slew limit applies from the last output actually sent (zero at start).
    slew_v_per_s <= 0 disables it. Counts clipped and slew-limited outputs.
    """

    def __init__(self, low, high, sample_rate_hz: float, slew_v_per_s: float = 0.0):
        self.low = np.asarray(low, dtype=float)
        self.high = np.asarray(high, dtype=float)
        self.max_step = (slew_v_per_s / sample_rate_hz) if slew_v_per_s > 0 else np.inf
        self.last = np.zeros_like(self.low)
        self.clipped = 0
        self.slew_limited = 0

    def apply(self, volts) -> np.ndarray:
        # np.minimum/np.maximum and the array methods: a third of np.clip/np.any's time on
        # six values (this runs once per sample on the command path)
        volts = np.asarray(volts, dtype=float)
        out = np.minimum(np.maximum(volts, self.low), self.high)
        if (out != volts).any():
            self.clipped += 1
        if self.max_step != np.inf:
            step = out - self.last
            if (np.abs(step) > self.max_step).any():
                out = self.last + np.minimum(np.maximum(step, -self.max_step), self.max_step)
                self.slew_limited += 1
        self.last = out
        return out

    def zero(self) -> np.ndarray:
        """The way to zero: straight to 0 V (a fault must not wait on the slew limit)."""
        self.last = np.zeros_like(self.low)
        return self.last.copy()
