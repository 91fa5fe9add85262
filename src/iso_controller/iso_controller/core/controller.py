"""The sampled controller: one call per sensor sample, one command out.

It runs a DiscreteLaw on the passive leg force r = f_applied - f_s, where f_applied is the
command it sent loop_delay + 1 samples earlier (the force the actuators were applying when
the sensors were sampled). Two things make the sampled loop match the continuous design:

* delay compensation: the zero-order hold delays the force by half a sample and the loop by
  loop_delay more; extrapolating r by a = 0.5 + loop_delay samples, r + a (r - r_prev),
  cancels that to first order (docs/control_law.md, the section on delay);
* bumpless law changes: a new law (live parameters, new payload) starts from the state it
  would have had if it had always run on the recorded input, and the remaining difference
  in output is faded out over blend_time_s, so the actuators never see a jump.
"""

from __future__ import annotations

import collections
import dataclasses
import math

import numpy as np
import scipy.signal

from .control_law import DiscreteLaw
from .lti import final_state

__all__ = ['ControllerState', 'DEFAULT_REPLAY_S', 'DiscreteController', 'PreparedSwap',
           'reextrapolate']

#: The input a new law's state is replayed over by default, s (prepare_swap).
DEFAULT_REPLAY_S = 1.0


class DiscreteController:
    """Runs a DiscreteLaw sample by sample.

    Args:
        law: the discretised law; its sample rate is the loop's.
        loop_delay_samples: whole samples between a sensor sample and the moment its command
            reaches the actuators, beyond the zero-order hold (0 in lockstep).
        delay_compensation: extrapolate r over the hold and the loop delay.
        force_limit: symmetric actuator force limit, N; None for none.
        blend_time_s: time constant of the fade after a law change, s.
        history_s: input history kept to initialise a new law, s: the longest replay a law
            change can ask for (see prepare_swap's replay_s).
    """

    def __init__(self, law: DiscreteLaw, loop_delay_samples: int = 0,
                 delay_compensation: bool = True, force_limit: float | None = None,
                 blend_time_s: float = 0.02, history_s: float = 10.0):
        if int(loop_delay_samples) != loop_delay_samples or loop_delay_samples < 0:
            raise ValueError(f'loop_delay_samples must be a whole number >= 0, '
                             f'got {loop_delay_samples}')
        if force_limit is not None and not (math.isfinite(force_limit) and force_limit > 0):
            raise ValueError(f'force_limit must be positive (N) or None, got {force_limit}')
        self.loop_delay_samples = int(loop_delay_samples)
        self.delay_compensation = bool(delay_compensation)
        self.force_limit = force_limit
        self.blend_time_s = float(blend_time_s)
        # Per sample every input a law may take: r_hat (6), the base acceleration (6; 0 if
        # not given), the command sent at the sample before (6), so that a new law is
        # replayed on what it will see whichever of them it takes (_input_columns).
        self._history = np.zeros((max(1, int(math.ceil(history_s * law.sample_rate_hz))), 18))
        self._set_law(law)
        self._injection = None
        self.injection_interrupted = False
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

    def _set_law(self, law: DiscreteLaw, propagation: '_Propagation | None' = None) -> None:
        self._law = law
        self._n = law.states
        self._step_matrix = law.step_matrix()
        self._columns = _input_columns(law)
        # a slice where the columns run on (r_hat alone, or all three): a view per step,
        # not a fancy-indexed copy
        first, count = int(self._columns[0]), self._columns.size
        self._step_columns = slice(first, first + count) \
            if np.array_equal(self._columns, np.arange(first, first + count)) else self._columns
        # Built where the law is built (the constructor, prepare_swap: not the loop thread)
        self._propagation = propagation if propagation is not None else _Propagation(law)

    def reset(self) -> None:
        """Forget all state: zero filter states, no command history, no fade in progress.
        An injection in progress is abandoned (injection_interrupted is set)."""
        if self._injection is not None:
            self._injection = None
            self.injection_interrupted = True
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

    # -- identification injection -----------------------------------------------------------
    def inject(self, force) -> None:
        """Add force[k] (N, (K, 6)) to the law's command at the next K samples, before the
        force limit, and record what the identification needs: per sample the force the
        actuators held over the interval ending at it, the sensor forces and, where step() is
        given it, the base acceleration (injection_record). A reset or restart (a fault, the
        supervisor) abandons it."""
        force = np.array(force, dtype=float)
        if force.ndim != 2 or force.shape[1] != 6 or not np.all(np.isfinite(force)):
            raise ValueError(f'an injection must be finite, shape (K, 6), got {force.shape}')
        count = force.shape[0]
        # one row more than injected: the last injected force shows as applied one later
        self._injection = _Injection(force, np.zeros((count + 1, 6)), np.zeros((count + 1, 6)),
                                     np.zeros((count + 1, 6)))
        self.injection_interrupted = False

    @property
    def injecting(self) -> bool:
        return self._injection is not None and not self._injection.done

    def injection_record(self):
        """(applied_force, sensor_force, base_accel) (N, 6) of a finished injection, else
        None; base_accel is None unless every sample of it came with one."""
        record = self._injection
        if record is None or not record.done:
            return None
        return record.applied, record.sensed, None if record.base_missing else record.base

    # -- the loop -------------------------------------------------------------------------
    def step(self, sensor_force, applied_force=None, base_accel=None) -> np.ndarray:
        """One sample: the six leg sensor forces (N) in, the six commanded forces (N) out.

        The passive leg force r = f_applied - f_s (eq. 1) needs the force the actuators held
        over the interval that ends at this sample. By default that is this controller's own
        command from loop_delay_samples + 1 samples ago, which is exact while every command
        arrives on time and unclipped. A rig that reports what it applied (SensorFrame's
        applied_force) gives it here instead, so that a late, missed or saturated command
        does not corrupt r.

        base_accel: the base plate's six-axis acceleration at this sample (SensorFrame's
        base_accel, m/s^2 and rad/s^2), which a law with an accelerometer-aided predictor
        needs (DiscreteLaw.uses_base_accel); recorded for a later law change otherwise.

        Raises:
            ValueError: a sensor or applied force or the base acceleration is NaN or
                infinite, or the law needs the base acceleration and none is given
                (nothing is changed).
        """
        sensor_force = np.asarray(sensor_force, dtype=float)
        if not _all_finite(sensor_force):
            raise ValueError('sensor force is NaN or infinite')
        applied_force, base_accel = self._checked(applied_force, base_accel, (6,))
        if applied_force is None:
            applied_force = self._commands[-1]
        r = applied_force - sensor_force
        injection, slot = self._injection, -1
        if injection is not None and not injection.done:
            slot = injection.index
            injection.record(applied_force, sensor_force, base_accel)
        # the command sent at the last sample is the law's sent-command input
        command = self._law_step(r, base_accel, self._commands[0])
        if self._offset is not None:
            command = command + self._offset
            self._offset *= self._fade
            if np.abs(self._offset).max() < 1e-9:
                self._offset = None
        if self._ramp is not None:            # after restart(): rise from zero
            command = command * self._ramp
            self._ramp = 1.0 - (1.0 - self._ramp) * self._ramp_decay
            if self._ramp > 1.0 - 1e-9:
                self._ramp = None
        if 0 <= slot < injection.force.shape[0]:
            command = command + injection.force[slot]
        limit = self.force_limit
        if limit is not None:
            values = command.tolist()      # the bounds on Python floats: a fifth of np.clip
            if max(values) > limit or min(values) < -limit:
                command = np.minimum(np.maximum(command, -limit), limit)
        self._commands.appendleft(command)
        return command

    def _checked(self, applied_force, base_accel, shape):
        """applied_force and base_accel as float arrays of `shape` (None stays None).

        Raises:
            ValueError: one is NaN or infinite, or the law needs the base acceleration and
                none is given.
        """
        if applied_force is not None:
            applied_force = np.asarray(applied_force, dtype=float).reshape(shape)
            if not _all_finite(applied_force):
                raise ValueError('applied force is NaN or infinite')
        if base_accel is not None:
            base_accel = np.asarray(base_accel, dtype=float).reshape(shape)
            if not _all_finite(base_accel):
                raise ValueError('base acceleration is NaN or infinite')
        elif self._law.uses_base_accel:
            raise ValueError('this law feeds the base acceleration forward (the discrete '
                             "design's predictor) and none was given")
        return applied_force, base_accel

    def _law_step(self, r, base_accel, sent) -> np.ndarray:
        """One sample of the law on r (N), recorded in the input history; its output."""
        r_prev = r if self._r_prev is None else self._r_prev
        self._r_prev = r
        r_hat = r + self.extrapolation * (r - r_prev)
        row = self._history[self._samples % self._history.shape[0]]
        row[:6] = r_hat
        row[6:12] = 0.0 if base_accel is None else base_accel
        row[12:] = sent
        self._samples += 1
        if self._ramp == 0.0 and not r_hat.any():
            self._ramp = None        # starting at rest: the law's output is 0, nothing to ramp
        out = self._step_matrix @ np.concatenate((self._x, row[self._step_columns]))
        self._x = out[:self._n]
        self._last_output = out[self._n:]
        return self._last_output

    def catch_up(self, sensor_force, applied_force=None, base_accel=None) -> int:
        """Run the law over N samples whose commands were not sent (the loop fell behind:
        the target held the last command it got), in a bounded number of products instead
        of N steps: x[k+N] = a^N x[k] + [a^(N-1) B ... a B, B] [u[k]; ...; u[k+N-1]], with
        the powers precomputed for up to CATCH_UP_CHUNK samples at a time.

        sensor_force, applied_force, base_accel: (N, 6) per sample as step() takes them
        (applied_force None: the rig does not report it, so it is this controller's own
        command pipeline, which the missed samples fill with the held command). The sent
        command the law takes at each of them is the held one: what the actuators kept.
        Filters, fades, the ramp and the input history advance as N steps would; the
        commands are not returned (none is sent). An injection in progress is stepped
        sample by sample instead (its record needs every row).

        Returns N. Raises ValueError (nothing changed) as step() does.
        """
        sensor_force = np.asarray(sensor_force, dtype=float).reshape(-1, 6)
        count = sensor_force.shape[0]
        if count == 0:
            return 0
        if self.injecting:
            for k in range(count):
                self.step(sensor_force[k], None if applied_force is None else applied_force[k],
                          None if base_accel is None else base_accel[k])
            return count
        if not math.isfinite(sensor_force.sum()):
            raise ValueError('sensor force is NaN or infinite')
        held = self._commands[0]
        applied_force, base_accel = self._checked(applied_force, base_accel, (-1, 6))
        if applied_force is None:
            pipeline = list(self._commands)[::-1] + [held] * count      # oldest first
            applied_force = np.array(pipeline[:count])
        r = applied_force - sensor_force
        if count <= _STEPWISE_CATCH_UP:
            for k in range(count):            # cheaper than the products for one or two
                self._law_step(r[k], None if base_accel is None else base_accel[k], held)
        else:
            self._propagate(r, base_accel, held)
        self._advance_blends(count)
        for _ in range(min(count, len(self._commands))):
            self._commands.appendleft(held)
        return count

    def _propagate(self, r, base_accel, held) -> None:
        """catch_up's law over the rows of r (N, 6) in products (_Propagation), the input
        history and r_prev kept as N _law_step calls would keep them."""
        count = r.shape[0]
        previous = np.vstack([r[:1] if self._r_prev is None else self._r_prev[None], r[:-1]])
        rows = np.zeros((count, 18))
        rows[:, :6] = r + self.extrapolation * (r - previous)
        if base_accel is not None:
            rows[:, 6:12] = base_accel
        rows[:, 12:] = held
        size = self._history.shape[0]
        self._history[(self._samples + np.arange(max(0, count - size), count)) % size] = \
            rows[-size:]
        self._samples += count
        self._r_prev = r[-1].copy()
        if self._ramp == 0.0 and not rows[:, :6].any():
            self._ramp = None
        if self._n:
            inputs = rows[:, self._columns]
            x = self._propagation.advance(self._x, inputs[:-1])
            out = self._step_matrix @ np.concatenate([x, inputs[-1]])
            self._x, self._last_output = out[:self._n], out[self._n:]
        else:
            self._last_output = self._step_matrix @ rows[-1, self._columns]

    def _advance_blends(self, count: int) -> None:
        """A law change's fade and a restart's ramp, advanced by `count` samples."""
        if self._offset is not None:
            self._offset = self._offset * self._fade ** count
            if np.abs(self._offset).max() < 1e-9:
                self._offset = None
        if self._ramp is not None:
            self._ramp = 1.0 - (1.0 - self._ramp) * self._ramp_decay ** count
            if self._ramp > 1.0 - 1e-9:
                self._ramp = None

    # -- state, for the lifted simulator and checkpoints ----------------------------------
    @property
    def is_linear(self) -> bool:
        """True while the controller is one LTI system: no force limit, no fade, no ramp."""
        return (self.force_limit is None and self._offset is None and self._ramp is None
                and not self.injecting)

    def state(self) -> 'ControllerState':
        """The loop-relevant state as plain arrays (copies)."""
        return ControllerState(law_state=self._x.copy(),
                               commands=np.array(list(self._commands)),
                               r_prev=None if self._r_prev is None else self._r_prev.copy(),
                               fading=self._offset is not None)

    def set_state(self, law_state, commands, r_prev, inputs=None) -> None:
        """Continue from a state computed elsewhere (the lifted simulator): the law's state,
        the command pipeline (newest first, loop_delay_samples + 1 rows), the last r and
        optionally the inputs of the samples run meanwhile (oldest first; kept as the
        history a later law change replays): r_hat (N, 6), or r_hat, the base
        acceleration and the command sent at the sample before (N, 18), as ClosedLoop's
        outputs give them."""
        commands = np.asarray(commands, dtype=float)
        if commands.shape != (self.loop_delay_samples + 1, 6):
            raise ValueError(f'commands must have shape ({self.loop_delay_samples + 1}, 6), '
                             f'got {commands.shape}')
        self._x = np.array(law_state, dtype=float)
        self._commands = collections.deque([row.copy() for row in commands],
                                           maxlen=self.loop_delay_samples + 1)
        self._r_prev = None if r_prev is None else np.array(r_prev, dtype=float)
        if inputs is not None:
            inputs = np.asarray(inputs, dtype=float)
            if inputs.shape[1] == 6:
                inputs = np.hstack([inputs, np.zeros((inputs.shape[0], 12))])
            size = self._history.shape[0]
            recent = inputs[-size:]
            slots = (self._samples + np.arange(inputs.shape[0] - recent.shape[0],
                                               inputs.shape[0])) % size
            self._history[slots] = recent
            self._samples += inputs.shape[0]

    # -- law changes ------------------------------------------------------------------------
    def _ordered_history(self, end_sample: int | None = None, margin: int = 0,
                         last: int | None = None) -> np.ndarray:
        """Inputs [r_hat, base acceleration, sent command] (18 columns) of the samples
        before end_sample (default: all run), oldest first; margin rows at the old end are
        left out (they may be overwritten meanwhile); at most the `last` newest rows when
        given."""
        size = self._history.shape[0]
        end_sample = self._samples if end_sample is None else end_sample
        count = max(0, min(end_sample, size - margin))
        if last is not None:
            count = min(count, last)
        if count == 0:
            return np.zeros((0, 18))
        idx = np.arange(end_sample - count, end_sample) % size
        return self._history[idx]

    def input_history(self) -> np.ndarray:
        """The recorded inputs r_hat (oldest first, at most history_s of them), (N, 6) N."""
        return self._ordered_history()[:, :6].copy()

    def switch_law(self, law: DiscreteLaw, law_state=None) -> None:
        """Change the law abruptly, its state set to law_state (zero by default): no
        replay, no fade. What swap_law avoids; for a controller known to be at rest."""
        self._set_law(law)
        self._x = np.zeros(law.states) if law_state is None else np.array(law_state, float)
        self._offset = None

    def _extrapolation_for(self, delay_compensation: bool | None) -> float:
        if delay_compensation is None:
            return self.extrapolation
        return 0.5 + self.loop_delay_samples if delay_compensation else 0.0

    def prepare_swap(self, law: DiscreteLaw, concurrent: bool = True,
                     delay_compensation: bool | None = None,
                     replay_s: float = DEFAULT_REPLAY_S) -> 'PreparedSwap':
        """The expensive half of a bumpless law change, safe to run in another thread while
        this controller keeps stepping: the new law's state after replaying the recorded
        input up to the sample count read at the start (the last of those samples is left
        for commit_swap, which needs the new law's output for it). commit_swap() finishes
        at a sample boundary, replaying only the few samples run since.

        delay_compensation: the new law's (None: unchanged). A law with its own predictor
        (the discrete design) runs on r, not on the extrapolated r: the recorded input is
        then replayed as the new law will see it.

        replay_s: how much of the recorded input the new law's state is replayed over, s
        (at most history_s). The new law starts from zero that long ago; its slowest poles
        forget that start as e^(-t/tau). 1 s suits the continuous design and the baseline
        (measured bumpless in test_nodes_closed_loop; a 5 s replay made the switch to the
        decentralized baseline step twice as much as the law itself does); the discrete
        design needs 10 s (settings.replay_seconds): its predictors' model of each mode
        forgets a start at the mode's own passive decay (1.15/s for the default rig's 42 Hz
        modes), and 5 s left a bump 1.6x the law's own steps at 1 kHz with one extra
        sample (10 s: 1.0x)."""
        if law.sample_rate_hz != self._law.sample_rate_hz:
            raise ValueError('a new law must keep the sample rate; rebuild the controller')
        end = self._samples
        # A stepping thread may overwrite the oldest rows while we copy: leave a margin.
        margin = min(1000, self._history.shape[0] // 2) if concurrent else 0
        new = self._extrapolation_for(delay_compensation)
        rows = max(1, int(round(replay_s * self._law.sample_rate_hz)))
        history = _reextrapolated(self._ordered_history(end, margin=margin, last=rows),
                                  self.extrapolation, new)
        b, _ = law.input_matrices()
        state = final_state(law.a, b, history[:-1, _input_columns(law)],
                            np.zeros(law.states))
        return PreparedSwap(law, state, max(0, end - 1), delay_compensation,
                            _Propagation(law))

    def commit_swap(self, prepared: 'PreparedSwap') -> None:
        """Install a prepared law without a bump: replay the samples run since it was
        prepared, then add the difference between the old and new outputs at the last
        sample and fade it out with time constant blend_time_s. The delay compensation
        changes here too when the prepared swap says so (the recorded rows before this
        sample keep the old extrapolation; only a law change within history_s replays
        them, and its fade covers that)."""
        law = prepared.law
        catch_up = self._samples - prepared.end_sample
        if not 0 <= catch_up < self._history.shape[0]:
            raise ValueError('prepared law change is stale: prepare it again')
        new = self._extrapolation_for(prepared.delay_compensation)
        rows = self._ordered_history(last=catch_up)
        if new != self.extrapolation:
            # The conversion recovers r recursively: start it some rows earlier.
            rows = _reextrapolated(
                self._ordered_history(last=catch_up + _REEXTRAPOLATION_LEAD),
                self.extrapolation, new)[-catch_up:] if catch_up else rows
        if prepared.delay_compensation is not None:
            self.delay_compensation = bool(prepared.delay_compensation)
        state, new_output = prepared.state, np.zeros(6)
        b, d = law.input_matrices()
        for row in rows[:, _input_columns(law)]:
            new_output = law.c @ state + d @ row
            state = law.a @ state + b @ row
        old_output = self._last_output + (0.0 if self._offset is None else self._offset
                                          / self._fade)
        self._set_law(law, prepared.propagation)
        self._x = state
        self._last_output = new_output
        offset = old_output - new_output
        self._fade = math.exp(-1.0 / (self.blend_time_s * law.sample_rate_hz)) \
            if self.blend_time_s > 0 else 0.0
        self._offset = offset * self._fade if np.max(np.abs(offset)) > 0 else None

    def swap_law(self, law: DiscreteLaw, delay_compensation: bool | None = None,
                 replay_s: float = DEFAULT_REPLAY_S) -> None:
        """Change the law without a bump in the commanded force.

        The new law's state is what it would be had it run on the last history_s of input;
        the difference between the old and new outputs at the last sample is then added to
        the output and faded out with time constant blend_time_s. delay_compensation: the
        new law's, None to keep it (see prepare_swap).
        """
        self.commit_swap(self.prepare_swap(law, concurrent=False,
                                           delay_compensation=delay_compensation,
                                           replay_s=replay_s))


#: Rows a re-extrapolation starts early: the recovery of r from r_hat forgets its unknown
#: start as (a / (1 + a))^n, below 1e-14 after 64 rows for a loop delay up to 2 samples.
_REEXTRAPOLATION_LEAD = 64


def _all_finite(values: np.ndarray) -> bool:
    """Whether every entry is finite, in one sum: a sum is NaN or infinite exactly when an
    entry is (or, for finite values that overflow, beyond 1e307, refused too). A sample's
    vector is summed as Python floats: a fifth of numpy's reduction on six values."""
    if values.ndim == 1:
        return math.isfinite(sum(values.tolist()))
    return math.isfinite(values.sum())


def _input_columns(law: DiscreteLaw) -> np.ndarray:
    """The history columns (r_hat 0-5, base acceleration 6-11, sent command 12-17) that
    make the law's input, in its order (DiscreteLaw.input_matrices)."""
    columns = [np.arange(6)]
    if law.uses_base_accel:
        columns.append(np.arange(6, 12))
    if law.uses_sent_command:
        columns.append(np.arange(12, 18))
    return np.concatenate(columns)


def _reextrapolated(rows: np.ndarray, old: float, new: float) -> np.ndarray:
    """History rows [r_hat, base acceleration, sent command] with r_hat re-extrapolated
    (reextrapolate)."""
    if old == new or rows.shape[0] == 0:
        return rows
    return np.hstack([reextrapolate(rows[:, :6], old, new), rows[:, 6:]])


def reextrapolate(r_hat: np.ndarray, old: float, new: float) -> np.ndarray:
    """Inputs r_hat = r + old (r - r_prev) (rows oldest first) as r + new (r - r_prev).

    r is recovered by r[n] = (r_hat[n] + old r[n-1]) / (1 + old), a stable first-order
    recursion (its start, unknown, taken as r_hat[0], is forgotten geometrically)."""
    r_hat = np.asarray(r_hat, dtype=float)
    if old == new or r_hat.shape[0] == 0:
        return r_hat
    r = scipy.signal.lfilter([1.0 / (1.0 + old)], [1.0, -old / (1.0 + old)], r_hat, axis=0,
                             zi=np.full((1, r_hat.shape[1]), old / (1.0 + old))
                             * r_hat[:1])[0]
    r_prev = np.vstack([r[:1], r[:-1]])
    return r + new * (r - r_prev)


@dataclasses.dataclass
class _Injection:
    """An injection in progress: the force to add, and the record, one row per sample."""

    force: np.ndarray
    applied: np.ndarray
    sensed: np.ndarray
    base: np.ndarray
    index: int = 0            # rows recorded so far
    base_missing: bool = False    # a sample came without its base acceleration

    @property
    def done(self) -> bool:
        return self.index >= self.applied.shape[0]

    def record(self, applied_force, sensor_force, base_accel=None) -> None:
        self.applied[self.index] = applied_force
        self.sensed[self.index] = sensor_force
        if base_accel is None:
            self.base_missing = True
        else:
            self.base[self.index] = base_accel
        self.index += 1


@dataclasses.dataclass(frozen=True)
class PreparedSwap:
    """A law with its state replayed up to (not including) sample end_sample, and the
    delay compensation it runs with (None: the controller's)."""

    law: DiscreteLaw
    state: np.ndarray
    end_sample: int
    delay_compensation: bool | None = None
    propagation: '_Propagation | None' = None


#: Samples one product of catch_up covers; longer backlogs take one product per chunk.
CATCH_UP_CHUNK = 64
#: Backlogs up to this many samples are stepped one by one (fewer numpy calls than the
#: products: bench/bench_loop_costs.py).
_STEPWISE_CATCH_UP = 2


class _Propagation:
    """a^k (k <= CATCH_UP_CHUNK) and [a^(K-1) B, ..., a B, B] of a law: catch_up's
    k-sample propagation as two products. Built once per law (about a millisecond for the
    discrete design's states), outside the loop thread."""

    def __init__(self, law: DiscreteLaw):
        b, _ = law.input_matrices()
        n, m, chunk = law.states, b.shape[1], CATCH_UP_CHUNK
        self.inputs = m
        self.powers = np.empty((chunk + 1, n, n))
        self.powers[0] = np.eye(n)
        for k in range(1, chunk + 1):
            self.powers[k] = law.a @ self.powers[k - 1]
        self.tail = np.hstack([self.powers[chunk - 1 - j] @ b for j in range(chunk)]) \
            if n else np.zeros((0, chunk * m))

    def advance(self, x: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """The state after the rows of `inputs` ((k, m), oldest first), from state x."""
        m, chunk = self.inputs, CATCH_UP_CHUNK
        for start in range(0, inputs.shape[0], chunk):
            block = inputs[start:start + chunk]
            k = block.shape[0]
            x = self.powers[k] @ x + self.tail[:, (chunk - k) * m:] @ block.ravel()
        return x


@dataclasses.dataclass(frozen=True)
class ControllerState:
    """law_state: the law's filter states; commands: the command pipeline, newest first;
    r_prev: the last passive force (None before the first sample); fading: a law change's
    fade is in progress (not representable as a linear state)."""

    law_state: np.ndarray
    commands: np.ndarray
    r_prev: np.ndarray | None
    fading: bool
