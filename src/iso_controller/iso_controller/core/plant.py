"""The mechanism as a sampled plant: the full 6-DOF model with base excitation (eq. 4).

In the coordinates e = q - T d (payload pose relative to the pose that moves rigidly with
the base, so that l = J e), eq. 4 with massless legs reads

    M e_dd + D e_d + K e = J^T f - M T a_d

with a_d the base acceleration (twist at the rig-frame origin). This is why the disturbance
is a base acceleration, as in the paper's simulation (Sec. IV). The measured quantities:

    r   = k J e + c J e_d          passive leg force (spring and damper, eq. 1)
    f_s = f - r                    force sensor (eq. 1), N
    q_dd = M^-1 J^T f_s            payload acceleration at its centre of mass, m/s^2, rad/s^2

The accelerometer reading at t_n is the mean acceleration over the sample interval that
ends there, (q_dot[n] - q_dot[n-1]) / dt, as an integrating (anti-aliased) sensor gives: the
instantaneous q_dd jumps with every held force step (the actuators cancel the leg springs
to 0.1 %, so each step is large against the residual), and its value at a sample instant
says little about the motion. The base reading is averaged the same way.

Discretisation is exact for the actuator force held between samples (zero-order hold) and
for a base acceleration that is linear between samples (first-order hold).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from .mechanism import MechanismModel

__all__ = ['DiscretePlant', 'continuous_plant']


def continuous_plant(model: MechanismModel):
    """(A, B_f, B_a, R, Q): x_dot = A x + B_f f + B_a a_d; r = R x; q_dd = Q (f - r).

    State x = [e, e_dot] (12), SI units.
    """
    m_inv = np.linalg.inv(model.M)
    a = np.block([[np.zeros((6, 6)), np.eye(6)], [-m_inv @ model.K, -m_inv @ model.D]])
    b_f = np.vstack([np.zeros((6, 6)), m_inv @ model.J.T])
    b_a = np.vstack([np.zeros((6, 6)), -model.T])
    rig = model.rig
    legs = model.J if model.leg_scale is None else model.leg_scale[:, None] * model.J
    r = np.hstack([rig.stiffness * legs, rig.damping * legs])
    return a, b_f, b_a, r, m_inv @ model.J.T


class DiscretePlant:
    """The 6-DOF plant sampled at sample_rate_hz; holds its own state.

    One sample period n -> n+1: the actuators apply a constant force (the command the loop
    delivers for this interval) and the base acceleration goes linearly from a[n] to a[n+1].
    """

    def __init__(self, model: MechanismModel, sample_rate_hz: float):
        if not (np.isfinite(sample_rate_hz) and sample_rate_hz > 0.0):
            raise ValueError(f'sample rate must be positive, got {sample_rate_hz}')
        self.model = model
        self.sample_rate_hz = float(sample_rate_hz)
        self.dt = 1.0 / self.sample_rate_hz
        a, b_f, b_a, self.r_matrix, self.accel_matrix = continuous_plant(model)
        self._a, self._b_a = a, b_a
        n = a.shape[0]
        # exp of [[A, B_f, B_a, 0], [0, 0, 0, 0], [0, 0, 0, I/dt], [0, 0, 0, 0]] * dt gives the
        # hold integrals: ZOH for f, and for the ramp of a_d the two first-order-hold terms.
        big = np.zeros((n + 18, n + 18))
        big[:n, :n] = a
        big[:n, n:n + 6] = b_f
        big[:n, n + 6:n + 12] = b_a
        big[n + 6:n + 12, n + 12:n + 18] = np.eye(6) / self.dt
        e = scipy.linalg.expm(big * self.dt)
        self.phi = e[:n, :n]
        self.gamma_f = e[:n, n:n + 6]
        gamma_1 = e[:n, n + 6:n + 12]
        gamma_2 = e[:n, n + 12:n + 18]
        self.gamma_a0 = gamma_1 - gamma_2
        self.gamma_a1 = gamma_2
        self.reset()

    @property
    def states(self) -> int:
        return self.phi.shape[0]

    def reset(self) -> None:
        self.state = np.zeros(self.states)
        self.last_velocity = np.zeros(6)     # e_dot one sample ago
        self.last_base_accel = np.zeros(6)   # base acceleration one sample ago

    def passive_force(self) -> np.ndarray:
        """r = k l + c l_dot per leg, N."""
        return self.r_matrix @ self.state

    def sensor_force(self, applied: np.ndarray) -> np.ndarray:
        """f_s = f - r (eq. 1) while the actuators apply `applied`, N."""
        return applied - self.r_matrix @ self.state

    def accelerometer(self, velocity, last_velocity, last_base_accel, base_accel):
        """Mean payload acceleration over the interval ending now, from its two ends.

        (e_dot[n] - e_dot[n-1]) / dt plus the base's mean, T (a[n-1] + a[n]) / 2 (exact for
        the first-order hold of the base acceleration). Works on vectors and on columns,
        so the lifted loop uses the same formula.
        """
        return ((velocity - last_velocity) * self.sample_rate_hz
                + self.model.T @ (0.5 * (last_base_accel + base_accel)))

    def payload_acceleration(self, base_accel: np.ndarray) -> np.ndarray:
        """Accelerometer reading at its centre of mass [m/s^2 x3, rad/s^2 x3]."""
        return self.accelerometer(self.state[6:], self.last_velocity, self.last_base_accel,
                                  base_accel)

    def advance(self, applied: np.ndarray, base_accel: np.ndarray,
                base_accel_next: np.ndarray) -> None:
        """Move one sample on, the actuators applying `applied` throughout."""
        self.last_velocity = self.state[6:].copy()
        self.last_base_accel = np.array(base_accel, dtype=float)
        self.state = (self.phi @ self.state + self.gamma_f @ applied
                      + self.gamma_a0 @ base_accel + self.gamma_a1 @ base_accel_next)

    def harmonic_input(self, omega: float) -> np.ndarray:
        """Gamma(omega) such that x[n+1] = Phi x[n] + ... + Gamma a e^{j omega t_n} exactly.

        For a base acceleration a e^{j omega t}: the integral over one period of
        e^{A (dt - tau)} B_a e^{j omega tau} d tau
        = (j omega I - A)^-1 (e^{j omega dt} I - Phi) B_a.
        """
        n = self.states
        return np.linalg.solve(1j * omega * np.eye(n) - self._a,
                               (np.exp(1j * omega * self.dt) * np.eye(n) - self.phi) @ self._b_a)
