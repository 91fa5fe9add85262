"""Joins the six leg-force messages of one sample by stamp; says what is wrong with a sample.

Plain Python (no ROS import). The controller node feeds it (stamp_ns, leg, value, valid) and
gets back, in stamp order, the samples it must answer. The policy (docs/safety.md):

  * A sample is final when all six legs have reported for its stamp. A leg whose value is
    NaN, infinite or from the wrong frame counts as reported but invalid (`rejected`).
  * A sample some leg never reports is finalised without it (`incomplete`) when a message
    two or more sample periods newer arrives (free-running source), or when a leg reports
    the same stamp again (a lockstep source resending a sample nobody answered).
  * A message for the last final stamp is a resend: DUPLICATE is returned once per resend
    round, so the caller answers it again. Anything older is `out_of_order` and dropped;
    pending samples older than a final one are dropped as `stale`.
  * Gaps between consecutive final stamps count as `missing` samples.
"""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ['DUPLICATE', 'JoinCounters', 'JoinedSample', 'SampleJoiner']

DUPLICATE = 'duplicate'


@dataclasses.dataclass
class JoinCounters:
    completed: int = 0        # final with six valid values
    faulty: int = 0           # final with an invalid value
    incomplete: int = 0       # final with a leg that never reported
    stale: int = 0            # pending samples dropped behind a final one
    duplicates: int = 0       # messages of a sample already final (resends)
    out_of_order: int = 0     # messages older than the last final sample
    rejected: int = 0         # invalid values (NaN, infinite, wrong frame)
    missing: int = 0          # samples never seen between final ones

    @property
    def dropped(self) -> int:
        """Messages or samples discarded or not used as they came."""
        return self.out_of_order + self.stale + self.rejected + self.incomplete


@dataclasses.dataclass
class JoinedSample:
    """A final sample: values (6) N, NaN where `valid` is False."""

    stamp_ns: int
    values: np.ndarray
    valid: np.ndarray

    @property
    def complete(self) -> bool:
        return bool(self.valid.all())


class SampleJoiner:
    """Collects per-leg values keyed by integer stamp (ns).

    Args:
        legs: values per sample (6).
        sample_period_ns: nominal period: for missing samples and the two-period rule.
        max_pending: incomplete samples kept before the oldest is dropped as stale.
    """

    def __init__(self, legs: int = 6, sample_period_ns: float = 1e5, max_pending: int = 64):
        self.legs = legs
        self.sample_period_ns = float(sample_period_ns)
        self.max_pending = max_pending
        self.counters = JoinCounters()
        self.last_stamp_ns: int | None = None
        self._pending: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._resend_round: set[int] = set()

    def add(self, stamp_ns: int, leg: int, value: float, valid: bool = True) -> list:
        """One leg's message. Returns the final samples (JoinedSample) and DUPLICATE markers
        to answer, oldest first (usually zero or one item)."""
        valid = bool(valid) and bool(np.isfinite(value))
        if not valid:
            self.counters.rejected += 1
        if self.last_stamp_ns is not None and stamp_ns <= self.last_stamp_ns:
            return self._old(stamp_ns, leg)
        out = []
        horizon = stamp_ns - 1.5 * self.sample_period_ns       # two periods behind, or more
        for old in sorted(s for s in self._pending if s < horizon):
            out.append(self._finalise(old))
        entry = self._pending.get(stamp_ns)
        if entry is None:
            if len(self._pending) >= self.max_pending:
                del self._pending[min(self._pending)]
                self.counters.stale += 1
            entry = (np.full(self.legs, np.nan), np.zeros(self.legs, bool),
                     np.zeros(self.legs, bool))
            self._pending[stamp_ns] = entry
        values, reported, ok = entry
        if reported[leg]:                          # a resend of a sample still incomplete
            out.append(self._finalise(stamp_ns))
            self._resend_round = {leg}
            return out
        reported[leg] = True
        if valid:
            values[leg], ok[leg] = value, True
        if reported.all():
            out.append(self._finalise(stamp_ns))
        return out

    def add_frame(self, stamp_ns: int, values, valid=None) -> list:
        """A whole sample at once (the compact SensorFrame): same policy, no joining."""
        values = np.array(values, dtype=float)
        ok = np.isfinite(values) if valid is None else (np.asarray(valid, bool)
                                                        & np.isfinite(values))
        self.counters.rejected += int(np.count_nonzero(~ok))
        if self.last_stamp_ns is not None and stamp_ns <= self.last_stamp_ns:
            return self._old(stamp_ns, None)
        values[~ok] = np.nan
        self._pending[stamp_ns] = (values, np.ones(self.legs, bool), ok)
        return [self._finalise(stamp_ns)]

    def _old(self, stamp_ns: int, leg):
        if stamp_ns != self.last_stamp_ns:
            self.counters.out_of_order += 1
            return []
        self.counters.duplicates += 1
        if leg is None or leg in self._resend_round or not self._resend_round:
            self._resend_round = set()
        first = not self._resend_round
        if leg is not None:
            self._resend_round.add(leg)
        return [DUPLICATE] if first else []

    def _finalise(self, stamp_ns: int) -> JoinedSample:
        values, reported, ok = self._pending.pop(stamp_ns)
        for s in [s for s in self._pending if s < stamp_ns]:
            del self._pending[s]
            self.counters.stale += 1
        if ok.all():
            self.counters.completed += 1
        elif reported.all():
            self.counters.faulty += 1
        else:
            self.counters.incomplete += 1
        if self.last_stamp_ns is not None:
            gap = round((stamp_ns - self.last_stamp_ns) / self.sample_period_ns) - 1
            if gap > 0:
                self.counters.missing += gap
        self.last_stamp_ns = stamp_ns
        self._resend_round = set()
        return JoinedSample(stamp_ns, values, ok.copy())

    def reset(self) -> None:
        """Forget pending samples and the last stamp (after a restart of the source)."""
        self._pending.clear()
        self.last_stamp_ns = None
        self._resend_round = set()
