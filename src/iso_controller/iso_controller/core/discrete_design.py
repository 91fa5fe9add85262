"""A delay-aware discrete design per mode: the sampled loop made to match the continuous one.

The continuous design (design.py, eq. 26) realised sampled (control_law.py) with linear
extrapolation of r (controller.py) is good at 10 kHz without extra loop delay and breaks down
below (docs/control_law.md, the section on the discrete design). Here each mode's sampled
plant is taken as it is: the mode's relative motion xi (eq. 5, 7) under the held modal force
(zero-order hold), the loop delay of D whole samples and the base motion entering in
continuous time,

    xi_dd + (c/k) w^2 xi_d + w^2 xi = (w^2 / k) u - d_Phi_dd,   r = k xi + c xi_d (eq. 1),

and the mode's controller u = K(z) r is designed so that the sampled closed loop's
transmissibility q_Phi / d_Phi at the sample instants equals the continuous loop's (eq. 15
with the same filters L and the eq. 26 gains) over the design band.

For one frequency the sampled transmissibility is a Moebius function of the controller,
T = T_open + beta kappa / (1 - kappa P), kappa = z^-D K (Sherman-Morrison on the 2-state
mode), so the controller that gives T exactly is known at every frequency. K is sought as

    K(z) = E(z) - H_i(z) F(z),   E, F finite impulse responses of PREDICTOR_TAPS taps,

where H_i is the continuous design's sub-controller 1 / (1 + L N_i), discretised as today.
E predicts the passive force over the hold and the delay (today's extrapolation is
E = F = 1 + a (1 - z^-1)); F reshapes the design part. K is linear in the taps, so the fit
is one weighted linear least-squares problem per mode: the weight is dT/dK / T, which makes
the residual the relative error of T to first order. Above the design band the same fit
pulls towards the continuous design sampled with extrapolation (the reference), with a
weight that is lowered step by step until the band is met: that is the trade between the
band and what the loop transmits above it, chosen as the least departure from today's law.
Where that misses and the loop has extra delay, the design for one sample less is fed r one
sample ahead by a Smith-type Predictor on the known mode, and the better of the two is
taken. The predictor's model is driven by the commands really sent; the part of r the base
motion drives it predicts from the measured base acceleration and r (accelerometer-aided,
one least-squares fit) where the loop gives the base acceleration, else from r alone (its
extrapolation and the design part fitted in turn).

The result is checked exactly on the whole sampled 6-DOF loop (simulate.ClosedLoop) and
refused, with the reason and the lowest corner frequency that passes, when it is unstable,
has less than the stated stability margin, amplifies base motion above the band where the
continuous design sampled does not, misses the band, or is not isotropic.
SI units; frequencies in Hz where a name ends in _hz.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import scipy.linalg

from .control_law import ControlLaw, DiscreteLaw, FilterSpec, filter_response
from .controller import DiscreteController
from .design import DesignError, isotropic_gains, transmissibility_modal
from .identify import identify_mode, isotropy_spread
from .mechanism import MechanismModel
from .plant import DiscretePlant
from .simulate import ClosedLoop

__all__ = ['BAND_HZ', 'FIT_BAND_HZ', 'IDENTIFICATION_BAND_HZ', 'PREDICTOR_TAPS',
           'STABILITY_DECAY_RATE', 'TOLERANCE', 'SPREAD_TOLERANCE', 'BASE_TAPS',
           'BASE_PREDICTION_TAPS', 'PREDICTION_GAIN_LIMIT', 'DesignRefused',
           'DiscreteDesign', 'ModeDesign', 'PREDICTION_TAPS', 'Predictor', 'best_corner_hz',
           'default_filters',
           'LimitPoint', 'design_discrete', 'limit_point', 'mode_loop_coefficients',
           'prediction_gain',
           'reference_loop_delay']

#: Every mode within TOLERANCE of the continuous loop from BAND_HZ[0] to BAND_HZ[1], Hz.
BAND_HZ = (0.5, 10.0)
#: The fit runs to twice the band, so that the identified eta, f_c and zeta hold too.
FIT_BAND_HZ = (0.5, 20.0)
#: Where eta, f_c and zeta are identified (eqs. 23-25), Hz: 4x the paper's corner.
IDENTIFICATION_BAND_HZ = (1.0, 20.0)
#: Relative error of T against the continuous loop accepted in BAND_HZ (the issue's 5 %).
TOLERANCE = 0.05
#: Spread (max - min) / mean of the identified eta, f_c, zeta across modes accepted.
SPREAD_TOLERANCE = 0.05
#: Error aimed at when trading the band against the frequencies above it.
AIM = 0.01
#: Taps of E and F (z^0 .. z^-(PREDICTOR_TAPS - 1)).
PREDICTOR_TAPS = 5
#: Stability margin: every pole of the sampled loop decays at least this fast, 1/s
#: (|z| <= exp(-rate / fs), a time constant of at most 1 s).
STABILITY_DECAY_RATE = 1.0
#: Weights tried above the band, largest (closest to the reference) first.
_REFERENCE_WEIGHTS = (1.0, 0.3, 0.1, 0.03, 0.01, 0.003)
#: Weights of F - E tried, relative to the band's rows (0: F free).
_TIE_WEIGHTS = (0.01, 0.0)
#: Taps of a predictor's extrapolation E_d of the base-driven part of r.
PREDICTION_TAPS = 6
#: Weights above the band of E_d's fit, and of the design part's refit, tried.
_PREDICTION_WEIGHTS = (1.0, 0.3)
_PART_WEIGHTS = (1.0, 0.3)
#: Rounds of E_d and design part fitted in turn, and the refit's F - E weight.
_ALTERNATIONS = 5
_PART_TIE = 0.01
#: The accelerometer-aided predictor: taps of its E_d on r_d and of G_a on the measured
#: base acceleration, and its weights above the band (towards the ideal predictor).
BASE_PREDICTION_TAPS = 4
BASE_TAPS = 5
_BASE_WEIGHTS = (1.0, 0.3, 0.1, 0.03)
#: Largest noise gain of a predictor, sum |E_d| + omega^2 sum |G_a| (what white noise on r
#: and, scaled to r_d, on the base acceleration is multiplied by in the prediction): the
#: designs taken are at 6 to 9; a fit with large cancelling taps (a prediction over two
#: samples reached the band with taps of 3600 and put 55x the force-sensor noise into the
#: commands) is no candidate.
PREDICTION_GAIN_LIMIT = 20.0


class DesignRefused(DesignError):
    """The rate and delay cannot meet this design; best_corner_hz is the lowest corner
    frequency (same eta and zeta) that passes, or None when none does; attempt is the
    DiscreteDesign that failed (for a report of what it would do)."""

    def __init__(self, reason: str, best_corner_hz: float | None, attempt=None):
        self.attempt = attempt
        hint = (f'; the lowest corner that passes at this rate and delay is '
                f'{best_corner_hz:.3g} Hz' if best_corner_hz is not None
                else '; no corner below the mechanism\'s limit passes at this rate and delay '
                '(iso_model --limits shows the rates and delays at which one does)')
        super().__init__(reason + hint)
        self.reason = reason
        self.best_corner_hz = best_corner_hz


@functools.lru_cache(maxsize=64)
def _mode_plant(omega: float, c_over_k: float, sample_rate_hz: float):
    """Continuous (A, b_a) and ZOH-sampled (Phi, gamma_u) of one mode, state [xi, xi_d];
    the modal force u is in units of k (u/k), so that r/k = xi + (c/k) xi_d."""
    a = np.array([[0.0, 1.0], [-omega ** 2, -c_over_k * omega ** 2]])
    big = np.zeros((3, 3))
    big[:2, :2] = a
    big[1, 2] = omega ** 2
    e = scipy.linalg.expm(big / sample_rate_hz)
    parts = a, np.array([0.0, -1.0]), e[:2, :2], e[:2, 2]
    for part in parts:
        part.flags.writeable = False         # shared through the cache
    return parts


def _solve2(m, v):
    """m^-1 v for a stack of 2x2 matrices (F, 2, 2) and vectors (F, 2)."""
    det = m[:, 0, 0] * m[:, 1, 1] - m[:, 0, 1] * m[:, 1, 0]
    return np.stack([m[:, 1, 1] * v[:, 0] - m[:, 0, 1] * v[:, 1],
                     m[:, 0, 0] * v[:, 1] - m[:, 1, 0] * v[:, 0]], axis=1) / det[:, None]


def mode_loop_coefficients(omega: float, c_over_k: float, sample_rate_hz: float,
                           frequencies_hz):
    """(T_open, beta, P) of one mode's sampled loop at frequencies_hz, such that

        T = T_open + beta kappa / (1 - kappa P),  kappa = z^-D K(z),  z = e^{j w / fs}

    is q_Phi / d_Phi at the sample instants for a controller u[n] = K(z) r[n] whose command
    acts D samples later and is held (the loop of simulate.ClosedLoop, one mode; the delay
    is all in kappa). P is the sampled plant from held force to r; exact, the base motion is
    not sampled."""
    w, m0, x_open = _open_mode(omega, c_over_k, sample_rate_hz, frequencies_hz)
    gamma_u = _mode_plant(omega, c_over_k, sample_rate_hz)[3]
    g = _solve2(m0, np.broadcast_to(gamma_u, x_open.shape))
    c = np.array([1.0, c_over_k])
    t_open = 1.0 - w ** 2 * x_open[:, 0]           # q = xi + d, d = a / (jw)^2
    beta = -w ** 2 * g[:, 0] * (x_open @ c)
    return t_open, beta, g @ c


def _open_mode(omega: float, c_over_k: float, sample_rate_hz: float, frequencies_hz):
    """(w, zI - Phi, x_open) of one mode at frequencies_hz: x_open the state [xi, xi_d] at
    the sample instants per unit base acceleration e^{jwt}, no command (the base motion
    enters in continuous time, plant.py)."""
    a, b_a, phi, _ = _mode_plant(omega, c_over_k, sample_rate_hz)
    w = 2.0 * np.pi * np.asarray(frequencies_hz, dtype=float)
    z = np.exp(1j * w / sample_rate_hz)
    eye = np.eye(2)
    m0 = z[:, None, None] * eye - phi
    # Base acceleration e^{jwt} over one sample: (jw - A)^-1 (z - Phi) b_a (plant.py).
    gamma_a = _solve2(1j * w[:, None, None] * eye - a, m0 @ b_a)
    return w, m0, _solve2(m0, gamma_a)


def _base_ratio(omega: float, c_over_k: float, sample_rate_hz: float, frequencies_hz):
    """A_m / R_d of one mode at frequencies_hz: the measured base acceleration (the interval
    mean of a base acceleration linear between samples, (1 + z^-1) / 2 at the sample
    instants, as simulate.ClosedLoop and the rig's accelerometers read it) per unit of the
    r/k the base motion drives in the open mode (no command)."""
    w, _, x_open = _open_mode(omega, c_over_k, sample_rate_hz, frequencies_hz)
    z = np.exp(1j * w / sample_rate_hz)
    return 0.5 * (1.0 + 1.0 / z) / (x_open @ np.array([1.0, c_over_k]))


def _block_response(block, z):
    """c (zI - a)^-1 b + d of a SISO state-space block at z (F,)."""
    a, b, c, d = block
    n = a.shape[0]
    m = z[:, None, None] * np.eye(n) - a
    return (c @ np.linalg.solve(m, np.broadcast_to(b, (z.size, n, 1)))).ravel() + d[0, 0]


@dataclasses.dataclass(frozen=True)
class Predictor:
    """A model-based predictor of r over the last sample of the loop delay (Smith-type).

    r = r_d + y with y = z^-D P c what the commands did (the mode's sampled model P, exact)
    and r_d what the base motion did. The controller designed for one sample less delay is
    fed v = E_d(z) r_d + z y: y one sample ahead is known from the model, r_d is
    extrapolated by the FIR E_d (E_d(1) = 1). Its loop is then that design's loop with the
    feedback part of T multiplied by z^-1 E_d (T stays linear in E_d); the model copy adds
    the mode's own poles, which are stable."""

    taps: np.ndarray             # E_d: coefficients of z^0, z^-1, ...
    phi: np.ndarray              # the mode's ZOH transition matrix (2, 2)
    gamma_u: np.ndarray          # its held-force input (2,), force in units of k
    c_over_k: float              # r/k = xi + (c/k) xi_d
    loop_delay_samples: int      # D >= 1, whole samples beyond the hold
    #: G_a: coefficients of z^0, z^-1, ... on the mode's measured base acceleration
    #: (r/k per m/s^2 of d_Phi_dd, the interval mean); empty: r_d extrapolated alone.
    base_taps: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))

    @property
    def uses_base_accel(self) -> bool:
        return self.base_taps.size > 0

    def plant(self, z) -> np.ndarray:
        """P(z): held modal force to modal r (both in units of k) at z (F,)."""
        eye = np.eye(2)
        g = _solve2(z[:, None, None] * eye - self.phi,
                    np.broadcast_to(self.gamma_u, (z.size, 2)))
        return g @ np.array([1.0, self.c_over_k])

    def extrapolation(self, z) -> np.ndarray:
        return np.stack([z ** -k for k in range(self.taps.size)], 1) @ self.taps

    def prediction(self, z, base_ratio) -> np.ndarray:
        """The predictor's v / r_d at z: E_d + G_a A_m / R_d, base_ratio = A_m / R_d the
        measured base acceleration per unit r_d of the open mode (_base_ratio)."""
        if not self.uses_base_accel:
            return self.extrapolation(z)
        lags = np.stack([z ** -k for k in range(self.base_taps.size)], 1)
        return self.extrapolation(z) + (lags @ self.base_taps) * base_ratio


@dataclasses.dataclass(frozen=True)
class ModeDesign:
    """One mode's K(z) = E(z) - H_i(z) F(z) and how well it meets the continuous loop.

    With a predictor, E - H_i F is the controller for one sample less loop delay and the
    predictor feeds it r one sample ahead (Predictor)."""

    e_taps: np.ndarray           # E: coefficients of z^0, z^-1, ...
    f_taps: np.ndarray           # F
    band_error: float            # max |T / T_continuous - 1| in BAND_HZ (this mode alone)
    reference_weight: float      # weight towards the reference above the band
    tie_weight: float            # weight of F - E (0: F free)
    #: max over the fit's frequencies above the band of |T| / max(1, |T_reference|): above
    #: 1 the mode amplifies base motion where the continuous design sampled does not.
    amplification: float = math.nan
    amplification_hz: float = math.nan   # where that maximum is, Hz
    predictor: Predictor | None = None

    def design_part(self, h, z) -> np.ndarray:
        """E(z) - H_i(z) F(z) given H_i(z) = h at z (K itself without a predictor)."""
        lags = np.stack([z ** -k for k in range(self.e_taps.size)], 1)
        return lags @ self.e_taps - h * (lags @ self.f_taps)

    def response(self, h, z) -> np.ndarray:
        """K(z) given H_i(z) = h at z."""
        k = self.design_part(h, z)
        if self.predictor is None:
            return k
        e_d = self.predictor.extrapolation(z)
        delay = self.predictor.loop_delay_samples
        return k * e_d / (1.0 - z ** -delay * k * self.predictor.plant(z) * (z - e_d))

    def transmissibility(self, h, z, loop, base_ratio, delay) -> np.ndarray:
        """T of this mode's sampled loop at z (loop: mode_loop_coefficients; base_ratio:
        _base_ratio): without a predictor the Moebius form of K; with one
        T = T_open + S (E_d + G_a A_m / R_d), S the design part's feedback
        (_predicted_feedback); the base taps are a feedforward, so T is no function of K
        alone."""
        if self.predictor is None:
            return _closed(loop, z ** -delay * self.design_part(h, z))
        return loop[0] + _predicted_feedback(loop, self.design_part(h, z), z, delay) \
            * self.predictor.prediction(z, base_ratio)


@dataclasses.dataclass(frozen=True)
class DiscreteDesign:
    """The discrete design of every mode and the checks it passed.

    Attributes:
        law: the ControlLaw (continuous gains, filters, Psi) it refines.
        modes: ModeDesign per mode.
        sample_rate_hz, loop_delay_samples: the loop it is designed for.
        spectral_radius: max |z| over the poles of the whole sampled 6-DOF loop.
        identified: {'eta', 'corner_hz', 'zeta'}: (6,) arrays identified per mode from the
            sampled loop (eqs. 23-25, the loop filter divided out).
        spread: isotropy_spread of each of them, a fraction.
        realised: the DiscreteLaw (discrete_law()).
        model: the mechanism it is designed for.
    """

    law: ControlLaw
    modes: tuple
    sample_rate_hz: float
    loop_delay_samples: int
    spectral_radius: float
    identified: dict
    spread: dict
    realised: DiscreteLaw
    model: MechanismModel

    @property
    def band_error(self) -> float:
        return max(m.band_error for m in self.modes)

    def discrete_law(self) -> DiscreteLaw:
        """The law as the loop runs it, on r without extrapolation (E is the prediction, so
        the controller's delay compensation must be off); f = Psi K Psi^-1 r."""
        return self.realised

    def mode_transmissibility(self, i: int, frequencies_hz) -> np.ndarray:
        """T = q_Phi / d_Phi of mode i's sampled loop at the sample instants, at
        frequencies_hz (F,): what the design was judged on (ModeDesign.transmissibility),
        and what the whole 6-DOF loop gives mode by mode."""
        f = np.asarray(frequencies_hz, dtype=float)
        fs, delay = self.sample_rate_hz, self.loop_delay_samples
        omega, c_over_k = float(self.model.omega[i]), self.model.c_over_k
        z = np.exp(2j * np.pi * f / fs)
        return self.modes[i].transmissibility(
            _block_response(self.law.mode_block(i, fs), z), z,
            mode_loop_coefficients(omega, c_over_k, fs, f),
            _base_ratio(omega, c_over_k, fs, f), delay)


def _realise(law: ControlLaw, model: MechanismModel, h_blocks, modes,
             sample_rate_hz: float) -> DiscreteLaw:
    """f = Psi K Psi^-1 r. Where a mode has a predictor the law also takes the sent
    command, Psi^-1 f_sent in modal coordinates, and, where a predictor takes the base
    acceleration, its modal part d_Phi_dd = Phi^T M T a_b (the mode equation's base term,
    docs/control_law.md) scaled by the leg stiffness k (the per-mode design works in r/k)."""
    blocks = [_mode_controller(h, mode) for h, mode in zip(h_blocks, modes)]
    a = scipy.linalg.block_diag(*[blk[0] for blk in blocks])
    b = scipy.linalg.block_diag(*[blk[1][:, :1] for blk in blocks])
    c = scipy.linalg.block_diag(*[blk[2] for blk in blocks])
    d = np.diag([blk[3][0, 0] for blk in blocks])
    result = dict(a=a, b=b @ law.psi_inv, c=law.psi @ c, d=law.psi @ d @ law.psi_inv,
                  sample_rate_hz=sample_rate_hz)
    if any(m.predictor is not None and m.predictor.uses_base_accel for m in modes):
        modal_base = model.rig.stiffness * (model.Phi.T @ model.M @ model.T)
        b_a = scipy.linalg.block_diag(*[blk[1][:, 1:2] for blk in blocks])
        d_a = np.diag([blk[3][0, 1] for blk in blocks])
        result.update(b_base=b_a @ modal_base, d_base=law.psi @ d_a @ modal_base)
    if any(m.predictor is not None for m in modes):
        b_s = scipy.linalg.block_diag(*[blk[1][:, 2:] for blk in blocks])
        d_s = np.diag([blk[3][0, 2] for blk in blocks])
        result.update(b_sent=b_s @ law.psi_inv, d_sent=law.psi @ d_s @ law.psi_inv)
    return DiscreteLaw(**result)


def _mode_controller(h_block, mode: ModeDesign):
    """(A, B, C, D) of one mode's controller: inputs modal r, the mode's measured base
    acceleration and its command sent at the sample before (B (n, 3), D (1, 3); the last
    two columns 0 without a predictor), modal u out."""
    a, b, c, d = _design_part(h_block, mode)
    if mode.predictor is None:
        return a, np.hstack([b, np.zeros((b.shape[0], 2))]), c, np.hstack([d, np.zeros((1, 2))])
    return _with_predictor((a, b, c, d), mode.predictor)


def _design_part(h_block, mode: ModeDesign):
    """(A, B, C, D) of K(z) = E(z) - H_i(z) F(z). States: the last taps - 1 inputs, then
    H_i's biquads (h_block, ControlLaw.mode_block)."""
    a_h, b_h, c_h, d_h = h_block
    n_d, n_h = mode.e_taps.size - 1, a_h.shape[0]
    # Delay line [r[n-1], ..., r[n-taps+1]]; v = F r feeds H_i; u = E r - H_i v.
    shift = np.eye(n_d, k=-1)
    into = np.eye(n_d, 1)
    f0, f_tail = mode.f_taps[0], mode.f_taps[1:][None, :]
    e0, e_tail = mode.e_taps[0], mode.e_taps[1:][None, :]
    a = np.block([[shift, np.zeros((n_d, n_h))], [b_h @ f_tail, a_h]])
    b = np.vstack([into, b_h * f0])
    c = np.hstack([e_tail - d_h * f_tail, -c_h])
    d = np.array([[e0 - d_h[0, 0] * f0]])
    return a, b, c, d


def _with_predictor(block, predictor: Predictor):
    """(A, B, C, D) of the design part `block` fed by the predictor; inputs r, the mode's
    measured base acceleration a_m and the mode's command sent at the sample before
    c[n-1] (the model is driven by what was sent: a force limit, a fade or an injection
    then leave no error in the prediction), command c out.

    States [design part (n0), model x^ (2), sent commands c[n-2] .. c[n-D], r_d[n-1] ..,
    a_m[n-1] ..]:
        x^[n+1] = Phi x^[n] + gamma_u c[n-D],   y[n] = c_r x^[n]   (y = z^-D P c)
        r_d[n] = r[n] - y[n],
        v[n] = sum_k e_k r_d[n-k] + sum_k g_k a_m[n-k] + y[n+1],   c[n] = K0 v[n]."""
    a0, b0, c0, d0 = block
    n0, delay, taps = a0.shape[0], predictor.loop_delay_samples, predictor.taps
    base_taps = predictor.base_taps
    model = slice(n0, n0 + 2)
    first_sent = n0 + 2                                             # c[n-2]
    first_residual = first_sent + delay - 1                         # r_d[n-1]
    first_base = first_residual + taps.size - 1                     # a_m[n-1]
    n = first_base + max(0, base_taps.size - 1)
    c_r = np.array([1.0, predictor.c_over_k])
    # v = v_state @ s + v_input @ [r, a_m, c[n-1]], y[n+1] = c_r (Phi x^ + gamma_u c[n-D]).
    v_state = np.zeros(n)
    v_input = np.array([taps[0], base_taps[0] if base_taps.size else 0.0, 0.0])
    v_state[model] = c_r @ predictor.phi - taps[0] * c_r
    if delay == 1:
        v_input[2] = c_r @ predictor.gamma_u
    else:
        v_state[first_residual - 1] = c_r @ predictor.gamma_u       # c[n-D]
    v_state[first_residual:first_base] = taps[1:]
    v_state[first_base:] = base_taps[1:]
    out_c = d0[0, 0] * v_state
    out_c[:n0] += c0[0]
    out_d = d0[0, 0] * v_input
    a = np.zeros((n, n))
    b = np.zeros((n, 3))
    a[:n0] = b0 @ v_state[None, :]
    a[:n0, :n0] += a0
    b[:n0] = b0 @ v_input[None, :]
    a[model, model] = predictor.phi
    if delay == 1:
        b[model, 2] = predictor.gamma_u
    else:
        a[model, first_residual - 1] = predictor.gamma_u
        b[first_sent, 2] = 1.0                             # c[n-1] enters the sent line
        for k in range(first_sent + 1, first_residual):
            a[k, k - 1] = 1.0
    if taps.size > 1:
        a[first_residual, model] = -c_r                    # r_d[n] = r[n] - y[n]
        b[first_residual, 0] = 1.0
        for k in range(first_residual + 1, first_base):
            a[k, k - 1] = 1.0
    if base_taps.size > 1:
        b[first_base, 1] = 1.0                             # a_m[n] enters its line
        for k in range(first_base + 1, n):
            a[k, k - 1] = 1.0
    return a, b, out_c[None, :], out_d[None, :]


def _mode_radius(h_block, mode: ModeDesign, omega, c_over_k, fs, delay) -> float:
    """max |z| over the poles of one mode's sampled loop: the mode (2 states), the
    controller (_mode_controller), the command pipeline (delay samples)."""
    _, _, phi, gamma_u = _mode_plant(omega, c_over_k, fs)
    a_k, b_k, c_k, d_k = _mode_controller(h_block, mode)
    # The base acceleration is the disturbance, outside the loop: r and the sent command
    # (the pipeline's c[n-1]) close it.
    (b_k, b_sent), (d_k, d_sent) = (b_k[:, :1], b_k[:, 2:]), (d_k[:, :1], d_k[:, 2:])
    c_r = np.array([[1.0, c_over_k]])
    n_k = a_k.shape[0]
    n = 2 + n_k + delay
    a = np.zeros((n, n))
    # State [xi, xi_d, controller, commands c[n-1] .. c[n-delay]], the loop of ClosedLoop.
    command_row = np.hstack([d_k @ c_r, c_k, np.zeros((1, delay))])
    a[2:2 + n_k, :2] = b_k @ c_r
    a[2:2 + n_k, 2:2 + n_k] = a_k
    if delay:
        command_row[0, 2 + n_k] += d_sent[0, 0]          # the sent command is c[n-1]
        a[2:2 + n_k, 2 + n_k] = b_sent[:, 0]
        a[2 + n_k] = command_row
        a[3 + n_k:, 2 + n_k:n - 1] = np.eye(delay - 1)
    applied = command_row if delay == 0 else np.eye(1, n, n - 1)
    a[:2] = gamma_u[:, None] @ applied
    a[:2, :2] += phi
    return float(np.max(np.abs(np.linalg.eigvals(a))))


def _today(delay: int) -> ModeDesign:
    """Today's law as a ModeDesign: K = (1 + a (1 - z^-1)) (1 - H_i), a = 0.5 + delay."""
    a = 0.5 + delay
    taps = np.r_[1.0 + a, -a, np.zeros(PREDICTOR_TAPS - 2)]
    return ModeDesign(e_taps=taps, f_taps=taps, band_error=math.nan,
                      reference_weight=math.nan, tie_weight=math.nan)


def reference_loop_delay(model: MechanismModel, h_blocks, sample_rate_hz: float,
                         loop_delay_samples: int) -> int:
    """The loop delay of the reference above the band: the continuous design sampled with
    extrapolation (h_blocks: its digital H_i, ControlLaw.mode_block) at this delay, or at
    none when that loop is unstable (there is no steady state to compare with, and no
    delay is the best today's law does at this rate). Checked mode by mode (the modal
    loops are decoupled)."""
    today = _today(loop_delay_samples)
    stable = all(_mode_radius(h, today, omega, model.c_over_k, sample_rate_hz,
                              loop_delay_samples) < 1.0
                 for h, omega in zip(h_blocks, model.omega))
    return loop_delay_samples if stable else 0


def _fit_frequencies(sample_rate_hz: float) -> np.ndarray:
    band = np.geomspace(FIT_BAND_HZ[0], FIT_BAND_HZ[1], 30)
    above = np.geomspace(FIT_BAND_HZ[1] * 1.1, 0.49 * sample_rate_hz, 40)
    return np.concatenate([band, above])


def _continuous_mode(law: ControlLaw, i: int, omega: float, c_over_k: float, f):
    """The same mode in continuous time with the same filters (eq. 15 with L N_i)."""
    s = 2j * np.pi * f
    loop = filter_response(law.filters, s) * (law.gains.g_P[i] + law.gains.g_I[i] / s
                                              + law.gains.g_II[i] / s ** 2)
    return transmissibility_modal(s, [omega], c_over_k, loop[:, None])[:, 0]


def _predicted_feedback(loop, k0, z, delay):
    """S = beta z^-D K0 / (1 - z^-(D-1) K0 P): what the prediction v / r_d multiplies in
    T = T_open + S v / r_d, for the design part K0 (made for one sample less delay)."""
    _, beta, plant = loop
    return beta * z ** -delay * k0 / (1.0 - z ** -(delay - 1) * k0 * plant)


def _closed(coefficients, kappa):
    t_open, beta, plant = coefficients
    return t_open + beta * kappa / (1.0 - kappa * plant)


def _required(coefficients, t):
    """kappa = z^-D K that gives the transmissibility t (the Moebius map inverted)."""
    t_open, beta, plant = coefficients
    delta = t - t_open
    return delta / (beta + delta * plant)


def _today_response(loop, h, z, reference_delay):
    """T of today's law, K = (1 + a (1 - z^-1)) (1 - H_i), in the loop at reference_delay."""
    extrapolation = 0.5 + reference_delay
    return _closed(loop, z ** -reference_delay * (1.0 + extrapolation * (1.0 - 1.0 / z))
                   * (1.0 - h))


def _part_lags(z) -> np.ndarray:
    """(F, taps - 1) basis of the free taps: E = 1 + lags @ e, F = 1 + lags @ f."""
    return np.stack([z ** -k - 1.0 for k in range(1, PREDICTOR_TAPS)], 1)


def _part_response(lags, h, e_fit, f_fit) -> np.ndarray:
    """K = E - H_i F from the free taps (E(1) = F(1) = 1)."""
    return 1.0 - h + lags @ e_fit - h * (lags @ f_fit)


def _tap_fit(loop, wanted_t, h, lags, z, delay, band):
    """solve(weight, tie) -> (e, f): the free taps of E = 1 + sum_k e_k (z^-k - 1) and F
    likewise (E(1) = F(1) = 1: K keeps the design's static gain 1 - H_i(1) exactly, which
    sets the loop's slowest pole, 1 - K(1) P(1) = H_i(1)), fitted by weighted least squares
    so that K = E - H_i F gives wanted_t in `loop` at `delay`. The weight dT/dK / T makes
    the residual T's relative error to first order; rows above `band` are scaled by
    `weight`, and `tie` penalises F - E (large alternating F taps, a controller gain near
    Nyquist, make a fit ring; today's law has F = E). The problem is set up once and solved
    per weight."""
    free = lags.shape[1]
    basis = np.hstack([lags, -h[:, None] * lags])
    static = 1.0 - h
    wanted = _required(loop, wanted_t) * z ** delay
    _, beta, plant = loop
    sensitivity = z ** -delay * beta / ((1.0 - z ** -delay * wanted * plant) ** 2 * wanted_t)
    band_scale = np.median(np.abs(basis[band] * sensitivity[band, None]))
    tie_pattern = band_scale * np.hstack([-np.eye(free), np.eye(free)])

    def solve(weight, tie):
        w = sensitivity * np.where(band, 1.0, weight)
        rows = basis * w[:, None]
        rhs = (wanted - static) * w
        fit = np.linalg.lstsq(np.vstack([rows.real, rows.imag, tie * tie_pattern]),
                              np.concatenate([rhs.real, rhs.imag, np.zeros(free)]),
                              rcond=None)[0]
        return fit[:free], fit[free:]
    return solve


def _judged(e_fit, f_fit, t, target, t_ref, f, weight, tie, predictor=None) -> ModeDesign:
    """A ModeDesign with its band error and its amplification above the band."""
    in_band = f <= BAND_HZ[1]
    above = ~in_band
    error = float(np.max(np.abs(t[in_band] / target[in_band] - 1.0)))
    excess = np.abs(t[above]) / np.maximum(1.0, np.abs(t_ref[above]))
    worst = int(np.argmax(excess))
    return ModeDesign(e_taps=np.r_[1.0 - e_fit.sum(), e_fit],
                      f_taps=np.r_[1.0 - f_fit.sum(), f_fit], band_error=error,
                      reference_weight=float(weight), tie_weight=float(tie),
                      amplification=float(excess[worst]),
                      amplification_hz=float(f[above][worst]), predictor=predictor)


def _direct_design(h_block, omega, c_over_k, fs, delay, f, z, target, loop, h, t_ref):
    """(mode, passes): K = E - H_i F fitted for this delay; the first candidate within AIM,
    else the best one that passes the mode's checks, else the last tried (passes False)."""
    band = f <= FIT_BAND_HZ[1]
    lags = _part_lags(z)
    # Above the band the fit pulls towards today's law (the reference).
    solve = _tap_fit(loop, np.where(band, target, t_ref), h, lags, z, delay, band)
    best = last = None
    for tie in _TIE_WEIGHTS:
        for weight in _REFERENCE_WEIGHTS:
            e_fit, f_fit = solve(weight, tie)
            k = _part_response(lags, h, e_fit, f_fit)
            last = _judged(e_fit, f_fit, _closed(loop, z ** -delay * k), target, t_ref, f,
                           weight, tie)
            # A fit that makes this mode's loop ring or creep, or amplify base motion where
            # today's law does not, is no candidate.
            if not _passes(h_block, last, omega, c_over_k, fs, delay):
                continue
            if best is None or last.band_error < best.band_error:
                best = last
            if last.band_error <= AIM:
                return last, True
    return (best, True) if best is not None else (last, False)


def _pole_limit(fs: float) -> float:
    """The largest |z| a pole may have: decaying at STABILITY_DECAY_RATE or faster."""
    return math.exp(-STABILITY_DECAY_RATE / fs)


def _passes(h_block, mode, omega, c_over_k, fs, delay) -> bool:
    """The mode's own checks: no amplification above the band, a predictor's noise gain
    within PREDICTION_GAIN_LIMIT, poles within the margin."""
    return mode.amplification <= 1.0 and \
        prediction_gain(mode.predictor, omega) <= PREDICTION_GAIN_LIMIT and \
        _mode_radius(h_block, mode, omega, c_over_k, fs, delay) <= _pole_limit(fs)


def prediction_gain(predictor: Predictor | None, omega: float) -> float:
    """sum |E_d| + omega^2 sum |G_a| of a predictor (0 without one): the factor white noise
    on r, and on the base acceleration scaled to the r_d it drives below the mode
    (R_d ~ A_m / omega^2), gets in the prediction."""
    if predictor is None:
        return 0.0
    return float(np.abs(predictor.taps).sum() + omega ** 2 * np.abs(predictor.base_taps).sum())


def _predicted_design(h_block, omega, c_over_k, fs, delay, f, z, target, loop, h, t_ref,
                      start: ModeDesign):
    """The design for delay - 1 (start, then refitted) fed by a Predictor; None when no
    candidate passes the mode's checks.

    With the design part K0 fixed, T = T_open + S E_d, S = beta z^-D K0 / (1 - z^-(D-1) K0
    P), is linear in E_d: E_d is the weighted least-squares fit of T to the target in the
    band (relative error) and to the ideal predictor's T (E_d = z) above it, with weight
    `weight_e` against max(1, |T_reference|). With E_d fixed, the loop is the delay - 1 loop
    with beta z^-1 E_d in place of beta, and K0 is refitted on it (_tap_fit, `weight_k`
    towards today's law above the band). The two are alternated; every candidate is judged
    on the true loop (band, amplification, poles of plant, model copy and controller)."""
    _, _, phi, gamma_u = _mode_plant(omega, c_over_k, fs)
    t_open, beta, plant = loop
    band = f <= FIT_BAND_HZ[1]
    # E_d = 1 + prediction_lags @ d; K0 from its free taps (_part_response).
    prediction_lags = np.stack([z ** -k - 1.0 for k in range(1, PREDICTION_TAPS)], 1)
    part_lags = _part_lags(z)
    best = None
    for weight_e in _PREDICTION_WEIGHTS:
        scale = np.where(band, 1.0 / np.abs(target), weight_e / np.maximum(1.0, np.abs(t_ref)))
        for weight_k in _PART_WEIGHTS:
            e_fit, f_fit = start.e_taps[1:], start.f_taps[1:]
            previous = math.inf
            for _ in range(_ALTERNATIONS):
                feedback = _predicted_feedback(
                    loop, _part_response(part_lags, h, e_fit, f_fit), z, delay)
                wanted = np.where(band, target, t_open + feedback * z)
                rows = feedback[:, None] * prediction_lags * scale[:, None]
                rhs = (wanted - t_open - feedback) * scale
                d_fit = np.linalg.lstsq(np.vstack([rows.real, rows.imag]),
                                        np.concatenate([rhs.real, rhs.imag]), rcond=None)[0]
                e_d = 1.0 + prediction_lags @ d_fit
                predictor = Predictor(taps=np.r_[1.0 - d_fit.sum(), d_fit], phi=phi,
                                      gamma_u=gamma_u, c_over_k=c_over_k,
                                      loop_delay_samples=delay)
                mode = _judged(e_fit, f_fit, t_open + feedback * e_d, target, t_ref, f,
                               weight_k, 0.0, predictor)
                if (best is None or mode.band_error < best.band_error) and \
                        _passes(h_block, mode, omega, c_over_k, fs, delay):
                    best = mode
                    if best.band_error <= AIM:
                        return best
                if mode.band_error > 0.98 * previous:
                    break                       # the alternation has stopped gaining
                previous = mode.band_error
                e_fit, f_fit = _tap_fit((t_open, beta * e_d / z, plant),
                                        np.where(band, target, t_ref), h, part_lags, z,
                                        delay - 1, band)(weight_k, _PART_TIE)
    return best


def _base_predicted_design(h_block, omega, c_over_k, fs, delay, f, z, target, loop, t_ref,
                           start: ModeDesign):
    """The design for delay - 1 (start, kept) fed by an accelerometer-aided Predictor; None
    when no candidate passes the mode's checks.

    r_d, the part of r the base motion drives, is the open mode's response to the base
    acceleration: with the measured base acceleration a_m beside r_d, a few taps of each
    reconstruct the mode's state and so r_d one sample ahead, up to the base acceleration
    over the coming sample, which is smooth in the band. T = T_open + S (E_d + G_a A_m /
    R_d) is linear in the free taps of both (E_d(1) = 1 and G_a(1) = 0: the static
    prediction stays exact and a constant accelerometer offset does nothing); they are one
    weighted least-squares fit, relative error in the band and the ideal prediction (E_d =
    z) above it with weight w against max(1, |T_reference|), w lowered step by step until
    the band is within AIM. The base acceleration is outside the loop, so the poles are the
    start's loop's and the model copy's."""
    _, _, phi, gamma_u = _mode_plant(omega, c_over_k, fs)
    t_open = loop[0]
    band = f <= FIT_BAND_HZ[1]
    base_ratio = _base_ratio(omega, c_over_k, fs, f)
    lags = _part_lags(z)
    h = _block_response(h_block, z)
    feedback = _predicted_feedback(
        loop, _part_response(lags, h, start.e_taps[1:], start.f_taps[1:]), z, delay)
    e_lags = np.stack([z ** -k - 1.0 for k in range(1, BASE_PREDICTION_TAPS)], 1)
    g_lags = np.stack([1.0 - z ** -k for k in range(1, BASE_TAPS)], 1) * base_ratio[:, None]
    basis = np.hstack([e_lags, g_lags])
    norms = np.linalg.norm(basis, axis=0)          # the G_a taps are ~1e-6: scale them
    rows = feedback[:, None] * basis / norms
    rhs = feedback * (z - 1.0)                     # the ideal T minus T with E_d = 1
    wanted = np.where(band, target - t_open - feedback, rhs)
    best = None
    for weight in _BASE_WEIGHTS:
        scale = np.where(band, 1.0 / np.abs(target), weight / np.maximum(1.0, np.abs(t_ref)))
        fit = np.linalg.lstsq(np.vstack([(rows * scale[:, None]).real,
                                         (rows * scale[:, None]).imag]),
                              np.concatenate([(wanted * scale).real, (wanted * scale).imag]),
                              rcond=None)[0] / norms
        d_fit, g_fit = fit[:e_lags.shape[1]], fit[e_lags.shape[1]:]
        predictor = Predictor(taps=np.r_[1.0 - d_fit.sum(), d_fit], phi=phi, gamma_u=gamma_u,
                              c_over_k=c_over_k, loop_delay_samples=delay,
                              base_taps=np.r_[g_fit.sum(), -g_fit])
        t = t_open + feedback * (1.0 + basis @ fit)
        mode = _judged(start.e_taps[1:], start.f_taps[1:], t, target, t_ref, f, weight, 0.0,
                       predictor)
        if (best is None or mode.band_error < best.band_error) and \
                _passes(h_block, mode, omega, c_over_k, fs, delay):
            best = mode
            if best.band_error <= AIM:
                break
    return best


def _design_mode(law, i, h_block, omega, c_over_k, fs, delay, reference_delays,
                 f, base_accel: bool) -> ModeDesign:
    """One mode's design: K = E - H_i F for this delay, or, when that misses AIM and there
    is a loop delay, the design for one sample less fed by a predictor (accelerometer-aided
    when base_accel, else on r alone), whichever passes the mode's checks with the smaller
    band error. reference_delays: the reference's loop delay for this delay and for one
    less (reference_loop_delay)."""
    z = np.exp(2j * np.pi * f / fs)
    target = _continuous_mode(law, i, omega, c_over_k, f)
    h = _block_response(h_block, z)
    loop = mode_loop_coefficients(omega, c_over_k, fs, f)
    t_ref = _today_response(loop, h, z, reference_delays[0])
    direct, direct_passes = _direct_design(h_block, omega, c_over_k, fs, delay, f, z, target,
                                           loop, h, t_ref)
    if delay == 0 or (direct_passes and direct.band_error <= AIM):
        return direct
    # The start: the direct design for one sample less, fitted in its own loop.
    start, _ = _direct_design(h_block, omega, c_over_k, fs, delay - 1, f, z, target, loop, h,
                              _today_response(loop, h, z, reference_delays[1]))
    predicted = None
    if base_accel:
        predicted = _base_predicted_design(h_block, omega, c_over_k, fs, delay, f, z, target,
                                           loop, t_ref, start)
    if predicted is None or predicted.band_error > AIM:
        alone = _predicted_design(h_block, omega, c_over_k, fs, delay, f, z, target, loop,
                                  h, t_ref, start)
        if predicted is None or (alone is not None
                                 and alone.band_error < predicted.band_error):
            predicted = alone
    if predicted is not None and (not direct_passes
                                  or predicted.band_error < direct.band_error):
        return predicted
    return direct


def _identify(design: DiscreteDesign) -> dict:
    """eta, corner_hz, zeta per mode from each mode's exact sampled response."""
    f = np.geomspace(IDENTIFICATION_BAND_HZ[0], IDENTIFICATION_BAND_HZ[1], 40)
    loop_filter = filter_response(design.law.filters, 2j * np.pi * f)
    model = design.model
    found = {'eta': [], 'corner_hz': [], 'zeta': []}
    for i in range(len(design.modes)):
        t = design.mode_transmissibility(i, f)
        ident = identify_mode(f, t, model.omega[i], model.c_over_k, loop_filter,
                              band_hz=IDENTIFICATION_BAND_HZ)
        found['eta'].append(ident.eta)
        found['corner_hz'].append(ident.corner_hz)
        found['zeta'].append(ident.damping_ratio)
    return {name: np.array(values) for name, values in found.items()}


def _check(model, law, fs, delay, base_accel=True):
    """The design and the reason it fails (None when it passes)."""
    if not (math.isfinite(fs) and fs > 0):
        raise DesignError(f'sample rate must be positive, got {fs}')
    f = _fit_frequencies(fs)
    h_blocks = tuple(law.mode_block(i, fs) for i in range(6))
    # The reference's loop delay at this delay and at one less (for a predictor's start).
    reference = reference_loop_delay(model, h_blocks, fs, delay)
    less = reference_loop_delay(model, h_blocks, fs, delay - 1) if delay else reference
    reference_delays = (reference, less)
    shared = {}
    modes = []
    for i, omega in enumerate(model.omega):
        # Modes of equal frequency (the symmetric pairs) share one design.
        key = round(float(omega), 6)
        if key not in shared:
            shared[key] = _design_mode(law, i, h_blocks[i], float(omega), model.c_over_k,
                                       fs, delay, reference_delays, f, base_accel)
        modes.append(shared[key])
    modes = tuple(modes)
    realised = _realise(law, model, h_blocks, modes, fs)
    loop = ClosedLoop(DiscretePlant(model, fs),
                      DiscreteController(realised, loop_delay_samples=delay,
                                         delay_compensation=False), delay)
    radius = float(np.max(np.abs(loop.eigenvalues())))
    result = DiscreteDesign(law=law, modes=modes, sample_rate_hz=float(fs),
                            loop_delay_samples=int(delay), spectral_radius=radius,
                            identified={}, spread={}, realised=realised, model=model)
    identified = _identify(result)
    spread = {name: isotropy_spread(values) for name, values in identified.items()}
    result = dataclasses.replace(result, identified=identified, spread=spread)
    worst = int(np.argmax([m.band_error for m in modes]))
    if radius >= 1.0:
        reason = f'the sampled loop is unstable (a pole at |z| = {radius:.4g})'
    elif radius > _pole_limit(fs):
        reason = (f'the sampled loop has too little stability margin (a pole at |z| = '
                  f'{radius:.6g}, decaying slower than {STABILITY_DECAY_RATE:g}/s)')
    elif max(m.amplification for m in modes) > 1.0:
        loud = int(np.argmax([m.amplification for m in modes]))
        reason = (f'mode {loud + 1} ({model.natural_frequencies_hz[loud]:.4g} Hz) would '
                  f'amplify base motion at {modes[loud].amplification_hz:.4g} Hz '
                  f'({modes[loud].amplification:.3g} times more than max(1, |T|) of the '
                  f'continuous design sampled)')
    elif result.band_error > TOLERANCE:
        reason = (f'mode {worst + 1} ({model.natural_frequencies_hz[worst]:.4g} Hz) is '
                  f'{100 * result.band_error:.3g} % off the continuous loop below '
                  f'{BAND_HZ[1]:g} Hz (at most {100 * TOLERANCE:g} %)')
    elif not all(math.isfinite(v) and v <= SPREAD_TOLERANCE for v in spread.values()):
        name, value = max(spread.items(), key=lambda kv: kv[1] if math.isfinite(kv[1])
                          else math.inf)
        reason = (f'not isotropic: the identified {name} spreads {100 * value:.3g} % across '
                  f'the modes (at most {100 * SPREAD_TOLERANCE:g} %)')
    else:
        reason = None
    return result, reason


def _isotropic_law(model, eta, corner_hz, zeta, filters):
    gains = isotropic_gains(model.omega, model.c_over_k, eta, 2 * math.pi * corner_hz, zeta)
    return ControlLaw.isotropic(model, gains, filters)


def best_corner_hz(model: MechanismModel, eta: float, zeta: float, filters: FilterSpec,
                   sample_rate_hz: float, loop_delay_samples: int,
                   from_hz: float, steps: int = 10, base_accel: bool = True) -> float | None:
    """The lowest corner frequency from from_hz up (same eta, zeta) whose discrete design
    passes, on a geometric grid of `steps` corners up to 95 % of the mechanism's limit
    omega_1 / sqrt(eta) (eq. 26, g_P > 0); None if none does. Hz."""
    limit_hz = 0.95 * model.natural_frequencies_hz.min() / math.sqrt(eta)
    if from_hz >= limit_hz:
        return None
    for corner in np.geomspace(from_hz, limit_hz, steps)[1:]:
        try:
            law = _isotropic_law(model, eta, float(corner), zeta, filters)
            _, reason = _check(model, law, sample_rate_hz, loop_delay_samples, base_accel)
        except DesignError:
            continue
        if reason is None:
            return float(corner)
    return None


def design_discrete(model: MechanismModel, law: ControlLaw, sample_rate_hz: float,
                    loop_delay_samples: int, corner_hz: float | None = None,
                    eta: float | None = None, zeta: float | None = None,
                    search_corner: bool = True, base_accel: bool = True) -> DiscreteDesign:
    """The discrete design of `law` (an isotropic ControlLaw) for this rate and delay.

    Args:
        model: the mechanism the law is for.
        law: the continuous design (eq. 26 gains, filters, Psi) to match.
        sample_rate_hz: the loop's sample rate, Hz.
        loop_delay_samples: whole samples of loop delay beyond the hold (0 in lockstep).
        corner_hz, eta, zeta: the design's parameters, used to search the best corner when
            it is refused (search_corner); without them no corner is searched.
        base_accel: the loop gives the controller the base's six-axis acceleration
            (SensorFrame.base_accel), so a predictor may feed it forward; False for a loop
            without it (the law then never needs it).

    Raises:
        DesignRefused: the rate and delay cannot meet it (reason and best_corner_hz).
        DesignError: a filter that cannot be discretised at this rate.
    """
    if int(loop_delay_samples) != loop_delay_samples or loop_delay_samples < 0:
        raise DesignError(f'loop_delay_samples must be a whole number >= 0, '
                          f'got {loop_delay_samples}')
    result, reason = _check(model, law, float(sample_rate_hz), int(loop_delay_samples),
                            base_accel)
    if reason is None:
        return result
    best = None
    if search_corner and None not in (corner_hz, eta, zeta):
        best = best_corner_hz(model, eta, zeta, law.filters, float(sample_rate_hz),
                              int(loop_delay_samples), corner_hz, base_accel=base_accel)
    raise DesignRefused(f'discrete design at {sample_rate_hz:g} Hz with '
                        f'{int(loop_delay_samples)} extra sample(s) of delay refused: {reason}',
                        best, result)


@dataclasses.dataclass(frozen=True)
class LimitPoint:
    """One (eta, corner, zeta) at one rate and delay: does its discrete design pass?"""

    eta: float
    corner_hz: float
    zeta: float
    sample_rate_hz: float
    loop_delay_samples: int
    passed: bool
    band_error: float        # max |T / T_continuous - 1| up to BAND_HZ[1], any mode (nan: none)
    spread: float            # largest spread of the identified eta, f_c, zeta (nan: none)
    reason: str | None       # why it fails


def limit_point(model: MechanismModel, eta: float, corner_hz: float, zeta: float,
                sample_rate_hz: float, loop_delay_samples: int,
                filters: FilterSpec | None = None, base_accel: bool = True) -> LimitPoint:
    """Whether the discrete design of (eta, corner_hz, zeta) passes at this rate and delay
    (the checks of design_discrete, no corner search). filters: default_filters(rate)."""
    filters = default_filters(sample_rate_hz) if filters is None else filters
    try:
        law = _isotropic_law(model, eta, corner_hz, zeta, filters)
        result, reason = _check(model, law, float(sample_rate_hz), int(loop_delay_samples),
                                base_accel)
    except DesignError as error:        # the continuous design itself is impossible
        return LimitPoint(eta, corner_hz, zeta, sample_rate_hz, loop_delay_samples, False,
                          math.nan, math.nan, str(error))
    spread = max((v if math.isfinite(v) else math.inf) for v in result.spread.values())
    return LimitPoint(eta, corner_hz, zeta, sample_rate_hz, loop_delay_samples,
                      reason is None, result.band_error, spread, reason)


def default_filters(sample_rate_hz: float) -> FilterSpec:
    """The paper's filters (1 Hz high-pass, 600 Hz low-pass), the low-pass moved down to
    0.3 fs where 600 Hz would be too near Nyquist (300 Hz at 1 kHz, as iso_demo_offline
    has always run 1 kHz)."""
    return FilterSpec(lowpass_hz=min(600.0, 0.3 * float(sample_rate_hz)))
