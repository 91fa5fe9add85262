"""The simulated rig, sample by sample, without ROS: the one plant stepper.

Wraps the core's DiscretePlant (the exact sampled 6-DOF model with base excitation) with
what a real rig adds: an actuator force limit, sensor noise and bias, extra loop delay, and a
"true" payload that may differ from what the controller believes. The offline loop
(core/simulate.py, sample by sample), the simulator node (iso_plant_sim) and the UDP rig
emulator (iso_rig_emulator) all step the plant through this class, so that a lockstep run
over topics or UDP reproduces the offline loop exactly. The timing:

    reading(n)   leg forces f_s[n] = f_applied[n-1] - r[n], plate accelerations over the
                 interval ending at t_n
    apply(u)     the actuators hold u (after delay and limit) over [t_n, t_n+1); n += 1
"""

from __future__ import annotations

import collections
import dataclasses
import functools

import numpy as np

from .excitation import BaseExcitation
from .mechanism import mechanism_model
from .plant import DiscretePlant
from .rig import Rig

__all__ = ['ArrayExcitation', 'SensorErrors', 'SensorReading', 'SimulatedRig']

#: Samples of base excitation computed at a time: BaseExcitation.samples costs tens of
#: microseconds per call whatever the count, too much to pay every sample at 10 kHz.
_CHUNK = 1024


class ArrayExcitation:
    """A recorded base-acceleration history as an excitation: a[n] = base_accel[n].

    After the last row the last row holds (the offline loop's a[N] for the final ramp), so
    a run of N samples needs only the N rows it reads. Same `samples(start, count)` and
    `sample_rate_hz` as BaseExcitation.

    Args:
        base_accel: (N, 6) base acceleration at the rig-frame origin, m/s^2 and rad/s^2.
        sample_rate_hz: the rate the rows are sampled at, Hz.
    """

    def __init__(self, base_accel, sample_rate_hz: float):
        base_accel = np.asarray(base_accel, dtype=float)
        if base_accel.ndim != 2 or base_accel.shape[1] != 6:
            raise ValueError(f'base_accel must have shape (N, 6), got {base_accel.shape}')
        self.base_accel = base_accel
        self.sample_rate_hz = float(sample_rate_hz)

    def samples(self, start: int, count: int) -> np.ndarray:
        rows = self.base_accel.shape[0]
        if rows == 0:
            return np.zeros((int(count), 6))
        index = np.clip(np.arange(int(start), int(start) + int(count)), 0, rows - 1)
        return self.base_accel[index]


@dataclasses.dataclass(frozen=True)
class SensorErrors:
    """What the sensors add to the truth: Gaussian noise (seeded) and a constant bias.

    force_noise_std_n: N per leg; force_bias_n: (6,) N; accel_noise_std: m/s^2 (rad/s^2).
    """

    force_noise_std_n: float = 0.0
    force_bias_n: tuple = (0.0,) * 6
    accel_noise_std: float = 0.0
    seed: int = 0

    def __post_init__(self):
        bias = np.asarray(self.force_bias_n, dtype=float)
        if bias.shape != (6,) or not np.all(np.isfinite(bias)):
            raise ValueError(
                f'force_bias_n must be six finite numbers (N), got {self.force_bias_n}')
        for name in ('force_noise_std_n', 'accel_noise_std'):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f'{name} must be finite and >= 0, got {value}')

    @functools.cached_property
    def active(self) -> bool:
        # Asked every sample; computing it costs microseconds the 10 kHz loops do not have.
        return bool(self.force_noise_std_n or self.accel_noise_std
                    or np.any(np.asarray(self.force_bias_n)))


@dataclasses.dataclass
class SensorReading:
    """One sample: leg forces (6) in N; base and payload acceleration (6) in m/s^2, rad/s^2;
    the force the actuators held over the interval that ends at this sample (6) in N."""

    index: int
    leg_force: np.ndarray
    base_accel: np.ndarray
    payload_accel: np.ndarray
    applied_force: np.ndarray


class SimulatedRig:
    """The plant of `rig` at sample_rate_hz driven by `excitation`.

    Args:
        rig: the true mechanism and payload.
        sample_rate_hz: sample rate, Hz.
        excitation: base excitation, a BaseExcitation or an ArrayExcitation (its sample
            rate must match).
        force_limit_n: actuator saturation, N (None: none).
        extra_delay_samples: whole samples a command waits before the actuators apply it.
        sensor_errors: noise and bias of the sensors.
        plant: step this DiscretePlant (its state carries on, and is advanced in place)
            instead of a new one at rest; it must be of `rig` at sample_rate_hz.
        applied_force: the force (6, N) the actuators held over the interval that ends at
            the first sample (default zero), for a run that continues an earlier one.
    """

    def __init__(self, rig: Rig, sample_rate_hz: float, excitation: BaseExcitation,
                 force_limit_n: float | None = None, extra_delay_samples: int = 0,
                 sensor_errors: SensorErrors = SensorErrors(), *,
                 plant: DiscretePlant | None = None, applied_force=None):
        if excitation.sample_rate_hz != sample_rate_hz:
            raise ValueError('excitation and rig sample rates differ')
        if plant is not None and plant.sample_rate_hz != float(sample_rate_hz):
            raise ValueError('plant and rig sample rates differ')
        self.sample_rate_hz = float(sample_rate_hz)
        self.rig = rig
        self.plant = plant if plant is not None else \
            DiscretePlant(mechanism_model(rig), sample_rate_hz)
        self.force_limit_n = force_limit_n
        self.sensor_errors = sensor_errors
        self._rng = np.random.default_rng(sensor_errors.seed)
        self.index = 0
        self._applied = np.zeros(6) if applied_force is None else \
            np.array(applied_force, dtype=float)
        self._in_flight = collections.deque([np.zeros(6)] * int(extra_delay_samples))
        self._set_chunks(excitation, 0)
        self._base = self._chunk[0], self._chunk[1]
        self._reading = None
        self.saturated_samples = 0

    @classmethod
    def of_plant(cls, plant: DiscretePlant, excitation, **kwargs) -> 'SimulatedRig':
        """Step an existing plant (its state carries on): the offline loop's use."""
        return cls(plant.model.rig, plant.sample_rate_hz, excitation, plant=plant, **kwargs)

    def _set_chunks(self, excitation, start: int) -> None:
        self.excitation = excitation
        self._chunk_start = start
        self._chunk = excitation.samples(start, _CHUNK + 1)

    def _base_pair(self, n: int):
        """(a[n], a[n+1]) of the excitation, m/s^2 and rad/s^2."""
        k = n - self._chunk_start
        if not 0 <= k < _CHUNK:
            self._set_chunks(self.excitation, n)
            k = 0
        return self._chunk[k], self._chunk[k + 1]

    @property
    def extra_delay_samples(self) -> int:
        return len(self._in_flight)

    @property
    def applied_force(self) -> np.ndarray:
        """Force the actuators applied over the last interval, N."""
        return self._applied

    @property
    def base_accel_input(self) -> np.ndarray:
        """The excitation a[n] at the current sample (the truth, before any sensor), m/s^2
        and rad/s^2."""
        return self._base[0]

    def reading(self) -> SensorReading:
        """The sensors at the current sample (computed once per sample)."""
        if self._reading is None:
            plant = self.plant
            base_now = self._base[0]
            leg_force = plant.sensor_force(self._applied)
            payload = plant.payload_acceleration(base_now)
            # mean over the interval ending now, like the payload's (exact for the FOH)
            base = 0.5 * (plant.last_base_accel + base_now)
            errors = self.sensor_errors
            if errors.active:
                leg_force = (leg_force + np.asarray(errors.force_bias_n)
                             + errors.force_noise_std_n * self._rng.standard_normal(6))
                payload = payload + errors.accel_noise_std * self._rng.standard_normal(6)
                base = base + errors.accel_noise_std * self._rng.standard_normal(6)
            self._reading = SensorReading(self.index, leg_force, base, payload,
                                          self._applied.copy())
        return self._reading

    def apply(self, command) -> np.ndarray:
        """The command answering the current sample (6, N); hold it over the next interval.

        Returns the force the actuators apply over that interval (after delay and limit), N.
        """
        command = np.asarray(command, dtype=float)
        if self._in_flight:
            self._in_flight.appendleft(command)
            command = self._in_flight.pop()
        if self.force_limit_n is not None:
            clipped = np.clip(command, -self.force_limit_n, self.force_limit_n)
            if np.any(clipped != command):
                self.saturated_samples += 1
            command = clipped
        self.reading()                     # the sensors saw the state before this interval
        self.plant.advance(command, self._base[0], self._base[1])
        self._applied = command
        self.index += 1
        self._base = self._base_pair(self.index)
        self._reading = None
        return command

    def set_excitation(self, excitation) -> None:
        """Change the disturbance from the next sample on (its clock is absolute time)."""
        self._set_chunks(excitation, self.index + 1)
        self._base = self._base[0], self._chunk[0]

    def set_payload(self, mass: float, center_of_mass, inertia) -> Rig:
        """Change the true payload; the motion state carries over. Returns the new rig."""
        rig = self.rig.with_payload(mass, center_of_mass, inertia)
        plant = DiscretePlant(mechanism_model(rig), self.sample_rate_hz)
        plant.state = self.plant.state.copy()
        plant.last_velocity = self.plant.last_velocity.copy()
        plant.last_base_accel = self.plant.last_base_accel.copy()
        self.plant, self.rig = plant, rig
        self._reading = None
        return rig
