"""The loop's health between two reports, from its command records (pure, no ROS)."""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ['HealthCounts', 'LoopHealth', 'ACTION_RUN', 'ACTION_HOLD', 'ACTION_ZERO',
           'ACTION_MISSED']

# iso_interfaces/ActuatorCommandBatch's ACTION_* values
ACTION_RUN, ACTION_HOLD, ACTION_ZERO, ACTION_MISSED = 0, 1, 2, 3


@dataclasses.dataclass
class HealthCounts:
    samples: int = 0               # answered or missed
    missing_samples: int = 0       # gaps in the sample index of the records
    late_samples: int = 0          # answered with a measured latency over one period
    missed_samples: int = 0        # not answered: a newer sample was waiting (the target held)
    held_samples: int = 0          # answered by repeating the command (a bad sample)
    safe_state_samples: int = 0    # zero force for a fault
    saturated_samples: int = 0     # a leg's command at the force limit
    worst_leg_force_n: float = 0.0


class LoopHealth:
    """Counts what the command records say, until take() hands the counts over and starts
    again. A sample's records come in index order; a gap is counted as missing."""

    def __init__(self):
        self._counts = HealthCounts()
        self._next_index = None

    def add(self, first_index: int, force, safe_state, force_limit_n: float = 0.0,
            action=None, within_period=None, latency_ns=None) -> None:
        """Records of samples first_index, first_index + 1, ...: force (n, 6) N, safe_state
        (n,) bool; from a batch also action (n,) ACTION_*, within_period (n,) bool and
        latency_ns (n,), where a latency of 0 means not measured (lockstep, a backlog)."""
        force = np.asarray(force, dtype=float).reshape(-1, 6)
        n = force.shape[0]
        if n == 0:
            return
        c = self._counts
        if self._next_index is not None and first_index > self._next_index:
            c.missing_samples += first_index - self._next_index
        self._next_index = int(first_index) + n
        c.samples += n
        c.safe_state_samples += int(np.count_nonzero(safe_state))
        magnitude = np.abs(force)
        c.worst_leg_force_n = max(c.worst_leg_force_n, float(magnitude.max()))
        if force_limit_n > 0:
            c.saturated_samples += int(np.count_nonzero(
                np.any(magnitude >= force_limit_n * (1 - 1e-9), axis=1)))
        if action is not None:
            action = np.asarray(action)
            c.missed_samples += int(np.count_nonzero(action == ACTION_MISSED))
            c.held_samples += int(np.count_nonzero(action == ACTION_HOLD))
            if within_period is not None and latency_ns is not None:
                measured = (np.asarray(latency_ns) > 0) & (action != ACTION_MISSED)
                c.late_samples += int(np.count_nonzero(
                    measured & ~np.asarray(within_period, dtype=bool)))

    def take(self) -> HealthCounts:
        counts, self._counts = self._counts, HealthCounts()
        return counts
