"""The controller's safety supervisor: what to do with each sample. Plain Python, no ROS.

States and actions (docs/safety.md has the policy in words):

    running   a complete sample        -> RUN     (step the law, publish its command)
              a sample with bad legs   -> HOLD    (publish the previous command; the law's
                                                   filters do not see the bad sample)
              a leg bad for dropout_samples samples in a row,
              or a command that is NaN, infinite or beyond fault_force_n
                                       -> ZERO    and the state becomes `fault`
    fault     any sample               -> ZERO    (safe_state: zero force)
              a dropout fault: recovery_samples complete samples in a row
                                       -> RESUME  (restart the law from rest, its output
                                                   fading in from zero) and `running`
              a command fault (NaN, infinite, beyond fault_force_n: the loop diverged)
                                       LATCHES: ZERO until clear() (the controller's
                                       ~/reset_fault, or a law change that passed the
                                       stability gate), then RESUME and `running`

A diverging loop does not stop diverging because its sensors look fine, so a command fault
never resumes by itself: a resumed law that diverged once would trip again, forever.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

__all__ = ['RUN', 'HOLD', 'ZERO', 'RESUME', 'Supervisor', 'SupervisorConfig']

RUN, HOLD, ZERO, RESUME = 'run', 'hold', 'zero', 'resume'


@dataclasses.dataclass(frozen=True)
class SupervisorConfig:
    """dropout_samples: a leg without a valid value for this many samples is a fault;
    recovery_samples: complete samples in a row that end a fault;
    fault_force_n: a command beyond this (N) is taken for a diverging loop (0: no check);
    10 kN is far beyond what a piezo leg can give and above the 1-2 kN a restart's
    transient asks for (docs/safety.md)."""

    dropout_samples: int = 10
    recovery_samples: int = 10
    fault_force_n: float = 10000.0


class Supervisor:

    def __init__(self, config: SupervisorConfig = SupervisorConfig(), legs: int = 6):
        self.config = config
        self.state = 'running'
        self.reason = ''
        self.latched = False                 # the fault in force is cleared only by clear()
        self.resumed_because = ''            # why the last RESUME came
        self.faults = 0                      # faults since start
        self.held_samples = 0                # samples answered with the previous command
        self._bad_run = np.zeros(legs, dtype=np.int64)
        self._good_run = 0
        self._clean = True                   # no leg has a bad run in progress

    @property
    def clean(self) -> bool:
        """No leg has a run of bad samples in progress (a complete sample changes nothing)."""
        return self._clean

    @property
    def in_fault(self) -> bool:
        return self.state == 'fault'

    def on_sample(self, valid) -> str:
        """The action for a final sample whose legs are `valid` (bool per leg)."""
        valid = np.asarray(valid, dtype=bool)
        if self._clean and self.state == 'running' and valid.all():
            return RUN                       # the per-sample fast path: nothing to count
        self._bad_run[valid] = 0
        self._bad_run[~valid] += 1
        self._clean = not self._bad_run.any()
        if self.state == 'cleared':              # clear(): resume at the next whole sample
            if not valid.all():
                return ZERO
            self.state, self._good_run = 'running', 0
            self._clean = not self._bad_run.any()
            return RESUME
        if self.state == 'fault':
            if self.latched:
                return ZERO
            self._good_run = self._good_run + 1 if valid.all() else 0
            if self._good_run >= self.config.recovery_samples:
                self.state, self.reason, self._good_run = 'running', '', 0
                self.resumed_because = 'sensors are back'
                return RESUME
            return ZERO
        if valid.all():
            return RUN
        gone = np.flatnonzero(self._bad_run >= self.config.dropout_samples)
        if gone.size:
            legs = ', '.join(str(i + 1) for i in gone)
            self._trip(f'no valid force from leg {legs} for {self.config.dropout_samples} '
                       f'samples (resumes by itself after {self.config.recovery_samples} '
                       'complete samples)', latch=False)
            return ZERO
        self.held_samples += 1
        return HOLD

    def check_command(self, command) -> bool:
        """False (and a fault) if the law's command is not finite or beyond fault_force_n."""
        # On Python floats: a fifth of numpy's abs().max() on six values. The sum first,
        # because max and min pass over a NaN.
        values = np.asarray(command, dtype=float).ravel().tolist()
        if not math.isfinite(sum(values)):
            self._trip('the control law produced a NaN or infinite command' + _LATCHED,
                       latch=True)
            return False
        peak = max(max(values), -min(values))
        limit = self.config.fault_force_n
        if limit and peak > limit:
            self._trip(f'command {peak:.3g} N beyond fault_force_n '
                       f'{limit:g} N: the loop is diverging' + _LATCHED, latch=True)
            return False
        return True

    def clear(self, because: str) -> bool:
        """End a fault on purpose (`because` says how, for the resume message): the next
        complete sample resumes the law from rest. Returns whether there was a fault."""
        if self.state != 'fault':
            return False
        self.state, self.reason, self.latched, self._good_run = 'cleared', '', False, 0
        self._clean = False                  # the next sample takes the counting path
        self.resumed_because = because
        return True

    def _trip(self, reason: str, latch: bool) -> None:
        self.state, self.reason, self._good_run = 'fault', reason, 0
        self.latched = latch
        self.faults += 1


_LATCHED = ('; latched: zero force until ~/reset_fault or a law change that passes the '
            'stability gate')
