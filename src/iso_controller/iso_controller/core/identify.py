"""Identify eta, corner frequency and damping ratio from a measured transmissibility.

Two ways, for two situations:

* ``identify_mode``, when the mechanism and the loop filter are known (the simulator, a
  modelled rig): invert eq. 15 for the loop gain the mode actually sees,
  L N_eff = (1 + c/k s) w_i^2 (1/T - 1) / s^2 - 1, divide by the known filter L(s), fit
  N_eff = g_P + g_I/s + g_II/s^2, and read eta, w_c and zeta_a off eqs. 23-25. The loop's
  filters and delays then show up as what they do to the design, not as a misfit.
* ``fit_second_order``, model-free: the shape of eq. 27,
T(s) = eta w_c^2 (1 + c/k s) / (s^2 + 2 zeta w_c s + w_c^2), by
linear least squares on T (s^2 + a1 s + a0) = b0 (1 + c/k s) (Levy's method), each frequency
weighted by 1 / |T| so that the small high-frequency values count as much as the peak.

Also the modal coordinates every identification uses (``modal_projection``), the periodic
sweep that excites every mode equally (``modal_sweep``), all six modes at once
(``identify_modes``) and the isotropy figure (``isotropy_spread``), so that the demo, the
bag analysis and the tests measure the same thing the same way.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .control_law import filter_response
from .excitation import AXES, AxisExcitation
from .frequency import modal_excitation

__all__ = ['ModeIdentification', 'SecondOrderFit', 'fit_second_order', 'identify_mode',
           'ModalProjection', 'modal_projection', 'periodic_modal_transmissibility',
           'periodic_settling_error',
           'ModesIdentification', 'identify_modes', 'isotropy_spread', 'modal_direction',
           'modal_random', 'modal_sweep', 'SWEEP_END_HZ']

#: Upper end of the identification sweep, Hz: above the default rig's highest mode (115 Hz).
SWEEP_END_HZ = 250.0


@dataclasses.dataclass(frozen=True)
class ModalProjection:
    """Matrices that take rig-frame accelerations (N, 6) to modal ones: x @ M.T.

    A base acceleration a (the base plate's twist acceleration at the rig-frame origin) is
    the modal base motion d_Phi = Phi^-1 T a, so ``frequency.modal_excitation(model)[:, j]``
    is d_Phi = e_j; a payload acceleration q_dd (at its centre of mass) is q_Phi =
    Phi^-1 q_dd. Mode i's transmissibility is q_Phi,i / d_Phi,i (eqs. 7, 12, 15, 27).
    """

    base: np.ndarray      # (6, 6): d_Phi = Phi^-1 T a_base
    payload: np.ndarray   # (6, 6): q_Phi = Phi^-1 q_dd

    def base_modal(self, base_accel: np.ndarray) -> np.ndarray:
        return np.asarray(base_accel) @ self.base.T

    def payload_modal(self, payload_accel: np.ndarray) -> np.ndarray:
        return np.asarray(payload_accel) @ self.payload.T


def modal_projection(model) -> ModalProjection:
    """The modal coordinates of a MechanismModel (see ModalProjection)."""
    phi_inv = np.linalg.inv(model.Phi)
    return ModalProjection(base=phi_inv @ model.T, payload=phi_inv)


def modal_direction(model, peak: float = 0.05) -> np.ndarray:
    """(6,) the base direction that moves every mode with the same modal amplitude
    (modal_excitation times ones), scaled so that its largest axis is `peak` (SI)."""
    direction = modal_excitation(model) @ np.ones(6)
    return peak * direction / np.abs(direction).max()


def modal_sweep(model, period_s: float, end_hz: float = SWEEP_END_HZ,
                peak: float = 0.05) -> dict:
    """{axis: AxisExcitation}: a repeating sweep 0..end_hz (period period_s) along the base
    direction that excites every mode with the same modal amplitude; `peak` is the largest
    axis amplitude (SI). Whole periods of it are what periodic_modal_transmissibility takes."""
    direction = modal_direction(model, peak)
    return {axis: AxisExcitation('sweep', float(direction[i]), start_hz=0.0, end_hz=end_hz,
                                 duration_s=period_s) for i, axis in enumerate(AXES)}


def modal_random(model, peak: float = 0.05, start_hz: float = 0.0, end_hz: float = 200.0,
                 first_seed: int = 1) -> dict:
    """{axis: AxisExcitation}: band-limited random base motion, independent on every axis
    (seeds first_seed, first_seed + 1, ...), each axis as large as modal_direction says, so
    that every mode moves: a floor for the Welch estimates of a running loop (iso_monitor,
    iso_analyze), where the sweep is for the exact periodic ones."""
    direction = np.abs(modal_direction(model, peak))
    return {axis: AxisExcitation('random', float(direction[i]), start_hz=start_hz,
                                 end_hz=end_hz, seed=first_seed + i)
            for i, axis in enumerate(AXES)}


@dataclasses.dataclass(frozen=True)
class SecondOrderFit:
    """Identified parameters of one mode's transmissibility."""

    eta: float               # rate of low-frequency transmissibility (eq. 23)
    corner_hz: float         # corner frequency omega_c / 2 pi (eq. 24)
    damping_ratio: float     # zeta_a (eq. 25)
    residual: float          # rms relative misfit over the band

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def fit_second_order(frequencies_hz, response, c_over_k: float,
                     band_hz=(2.0, 50.0)) -> SecondOrderFit:
    """Fit eq. 27's shape to a complex frequency response over band_hz (inclusive)."""
    f = np.asarray(frequencies_hz, dtype=float)
    t = np.asarray(response, dtype=complex)
    keep = (f >= band_hz[0]) & (f <= band_hz[1])
    if np.count_nonzero(keep) < 3:
        raise ValueError(f'need at least 3 frequencies in the band {band_hz} Hz to fit')
    s, t = 2j * np.pi * f[keep], t[keep]
    weight = 1.0 / np.abs(t)
    # T s^2 = -a1 T s - a0 T + b0 (1 + c/k s): unknowns (a1, a0, b0), real.
    columns = np.stack([-t * s, -t, 1.0 + c_over_k * s], axis=1) * weight[:, None]
    rhs = t * s ** 2 * weight
    system = np.vstack([columns.real, columns.imag])
    a1, a0, b0 = np.linalg.lstsq(system, np.concatenate([rhs.real, rhs.imag]), rcond=None)[0]
    if a0 <= 0.0:
        raise ValueError('the response does not look like a damped second-order system')
    corner = np.sqrt(a0)
    model = b0 * (1.0 + c_over_k * s) / (s ** 2 + a1 * s + a0)
    residual = float(np.sqrt(np.mean(np.abs(model / t - 1.0) ** 2)))
    return SecondOrderFit(eta=float(b0 / a0), corner_hz=float(corner / (2 * np.pi)),
                          damping_ratio=float(a1 / (2 * corner)), residual=residual)


@dataclasses.dataclass(frozen=True)
class ModeIdentification:
    """Effective sub-controller gains of one mode and the design they amount to."""

    g_P: float
    g_I: float
    g_II: float
    eta: float               # eq. 23
    corner_hz: float         # eq. 24
    damping_ratio: float     # eq. 25
    residual: float          # rms relative misfit of N_eff over the band

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def identify_mode(frequencies_hz, response, omega: float, c_over_k: float,
                  loop_filter=None, band_hz=(1.0, 50.0)) -> ModeIdentification:
    """Effective eta, corner frequency and damping of one mode from its transmissibility.

    Args:
        frequencies_hz, response: the mode's measured q_Phi / d_Phi.
        omega: the mode's natural frequency, rad/s.
        c_over_k: leg damping over stiffness, s.
        loop_filter: L(j w) at frequencies_hz (None for no filter).
        band_hz: the frequencies used.
    """
    f = np.asarray(frequencies_hz, dtype=float)
    t = np.asarray(response, dtype=complex)
    keep = (f >= band_hz[0]) & (f <= band_hz[1])
    if np.count_nonzero(keep) < 3:
        raise ValueError(f'need at least 3 frequencies in the band {band_hz} Hz to identify')
    s = 2j * np.pi * f[keep]
    stiffness = (1.0 + c_over_k * s) * omega ** 2
    loop = stiffness * (1.0 / t[keep] - 1.0) / s ** 2 - 1.0
    if loop_filter is not None:
        loop = loop / np.asarray(loop_filter, dtype=complex)[keep]
    weight = 1.0 / np.abs(loop)
    columns = np.stack([np.ones_like(s), 1.0 / s, 1.0 / s ** 2], axis=1) * weight[:, None]
    rhs = loop * weight
    g_p, g_i, g_ii = np.linalg.lstsq(np.vstack([columns.real, columns.imag]),
                                     np.concatenate([rhs.real, rhs.imag]), rcond=None)[0]
    fitted = g_p + g_i / s + g_ii / s ** 2
    residual = float(np.sqrt(np.mean(np.abs(fitted / loop - 1.0) ** 2)))
    eta = omega ** 2 / (g_ii + omega ** 2)
    corner = omega / np.sqrt(eta * (1.0 + g_p)) if eta * (1.0 + g_p) > 0 else float('nan')
    damping = eta * corner * (g_i / (2.0 * omega ** 2) + 0.5 * c_over_k)
    return ModeIdentification(g_P=float(g_p), g_I=float(g_i), g_II=float(g_ii),
                              eta=float(eta), corner_hz=float(corner / (2 * np.pi)),
                              damping_ratio=float(damping), residual=residual)


def periodic_modal_transmissibility(model, base_accel, payload_accel, sample_rate_hz: float,
                                    period_samples: int):
    """Modal transmissibility per mode from a steady periodic run (e.g. a repeating sweep).

    The DFT over the last whole periods of the readings, mode by mode: T_i(f) =
    (Phi^-1 a_payload)_i / (Phi^-1 T a_base)_i (the paper's q_Phi / d_Phi, eq. 7; readings of
    acceleration give the displacement ratio). Exact for a linear loop in steady state, with
    no window and no leakage, at the harmonics of the period.

    Args:
        model: the MechanismModel of the mechanism that is there (its Phi and T).
        base_accel, payload_accel: (N, 6) plate readings, m/s^2 and rad/s^2.
        sample_rate_hz: sample rate, Hz.
        period_samples: the excitation's period in samples.

    Returns:
        (frequencies_hz (F,), response (F, 6)): the harmonics 1..N/2 of the record.
    """
    base_accel = np.asarray(base_accel, dtype=float)
    payload_accel = np.asarray(payload_accel, dtype=float)
    periods = base_accel.shape[0] // period_samples
    if periods < 1:
        raise ValueError(f'need at least one period ({period_samples} samples), '
                         f'got {base_accel.shape[0]}')
    count = periods * period_samples
    projection = modal_projection(model)
    base_modal = projection.base_modal(base_accel[-count:])
    payload_modal = projection.payload_modal(payload_accel[-count:])
    base_f = np.fft.rfft(base_modal, axis=0)[periods::periods]
    payload_f = np.fft.rfft(payload_modal, axis=0)[periods::periods]
    frequencies = np.arange(1, base_f.shape[0] + 1) * sample_rate_hz / period_samples
    with np.errstate(divide='ignore', invalid='ignore'):   # harmonics the input lacks
        return frequencies, payload_f / base_f


def periodic_settling_error(model, base_accel, payload_accel, sample_rate_hz: float,
                            period_samples: int, decay_time_s: float):
    """What the start-up transient still adds to the last period's estimate, per harmonic.

    periodic_modal_transmissibility is exact only in steady state. Before it, the estimate
    from period k is T_ss + E mu^k when one pole pair dominates the transient, with
    |mu| = rho = exp(-P / tau) for the loop's slowest decay time tau (core.frf_plan): the
    change from the period before to the last one, |E mu^(k-1) (mu - 1)|
    >= |E| rho^(k-1) (1 - rho), bounds the error left in the last one,
    |E| rho^k <= change rho / (1 - rho). With several poles of similar decay it is an
    estimate, not a bound. Needs two whole periods.

    Args:
        model, base_accel, payload_accel, sample_rate_hz, period_samples: as for
            periodic_modal_transmissibility.
        decay_time_s: the loop's slowest decay time tau, s (0: no transient).

    Returns:
        (frequencies_hz (F,), relative error (F, 6)) at the harmonics of the period.
    """
    base_accel = np.asarray(base_accel, dtype=float)
    payload_accel = np.asarray(payload_accel, dtype=float)
    p = int(period_samples)
    if base_accel.shape[0] < 2 * p:
        raise ValueError(f'need two whole periods ({2 * p} samples) to check the steady '
                         f'state, got {base_accel.shape[0]}')
    f, last = periodic_modal_transmissibility(model, base_accel[-p:], payload_accel[-p:],
                                              sample_rate_hz, p)
    _, before = periodic_modal_transmissibility(model, base_accel[-2 * p:-p],
                                                payload_accel[-2 * p:-p], sample_rate_hz, p)
    rho = math.exp(-p / sample_rate_hz / decay_time_s) if decay_time_s > 0 else 0.0
    with np.errstate(divide='ignore', invalid='ignore'):
        change = np.abs(last - before) / np.abs(last)
    return f, change * rho / (1.0 - rho)


@dataclasses.dataclass(frozen=True)
class ModesIdentification:
    """identify_mode of the six modes: per-mode results and their (6,) arrays."""

    modes: tuple             # ModeIdentification, modes 1..6

    @property
    def eta(self) -> np.ndarray:
        return np.array([m.eta for m in self.modes])

    @property
    def corner_hz(self) -> np.ndarray:
        return np.array([m.corner_hz for m in self.modes])

    @property
    def damping_ratio(self) -> np.ndarray:
        return np.array([m.damping_ratio for m in self.modes])


def identify_modes(model, frequencies_hz, response, settings=None,
                   band_hz=(1.0, 50.0)) -> ModesIdentification:
    """identify_mode for each mode of a (F, 6) modal transmissibility.

    Args:
        model: the MechanismModel whose modes these are (omega, c_over_k).
        settings: the ControllerSettings the loop ran with: their loop filter L(s) is
            divided out, so the design values come out; None, or mode 'off' (no loop to
            filter), leaves it in.
        band_hz: the frequencies used.
    """
    f = np.asarray(frequencies_hz, dtype=float)
    loop_filter = None if settings is None or settings.mode == 'off' else \
        filter_response(settings.filters(), 2j * math.pi * f)
    return ModesIdentification(tuple(
        identify_mode(f, np.asarray(response)[:, i], model.omega[i], model.c_over_k,
                      loop_filter, band_hz=band_hz) for i in range(6)))


def isotropy_spread(values) -> float:
    """(max - min) / |mean| of one parameter across the modes: 0 is perfectly isotropic;
    nan if a value is not finite or the mean is zero."""
    values = np.asarray(values, dtype=float)
    if not np.all(np.isfinite(values)) or np.mean(values) == 0:
        return float('nan')
    return float(np.ptp(values) / abs(np.mean(values)))
