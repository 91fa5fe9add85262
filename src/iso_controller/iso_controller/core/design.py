"""Controller design in modal space: the gains of eq. 26 and the analytic transmissibilities.

All frequencies are in rad/s unless a name ends in ``_hz``. ``s`` arguments are complex
Laplace variables (for a frequency response, ``s = 1j * 2 * pi * f``).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

__all__ = [
    'DesignError',
    'ModalGains',
    'decentralized_damping',
    'decentralized_gains',
    'isotropic_gains',
    'transmissibility_decentralized',
    'transmissibility_isotropic',
    'transmissibility_modal',
    'transmissibility_pii',
]


class DesignError(ValueError):
    """A design (eta, corner frequency, damping) that cannot be realised on this mechanism."""


@dataclasses.dataclass(frozen=True)
class ModalGains:
    """Gains of the sub-controllers N_i(s) = g_P + g_I / s + g_II / s^2 (eq. 21), one per mode.

    Units: g_P dimensionless, g_I 1/s, g_II 1/s^2 (N_i multiplies a force by a force).
    """

    g_P: np.ndarray
    g_I: np.ndarray
    g_II: np.ndarray

    def __post_init__(self):
        for name in ('g_P', 'g_I', 'g_II'):
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=float))

    def controller(self, s):
        """N_i(s) for every mode: array of shape s.shape + (modes,)."""
        s = np.asarray(s, dtype=complex)[..., None]
        return self.g_P + self.g_I / s + self.g_II / s ** 2


def isotropic_gains(omega, c_over_k: float, eta: float, corner: float,
                    damping_ratio: float) -> ModalGains:
    """Gains that give every mode the transmissibility of eq. 27 (eq. 26).

        g_II,i = omega_i^2 (1/eta - 1)
        g_P,i  = omega_i^2 / (eta omega_c^2) - 1
        g_I,i  = omega_i^2 (2 zeta_a / (eta omega_c) - c/k)

    Args:
        omega: natural frequencies, rad/s.
        c_over_k: leg damping over stiffness, s.
        eta: rate of low-frequency transmissibility, in (0, 1).
        corner: corner frequency omega_c, rad/s.
        damping_ratio: active damping ratio zeta_a, > 0.

    Raises:
        DesignError: a parameter out of range, or a design that needs a negative gain. The
            closed loop of eq. 27 is stable for every design that passes (eq. 28).
    """
    omega = np.asarray(omega, dtype=float)
    for name, value in (('eta', eta), ('corner frequency', corner),
                        ('damping ratio', damping_ratio)):
        if not (isinstance(value, (int, float)) and math.isfinite(value)):
            raise DesignError(f'{name} must be a finite number, got {value!r}')
    if not 0.0 < eta < 1.0:
        raise DesignError(f'eta must be in (0, 1) (eta = 1 means no isolation gain below the '
                          f'corner, 0 infinite gain), got {eta}')
    if corner <= 0.0:
        raise DesignError(f'corner frequency must be positive, got {corner / (2 * math.pi)} Hz')
    if damping_ratio <= 0.0:
        raise DesignError(f'damping ratio must be positive (eq. 28: stable only for '
                          f'zeta_a > 0), got {damping_ratio}')
    # g_P > 0  <=>  omega_c < omega_i / sqrt(eta) for the lowest mode.
    corner_limit = omega.min() / math.sqrt(eta)
    if corner >= corner_limit:
        raise DesignError(
            f'corner frequency {corner / (2 * math.pi):.4g} Hz needs a negative proportional '
            f'gain g_P for the {omega.min() / (2 * math.pi):.4g} Hz mode; with eta = {eta:g} it '
            f'must stay below omega_1 / sqrt(eta) = {corner_limit / (2 * math.pi):.4g} Hz')
    # g_I > 0  <=>  2 zeta / (eta omega_c) > c/k.
    if 2.0 * damping_ratio / (eta * corner) <= c_over_k:
        raise DesignError(
            f'damping ratio {damping_ratio:g} is below the passive damping of the legs at this '
            f'corner: g_I would be negative; need zeta_a > eta omega_c c/k / 2 = '
            f'{eta * corner * c_over_k / 2:.4g}')
    w2 = omega ** 2
    return ModalGains(g_P=w2 / (eta * corner ** 2) - 1.0,
                      g_I=w2 * (2.0 * damping_ratio / (eta * corner) - c_over_k),
                      g_II=w2 * (1.0 / eta - 1.0))


def decentralized_gains(g_i: float, modes: int = 6) -> ModalGains:
    """The same integral controller H(s) = g_I / s in every leg (eq. 13)."""
    if not (math.isfinite(g_i) and g_i >= 0.0):
        raise DesignError(f'decentralized g_I must be finite and >= 0, got {g_i}')
    return ModalGains(g_P=np.zeros(modes), g_I=np.full(modes, float(g_i)),
                      g_II=np.zeros(modes))


def decentralized_damping(omega, g_i: float, c_over_k: float) -> np.ndarray:
    """Active damping ratios under H(s) = g_I / s: g_I / (2 omega_i) + (c/2k) omega_i (eq. 14)."""
    omega = np.asarray(omega, dtype=float)
    return g_i / (2.0 * omega) + 0.5 * c_over_k * omega


def transmissibility_modal(s, omega, c_over_k: float, loop_gain):
    """q_Phi,i / d_Phi,i for a modal loop gain N_i(s) (eq. 15; eq. 12 with N_i = H).

    Args:
        s: Laplace variable(s), any shape.
        omega: natural frequencies (modes,), rad/s.
        loop_gain: N_i(s) with shape s.shape + (modes,), or broadcastable to it.

    Returns:
        Complex array of shape s.shape + (modes,).
    """
    s = np.asarray(s, dtype=complex)[..., None]
    w2 = np.asarray(omega, dtype=float) ** 2
    numerator = c_over_k * w2 * s + w2
    return numerator / ((1.0 + loop_gain) * s ** 2 + numerator)


def transmissibility_decentralized(s, omega, c_over_k: float, g_i: float):
    """Eq. 12 with H(s) = g_I / s (eq. 13)."""
    s_modes = np.asarray(s, dtype=complex)[..., None]
    return transmissibility_modal(s, omega, c_over_k, g_i / s_modes)


def transmissibility_pii(s, omega, c_over_k: float, gains: ModalGains):
    """Eq. 22: the modal transmissibility under N_i = g_P + g_I/s + g_II/s^2."""
    s = np.asarray(s, dtype=complex)[..., None]
    w2 = np.asarray(omega, dtype=float) ** 2
    return (c_over_k * w2 * s + w2) / ((1.0 + gains.g_P) * s ** 2
                                       + (c_over_k * w2 + gains.g_I) * s + (gains.g_II + w2))


def transmissibility_isotropic(s, c_over_k: float, eta: float, corner: float,
                               damping_ratio: float):
    """Eq. 27: (c/k s + 1) eta omega_c^2 / (s^2 + 2 zeta_a omega_c s + omega_c^2), every mode."""
    s = np.asarray(s, dtype=complex)
    return ((c_over_k * s + 1.0) * eta * corner ** 2
            / (s ** 2 + 2.0 * damping_ratio * corner * s + corner ** 2))
