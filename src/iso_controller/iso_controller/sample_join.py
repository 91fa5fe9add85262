"""Joins the six leg-force messages of one sample by stamp; counts what does not fit.

Plain Python (no ROS import): the controller node feeds it (stamp_ns, leg, value) and gets
complete samples back, in stamp order. The policy, which docs/safety.md also states:

  * A sample is complete when all six legs have reported a finite value for its stamp.
  * A stamp at or before the last completed one is not a new sample: an exact repeat of the
    last stamp is a `duplicate` (lockstep resends a sample it got no answer to; the caller
    answers it again), anything older is `out_of_order` and dropped.
  * When a newer sample completes, incomplete older ones can no longer complete in order:
    they are dropped and counted in `incomplete`; the stamps between the last completed
    sample and the new one count as `missing` samples.
  * A message whose value is NaN or infinite is `rejected` and leaves its slot empty.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

__all__ = ['JoinCounters', 'SampleJoiner']


@dataclasses.dataclass
class JoinCounters:
    completed: int = 0
    duplicates: int = 0
    out_of_order: int = 0
    incomplete: int = 0
    missing: int = 0
    rejected: int = 0

    @property
    def dropped(self) -> int:
        """Messages or partial samples discarded (not counting duplicates, which are answered)."""
        return self.out_of_order + self.incomplete + self.rejected


class SampleJoiner:
    """Collects per-leg values keyed by integer stamp (ns).

    Args:
        legs: values per sample (6).
        sample_period_ns: nominal period, for counting missing samples.
        max_pending: incomplete samples kept before the oldest is dropped.
    """

    DUPLICATE = 'duplicate'

    def __init__(self, legs: int = 6, sample_period_ns: float = 1e5, max_pending: int = 64):
        self.legs = legs
        self.sample_period_ns = float(sample_period_ns)
        self.max_pending = max_pending
        self.counters = JoinCounters()
        self.last_stamp_ns: int | None = None
        self._pending: dict[int, tuple[np.ndarray, list[bool]]] = {}

    def add(self, stamp_ns: int, leg: int, value: float):
        """Add one leg's value. Returns the complete sample (stamp_ns, values) when this
        message completes it, DUPLICATE for a message of the last completed sample, or None.
        """
        if not math.isfinite(value):
            self.counters.rejected += 1
            return None
        if self.last_stamp_ns is not None and stamp_ns <= self.last_stamp_ns:
            if stamp_ns == self.last_stamp_ns:
                self.counters.duplicates += 1
                return self.DUPLICATE
            self.counters.out_of_order += 1
            return None
        entry = self._pending.get(stamp_ns)
        if entry is None:
            if len(self._pending) >= self.max_pending:
                oldest = min(self._pending)
                del self._pending[oldest]
                self.counters.incomplete += 1
            entry = (np.zeros(self.legs), [False] * self.legs)
            self._pending[stamp_ns] = entry
        values, seen = entry
        values[leg] = value
        seen[leg] = True
        if not all(seen):
            return None
        return stamp_ns, self._complete(stamp_ns, values)

    def add_frame(self, stamp_ns: int, values) -> object:
        """A whole sample at once (the compact SensorFrame): same policy, no joining."""
        values = np.asarray(values, dtype=float)
        if not np.all(np.isfinite(values)):
            self.counters.rejected += 1
            return None
        if self.last_stamp_ns is not None and stamp_ns <= self.last_stamp_ns:
            if stamp_ns == self.last_stamp_ns:
                self.counters.duplicates += 1
                return self.DUPLICATE
            self.counters.out_of_order += 1
            return None
        return stamp_ns, self._complete(stamp_ns, values.copy())

    def _complete(self, stamp_ns: int, values: np.ndarray) -> np.ndarray:
        stale = [s for s in self._pending if s <= stamp_ns]
        for s in stale:
            if s != stamp_ns:
                self.counters.incomplete += 1
            del self._pending[s]
        if self.last_stamp_ns is not None:
            gap = round((stamp_ns - self.last_stamp_ns) / self.sample_period_ns) - 1
            if gap > 0:
                self.counters.missing += gap
        self.last_stamp_ns = stamp_ns
        self.counters.completed += 1
        return values

    def reset(self) -> None:
        """Forget pending samples and the last stamp (after a restart of the source)."""
        self._pending.clear()
        self.last_stamp_ns = None
