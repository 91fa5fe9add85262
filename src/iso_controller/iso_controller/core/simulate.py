"""Offline closed-loop simulation: the sampled plant, the sampled controller, no ROS.

The loop at sample n (t_n = n / fs):
    1. the sensors read f_s[n] while the actuators apply the command of interval n-1;
    2. the controller turns f_s[n] into the command c[n];
    3. c[n] reaches the actuators plant_delay_samples later and is held (zero-order hold);
    4. the plant advances to t_{n+1} under that force and the base acceleration ramp.
The plant-simulator node runs the same steps over topics.

Two ways to run it, with the same result up to rounding (tested):
    * sample by sample, with the DiscreteController and the rig stepper (SimulatedRig, the
      one the simulator node and the rig emulator use) around the DiscretePlant (any
      setting, force limits included);
    * lifted: the loop is linear when no force limit is set, so it is one discrete LTI
      system, simulated blocks of samples at a time, and its frequency response is exact.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .controller import DiscreteController
from .lti import simulate_lti
from .plant import DiscretePlant
from .simulated_rig import ArrayExcitation, SimulatedRig

__all__ = ['ClosedLoop', 'SimulationResult', 'simulate']


@dataclasses.dataclass
class SimulationResult:
    """Time histories, one row per sample (SI units, rig-frame axes, legs in rig order)."""

    sample_rate_hz: float
    base_accel: np.ndarray       # (N, 6) base acceleration at the rig-frame origin (input)
    payload_accel: np.ndarray    # (N, 6) payload accelerometer (interval mean) at the CoM
    sensor_force: np.ndarray     # (N, 6) f_s per leg
    command: np.ndarray          # (N, 6) commanded force per leg

    @property
    def time(self) -> np.ndarray:
        return np.arange(self.base_accel.shape[0]) / self.sample_rate_hz


class ClosedLoop:
    """The sampled loop as one linear system X[n+1] = A X[n] + B U[n], Y[n] = C X[n] + D U[n].

    State X = [plant state (12), controller state, past commands c[n-1..n-1-Dmax] (6 each),
    previous passive force r[n-1] (6), previous e_dot and base acceleration (12)];
    input U = [a_d[n], a_d[n+1]] (12); output Y = [f_s[n], payload accelerometer[n], c[n],
    extrapolated r[n], base accelerometer[n], c[n-1]] (36): the last two with r_hat the
    inputs a law may take (DiscreteLaw.input_matrices). The base accelerometer reads the
    mean over the interval, (a_d[n-1] + a_d[n]) / 2.
    """

    def __init__(self, plant: DiscretePlant, controller: DiscreteController | None,
                 plant_delay_samples: int = 0):
        self.plant = plant
        self.controller = controller
        self.plant_delay = int(plant_delay_samples)
        law = None if controller is None else controller.law
        self.controller_delay = 0 if controller is None else controller.loop_delay_samples
        self.extrapolation = 0.0 if controller is None else controller.extrapolation
        self.law_states = 0 if law is None else law.states
        self.history = max(self.plant_delay, self.controller_delay) + 1
        sizes = [plant.states, self.law_states, 6 * self.history, 6, 12]
        self._offsets = np.cumsum([0] + sizes)
        self.states = int(self._offsets[-1])
        identity = np.eye(self.states)
        self.A, self.C = self._step(identity, np.zeros((12, self.states)))
        self.B, self.D = self._step(np.zeros((self.states, 12)), np.eye(12))

    def _part(self, x, k):
        return x[self._offsets[k]:self._offsets[k + 1]]

    def _step(self, x, u):
        """The loop's equations on column-stacked states and inputs (linear, so exact)."""
        p = self.plant
        xp, xc, hist, r_prev, last = (self._part(x, k) for k in range(5))
        h = [hist[6 * k:6 * k + 6] for k in range(self.history)]
        sensor = h[self.plant_delay] - p.r_matrix @ xp
        accel = p.accelerometer(xp[6:12], last[:6], last[6:], u[:6])
        base = 0.5 * (last[6:] + u[:6])
        if self.controller is None:
            command = np.zeros_like(sensor)
            xc_next, r, r_hat = xc, np.zeros_like(sensor), np.zeros_like(sensor)
        else:
            law = self.controller.law
            r = h[self.controller_delay] - sensor
            r_hat = (1.0 + self.extrapolation) * r - self.extrapolation * r_prev
            law_input = np.vstack([r_hat] + ([base] if law.uses_base_accel else [])
                                  + ([h[0]] if law.uses_sent_command else []))
            b, d = law.input_matrices()
            command = law.c @ xc + d @ law_input
            xc_next = law.a @ xc + b @ law_input
        applied = command if self.plant_delay == 0 else h[self.plant_delay - 1]
        xp_next = p.phi @ xp + p.gamma_f @ applied + p.gamma_a0 @ u[:6] + p.gamma_a1 @ u[6:]
        x_next = np.vstack([xp_next, xc_next, command] + h[:-1] + [r, xp[6:12], u[:6]])
        return x_next, np.vstack([sensor, accel, command, r_hat, base, h[0]])

    def initial_state(self) -> np.ndarray:
        """X[0] from the current state of the plant and controller objects."""
        x = np.zeros(self.states)
        x[self._offsets[0]:self._offsets[1]] = self.plant.state
        x[self._offsets[4]:self._offsets[4] + 6] = self.plant.last_velocity
        x[self._offsets[4] + 6:] = self.plant.last_base_accel
        if self.controller is not None:
            c = self.controller.state()
            if c.fading:
                raise ValueError('the controller is fading after a law change; the lifted '
                                 'loop cannot represent that, run sample by sample')
            x[self._offsets[1]:self._offsets[2]] = c.law_state
            commands = list(c.commands)
            for k in range(self.history):
                if k < len(commands):
                    x[self._offsets[2] + 6 * k:self._offsets[2] + 6 * k + 6] = commands[k]
            applied = commands[-1] if self.plant_delay == self.controller_delay else None
            if c.r_prev is not None:
                x[self._offsets[3]:self._offsets[4]] = c.r_prev
            elif applied is not None:
                # The first sample has no previous r: the controller extrapolates nothing.
                x[self._offsets[3]:self._offsets[4]] = self.plant.passive_force()
        return x

    def parts(self, x) -> dict:
        """A loop state X split into its named parts (views): plant, law, commands (newest
        first, one row per held sample), r_prev, last_velocity, last_base_accel."""
        o = self._offsets
        return {'plant': x[o[0]:o[1]], 'law': x[o[1]:o[2]],
                'commands': x[o[2]:o[3]].reshape(self.history, 6), 'r_prev': x[o[3]:o[4]],
                'last_velocity': x[o[4]:o[4] + 6], 'last_base_accel': x[o[4] + 6:]}

    def eigenvalues(self) -> np.ndarray:
        return np.linalg.eigvals(self.A)

    def is_stable(self) -> bool:
        return bool(np.max(np.abs(self.eigenvalues())) < 1.0)

    def harmonic_state(self, frequency_hz: float, base_accel: np.ndarray) -> np.ndarray:
        """Steady-state loop state X (states, m) at the sample instants for base
        accelerations a_d(t) = base_accel e^{j w t} (columns of base_accel, (6, m)).

        Exact for the sampled loop: the disturbance is not sampled, it enters the plant
        through its Gamma(w); the rest of the loop (the base accelerometer a law may take)
        sees a_d at the sample instants. The first 6 rows are the payload pose relative to
        the base, e."""
        omega = 2.0 * np.pi * frequency_hz
        z = np.exp(1j * omega * self.plant.dt)
        forcing = (self.B[:, :6] + z * self.B[:, 6:]) @ base_accel.astype(complex)
        forcing[:self.plant.states] = self.plant.harmonic_input(omega) @ base_accel
        return np.linalg.solve(z * np.eye(self.states) - self.A, forcing)


def simulate(plant: DiscretePlant, controller: DiscreteController | None, base_accel,
             plant_delay_samples: int = 0, lifted: bool | None = None) -> SimulationResult:
    """Run the closed loop over a base-acceleration history (N, 6), from the objects' state.

    Args:
        plant: the plant; its state is advanced.
        controller: None for the open loop (zero command); its state is advanced.
        base_accel: (N, 6) base acceleration at the rig-frame origin per sample.
        plant_delay_samples: extra whole samples before a command reaches the actuators.
        lifted: force (True) or forbid (False) the lifted fast path; by default it is used
            whenever the loop is linear (no force limit, no fade in progress).
    """
    base_accel = np.asarray(base_accel, dtype=float)
    if base_accel.ndim != 2 or base_accel.shape[1] != 6:
        raise ValueError(f'base_accel must have shape (N, 6), got {base_accel.shape}')
    linear = controller is None or controller.is_linear
    if lifted is None:
        lifted = linear
    if lifted and not linear:
        raise ValueError('the lifted path needs a linear loop (no force limit)')
    if lifted and controller is not None \
            and plant_delay_samples != controller.loop_delay_samples \
            and controller.state().r_prev is None:
        lifted = False                   # first-sample special case; rare, keep it exact
    if lifted:
        return _simulate_lifted(plant, controller, base_accel, plant_delay_samples)
    return _simulate_stepwise(plant, controller, base_accel, plant_delay_samples)


def _next_rows(base_accel):
    return np.vstack([base_accel[1:], base_accel[-1:]])


def _simulate_stepwise(plant, controller, base_accel, plant_delay):
    count = base_accel.shape[0]
    sensor = np.empty((count, 6))
    accel = np.empty((count, 6))
    command = np.empty((count, 6))
    # The controller's own record of the last applied force is the actuators' only when its
    # delay is the plant's; otherwise the loop starts from rest.
    applied_prev = controller.applied_force().copy() if (
        controller is not None and plant_delay == controller.loop_delay_samples) else None
    rig = SimulatedRig.of_plant(plant, ArrayExcitation(base_accel, plant.sample_rate_hz),
                                extra_delay_samples=plant_delay, applied_force=applied_prev)
    for n in range(count):
        reading = rig.reading()
        sensor[n] = reading.leg_force
        accel[n] = reading.payload_accel
        command[n] = 0.0 if controller is None else controller.step(
            sensor[n], base_accel=reading.base_accel)
        rig.apply(command[n])
    return SimulationResult(plant.sample_rate_hz, base_accel, accel, sensor, command)


def _simulate_lifted(plant, controller, base_accel, plant_delay):
    loop = ClosedLoop(plant, controller, plant_delay)
    x0 = loop.initial_state()
    inputs = np.hstack([base_accel, _next_rows(base_accel)])
    outputs, x_end = simulate_lti(loop.A, loop.B, loop.C, loop.D, inputs, x0)
    # Hand the final state back to the objects so a run can be continued either way.
    end = loop.parts(x_end)
    plant.state = end['plant'].copy()
    plant.last_velocity = end['last_velocity'].copy()
    plant.last_base_accel = end['last_base_accel'].copy()
    if controller is not None:
        # and the controller's input history, which a later law change replays
        controller.set_state(end['law'], end['commands'][:controller.loop_delay_samples + 1],
                             end['r_prev'], inputs=outputs[:, 18:36])
    return SimulationResult(plant.sample_rate_hz, base_accel, outputs[:, 6:12],
                            outputs[:, 0:6], outputs[:, 12:18])
