"""The sampled controller: one call per sensor sample, one command out.

It runs a DiscreteLaw on the passive leg force r = f_applied - f_s, where f_applied is the
command it sent loop_delay + 1 samples earlier (the force the actuators were applying when
the sensors were sampled). Two things make the sampled loop match the continuous design:

* delay compensation: the zero-order hold delays the force by half a sample and the loop by
  loop_delay more; extrapolating r by a = 0.5 + loop_delay samples, r + a (r - r_prev),
  cancels that to first order (DESIGN.md section 4);
* bumpless law changes: a new law (live parameters, new payload) starts from the state it
  would have had if it had always run on the recorded input, and the remaining difference
  in output is faded out over blend_time_s, so the actuators never see a jump.
"""

from __future__ import annotations

import collections
import math

import numpy as np

from .control_law import DiscreteLaw
from .lti import final_state

__all__ = ['DiscreteController']


class DiscreteController:
    """Runs a DiscreteLaw sample by sample.

    Args:
        law: the discretised law; its sample rate is the loop's.
        loop_delay_samples: whole samples between a sensor sample and the moment its command
            reaches the actuators, beyond the zero-order hold (0 in lockstep).
        delay_compensation: extrapolate r over the hold and the loop delay.
        force_limit: symmetric actuator force limit, N; None for none.
        blend_time_s: time constant of the fade after a law change, s.
        history_s: input history kept to initialise a new law, s.
    """

    def __init__(self, law: DiscreteLaw, loop_delay_samples: int = 0,
                 delay_compensation: bool = True, force_limit: float | None = None,
                 blend_time_s: float = 0.02, history_s: float = 1.0):
        if int(loop_delay_samples) != loop_delay_samples or loop_delay_samples < 0:
            raise ValueError(f'loop_delay_samples must be a whole number >= 0, '
                             f'got {loop_delay_samples}')
        if force_limit is not None and not (math.isfinite(force_limit) and force_limit > 0):
            raise ValueError(f'force_limit must be positive (N) or None, got {force_limit}')
        self.loop_delay_samples = int(loop_delay_samples)
        self.delay_compensation = bool(delay_compensation)
        self.force_limit = force_limit
        self.blend_time_s = float(blend_time_s)
        self._history = np.zeros((max(1, int(math.ceil(history_s * law.sample_rate_hz))), 6))
        self._set_law(law)
        self.reset()

    # -- configuration ------------------------------------------------------------------
    @property
    def law(self) -> DiscreteLaw:
        return self._law

    @property
    def sample_rate_hz(self) -> float:
        return self._law.sample_rate_hz

    @property
    def extrapolation(self) -> float:
        """Samples of extrapolation applied to r: 0.5 + loop delay when compensating, else 0."""
        return 0.5 + self.loop_delay_samples if self.delay_compensation else 0.0

    def _set_law(self, law: DiscreteLaw) -> None:
        self._law = law
        self._n = law.states
        self._step_matrix = law.step_matrix()

    def reset(self) -> None:
        """Forget all state: zero filter states, no command history, no fade in progress."""
        self._x = np.zeros(self._n)
        self._commands = collections.deque([np.zeros(6)] * (self.loop_delay_samples + 1),
                                           maxlen=self.loop_delay_samples + 1)
        self._r_prev = None
        self._history[:] = 0.0
        self._samples = 0
        self._offset = None
        self._fade = 0.0
        self._ramp = None
        self._last_output = np.zeros(6)

    def restart(self) -> None:
        """Forget all state, then resume from zero force (after a fault, or a controller
        started while the actuators are held at zero): the law runs from rest on the
        measured r, and its output is scaled by w rising from 0 to 1 as
        1 - exp(-t / blend_time_s), so the command starts at the actuators' zero and grows
        smoothly instead of jumping. r uses the scaled (applied) command. A restart whose
        first sample finds the rig at rest (r = 0 exactly, as a simulation starts) needs no
        ramp: the law's own output is then continuous from zero."""
        self.reset()
        if self.blend_time_s > 0:
            self._ramp = 0.0
            self._ramp_decay = math.exp(-1.0 / (self.blend_time_s * self.sample_rate_hz))

    @property
    def samples(self) -> int:
        return self._samples

    def applied_force(self) -> np.ndarray:
        """The force the actuators apply at the next sensor sample (the delayed command)."""
        return self._commands[-1]

    # -- the loop -------------------------------------------------------------------------
    def step(self, sensor_force, applied_force=None) -> np.ndarray:
        """One sample: the six leg sensor forces (N) in, the six commanded forces (N) out.

        The passive leg force r = f_applied - f_s (eq. 1) needs the force the actuators held
        over the interval that ends at this sample. By default that is this controller's own
        command from loop_delay_samples + 1 samples ago, which is exact while every command
        arrives on time and unclipped. A rig that reports what it applied (SensorFrame's
        applied_force) gives it here instead, so that a late, missed or saturated command
        does not corrupt r.

        Raises:
            ValueError: a sensor or applied force is NaN or infinite (nothing is changed).
        """
        sensor_force = np.asarray(sensor_force, dtype=float)
        if not np.all(np.isfinite(sensor_force)):
            raise ValueError('sensor force is NaN or infinite')
        if applied_force is None:
            applied_force = self._commands[-1]
        else:
            applied_force = np.asarray(applied_force, dtype=float)
            if not np.all(np.isfinite(applied_force)):
                raise ValueError('applied force is NaN or infinite')
        r = applied_force - sensor_force
        r_prev = r if self._r_prev is None else self._r_prev
        self._r_prev = r
        r_hat = r + self.extrapolation * (r - r_prev)
        self._history[self._samples % self._history.shape[0]] = r_hat
        self._samples += 1
        if self._ramp == 0.0 and not np.any(r_hat):
            self._ramp = None        # starting at rest: the law's output is 0, nothing to ramp
        out = self._step_matrix @ np.concatenate([self._x, r_hat])
        self._x = out[:self._n]
        command = out[self._n:]
        self._last_output = command
        if self._offset is not None:
            command = command + self._offset
            self._offset *= self._fade
            if np.max(np.abs(self._offset)) < 1e-9:
                self._offset = None
        if self._ramp is not None:            # after restart(): rise from zero
            command = command * self._ramp
            self._ramp = 1.0 - (1.0 - self._ramp) * self._ramp_decay
            if self._ramp > 1.0 - 1e-9:
                self._ramp = None
        if self.force_limit is not None:
            command = np.clip(command, -self.force_limit, self.force_limit)
        self._commands.appendleft(command)
        return command

    # -- law changes ------------------------------------------------------------------------
    def _ordered_history(self) -> np.ndarray:
        count = min(self._samples, self._history.shape[0])
        if count == 0:
            return np.zeros((0, 6))
        end = self._samples % self._history.shape[0]
        idx = (np.arange(end - count, end)) % self._history.shape[0]
        return self._history[idx]

    def swap_law(self, law: DiscreteLaw) -> None:
        """Change the law without a bump in the commanded force.

        The new law's state is what it would be had it run on the last history_s of input;
        the difference between the old and new outputs at the last sample is then added to
        the output and faded out with time constant blend_time_s.
        """
        if law.sample_rate_hz != self._law.sample_rate_hz:
            raise ValueError('a new law must keep the sample rate; rebuild the controller')
        history = self._ordered_history()
        old_output = self._last_output + (0.0 if self._offset is None else self._offset
                                          / self._fade)
        if len(history):
            before_last = final_state(law.a, law.b, history[:-1], np.zeros(law.states))
            new_output = law.c @ before_last + law.d @ history[-1]
            new_state = law.a @ before_last + law.b @ history[-1]
        else:
            new_output, new_state = np.zeros(6), np.zeros(law.states)
        self._set_law(law)
        self._x = new_state
        self._last_output = new_output
        offset = old_output - new_output
        self._fade = math.exp(-1.0 / (self.blend_time_s * law.sample_rate_hz)) \
            if self.blend_time_s > 0 else 0.0
        self._offset = offset * self._fade if np.max(np.abs(offset)) > 0 else None
