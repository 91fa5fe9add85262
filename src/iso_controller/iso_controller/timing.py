"""Timing statistics of the per-sample loop (plain Python, no ROS import).

One ring buffer serves the controller's compute time, the simulator's sample-to-command
latency and the in-process loop's arrival-to-command latency: the recent values for
percentiles, the count and the maximum over the whole run (any unit: the caller's).
"""

from __future__ import annotations

import numpy as np

__all__ = ['RecentTimes']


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

    def recent(self) -> np.ndarray:
        """The kept values, in no particular order."""
        return self._values[:min(self.count, self._values.size)]

    def percentiles(self, *q: float) -> list[float]:
        """Percentiles of the kept values, s (zeros before the first value)."""
        values = self.recent()
        if not values.size:
            return [0.0] * len(q)
        return [float(v) for v in np.percentile(values, q)]
