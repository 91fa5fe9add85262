"""Safety logic of the bridge, pure Python (no ROS): stream checks, watchdog, output limits.

  * StreamMonitor: sequence numbers of the incoming sensor frames: accepts the next sample,
    counts gaps (missing samples), drops duplicates and frames out of order, detects a
    target restart (new session), a wild sequence jump (dropped unless the next frame
    confirms it) and late frames (arrival behind the target's clock).
  * Watchdog: counts the target's samples since the last sample a fresh, valid command
    answered; trips when more than N have passed.
  * OutputLimiter: clips output volts to each channel's range and limits the slew rate.
  * check_command: refuses NaN/inf or wrongly sized commands.
"""

from __future__ import annotations

import dataclasses
import math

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
    # A sum of Python floats is finite exactly when every value is (or, for forces beyond
    # 1e307 N, refused too): a tenth of numpy's isfinite().all() on six values.
    if not math.isfinite(sum(values.tolist())):
        raise CommandRefused(f'non-finite force in legs '
                             f'{[int(i) + 1 for i in np.flatnonzero(~np.isfinite(values))]}')
    return values


@dataclasses.dataclass
class Verdict:
    """What StreamMonitor.accept decided. accepted: publish it; reason if not."""

    accepted: bool
    reason: str = ''          # 'duplicate', 'out_of_order' or 'sequence_jump' when dropped
    gap: int = 0              # samples missing before this one
    restarted: bool = False   # first frame of a new target session
    late: bool = False
    resynchronised: bool = False   # a confirmed sequence jump: the stream goes on from here


_ACCEPTED = Verdict(True)


class StreamMonitor:
    """Sequence and timing checks of the sensor stream.

    Sequence jumps: a frame more than `jump_samples` ahead of the newest is dropped
    ('sequence_jump', counted in suspect_jumps) as a corrupt sequence, so one bad frame
    cannot make every following good one out of order. If the next frame continues from
    it (its sequence + 1), the target really jumped: the stream resynchronises there
    (counted in `jumps`, the skipped samples not in `gaps`).

    Late: the frame arrived more than late_threshold_ns behind the target's clock. The
    target-to-local clock offset is the smallest arrival - timestamp seen (the least-delayed
    frame), let rise by up to CLOCK_DRIFT of the target time since: a target clock up to
    that much slower than ours is not taken for ever later frames. 0 disables it; lockstep
    frames are never late.
    """

    #: How fast the offset estimate may follow a target clock slower than the local one
    #: (200 ppm: a crystal's tolerance, twice over).
    CLOCK_DRIFT = 200e-6

    def __init__(self, late_threshold_ns: int = 0, jump_samples: int = 10000):
        self.late_threshold_ns = int(late_threshold_ns)
        self.jump_samples = int(jump_samples)
        self.session = None
        self.last_sequence = None
        self.gaps = 0                # missing samples (sum of gap sizes)
        self.gap_events = 0
        self.duplicates = 0
        self.out_of_order = 0
        self.restarts = 0
        self.late = 0
        self.jumps = 0               # confirmed sequence jumps (resynchronised)
        self.suspect_jumps = 0       # frames dropped as a wild sequence
        self._jump_candidate = None
        self._offset_ns = None
        self._offset_stamp_ns = 0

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
            self._jump_candidate = None
        resynchronised = False
        if self.last_sequence is not None:
            if sequence == self.last_sequence:
                self.duplicates += 1
                return Verdict(False, 'duplicate')
            if sequence < self.last_sequence:
                self.out_of_order += 1
                return Verdict(False, 'out_of_order')
            if sequence - self.last_sequence > self.jump_samples:
                if self._jump_candidate is None or sequence != self._jump_candidate + 1:
                    self._jump_candidate = sequence
                    self.suspect_jumps += 1
                    return Verdict(False, 'sequence_jump')
                resynchronised = True
                self.jumps += 1
                self._offset_ns = None
        self._jump_candidate = None
        gap = 0 if self.last_sequence is None or resynchronised \
            else sequence - self.last_sequence - 1
        if gap:
            self.gaps += gap
            self.gap_events += 1
        self.last_sequence = sequence
        late = False
        if self.late_threshold_ns > 0 and not lockstep:
            offset = arrival_ns - timestamp_ns
            if self._offset_ns is not None:      # let the estimate follow a slow clock
                self._offset_ns += int(self.CLOCK_DRIFT * max(0, timestamp_ns
                                                                - self._offset_stamp_ns))
            self._offset_stamp_ns = timestamp_ns
            if self._offset_ns is None or offset < self._offset_ns:
                self._offset_ns = offset
            if offset - self._offset_ns > self.late_threshold_ns:
                late = True
                self.late += 1
        if not (gap or restarted or late or resynchronised):
            return _ACCEPTED                 # the common case, without building a Verdict
        return Verdict(True, gap=gap, restarted=restarted, late=late,
                       resynchronised=resynchronised)


    def accept_run(self, session: int, sequences: np.ndarray) -> bool:
        """accept() for consecutive frames of `session` at once (sequences ascending, a
        backlog's), where each would be accepted with no restart, wild jump or late check:
        counted as accept() counts them, True; or False, changing nothing."""
        if (self.session is None or session != self.session or self.last_sequence is None
                or self.late_threshold_ns > 0 or not len(sequences)):
            return False
        steps = np.diff(sequences, prepend=self.last_sequence)
        if steps.min() < 1 or steps.max() > self.jump_samples:
            return False
        gaps = steps[steps > 1]
        self.gaps += int(gaps.sum()) - gaps.size
        self.gap_events += gaps.size
        self.last_sequence = int(sequences[-1])
        self._jump_candidate = None
        return True


class Watchdog:
    """Counted in the target's own samples: trips on the first sample more than `limit`
    samples after the newest sample a fresh command answered, whatever the controller's
    latency. So at most `limit` samples are driven by one command; the output is zero
    from sample k + limit + 1 on, k the last commanded sample.

    sample(sequence) once per accepted sensor sample, fresh(sequence) when a valid command
    for that sample arrives; restart() for a new target session (sequences start again).
    """

    def __init__(self, limit: int):
        if limit < 1:
            raise ValueError(f'watchdog limit must be >= 1 sample, got {limit}')
        self.limit = int(limit)
        self.since_command = 0
        self.tripped = False
        self.trips = 0
        self.armed = False            # only after the first command: no trip at start-up
        self._commanded = None        # the newest sequence a fresh command answered

    def sample(self, sequence: int) -> bool:
        """Count the target's sample `sequence`; True if the watchdog is (now) tripped."""
        if self._commanded is not None:
            self.since_command = sequence - self._commanded
        if self.armed and not self.tripped and self.since_command > self.limit:
            self.tripped = True
            self.trips += 1
        return self.tripped

    def fresh(self, sequence: int) -> None:
        """A valid command answered sample `sequence` (the newest so far)."""
        if self._commanded is None or sequence > self._commanded:
            self._commanded = sequence
        self.tripped = False
        self.armed = True

    def restart(self) -> None:
        """A new target session: no command yet, nothing to trip on."""
        self._commanded = None
        self.since_command = 0
        self.tripped = False
        self.armed = False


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
        self.limited = False    # whether the last apply() changed what it was asked

    def apply(self, volts) -> np.ndarray:
        """The volts to send for `volts` asked; `limited` says whether they differ."""
        # np.minimum/np.maximum and comparisons of Python lists: a third of np.clip and
        # np.any's time on six values (this runs once per sample on the command path)
        volts = np.asarray(volts, dtype=float)
        out = np.minimum(np.maximum(volts, self.low), self.high)
        limited = out.tolist() != volts.tolist()
        if limited:
            self.clipped += 1
        if self.max_step != np.inf:
            step = out - self.last
            if (np.abs(step) > self.max_step).any():
                out = self.last + np.minimum(np.maximum(step, -self.max_step), self.max_step)
                self.slew_limited += 1
                limited = True
        self.last = out
        self.limited = limited
        return out

    def zero(self) -> np.ndarray:
        """The way to zero: straight to 0 V (a fault must not wait on the slew limit)."""
        self.last = np.zeros_like(self.low)
        return self.last.copy()
