"""Timing statistics of the per-sample loop (plain Python, no ROS import).

One ring buffer serves the controller's compute time, the simulator's sample-to-command
latency and the in-process loop's arrival-to-command latency: the recent values for
percentiles, the count and the maximum over the whole run (any unit: the caller's).
schedule_pace measures the pace of a stream that keeps a schedule (a bag replay).
"""

from __future__ import annotations

import numpy as np

__all__ = ['RecentTimes', 'schedule_pace']


class RecentTimes:
    """The last `size` durations (s), their total count and the largest ever seen."""

    def __init__(self, size: int):
        self._values = np.zeros(int(size))
        self.count = 0
        self.maximum = 0.0

    def add(self, seconds: float) -> None:
        self._values[self.count % self._values.size] = seconds
        self.count += 1
        if seconds > self.maximum:
            self.maximum = seconds

    def extend(self, values) -> None:
        """add() for each of `values` in order, in a few array operations."""
        values = np.asarray(values, dtype=float).ravel()
        if not values.size:
            return
        size = self._values.size
        kept = values[-size:]
        start = self.count + values.size - kept.size
        self._values[(start + np.arange(kept.size)) % size] = kept
        self.count += values.size
        self.maximum = max(self.maximum, float(values.max()))

    def recent(self) -> np.ndarray:
        """The kept values, in no particular order."""
        return self._values[:min(self.count, self._values.size)]

    def percentiles(self, *q: float) -> list[float]:
        """Percentiles of the kept values, s (zeros before the first value)."""
        values = self.recent()
        if not values.size:
            return [0.0] * len(q)
        return [float(v) for v in np.percentile(values, q)]


def schedule_pace(times, index, nominal: float, windows: int = 40) -> tuple[float, np.ndarray]:
    """The pace of a stream that keeps a schedule: (time per index step, the positions of
    the earliest arrivals it was measured on).

    times: arrival of each message (any unit), index: its place in the schedule (ascending),
    nominal: the interval asked for, same unit. The earliest arrival of each of `windows`
    windows (against the nominal schedule) is the schedule plus the transport's latency
    floor, and lateness only adds to it; the pace is the median of the pairwise slopes
    between them, so a stall that spans a few windows does not move it (a straight-line
    fit through all arrivals read 0.4936 and 0.5085 ms for 0.5 beside two CPU hogs, with
    stalls of 50 ms on either side)."""
    times = np.asarray(times, dtype=float)
    index = np.asarray(index, dtype=float)
    offsets = times - index * nominal
    earliest = np.array([w[np.argmin(offsets[w])]
                         for w in np.array_split(np.arange(times.size), windows)])
    first, second = np.triu_indices(earliest.size, 1)
    pace = np.median((times[earliest[second]] - times[earliest[first]])
                     / (index[earliest[second]] - index[earliest[first]]))
    return float(pace), earliest
