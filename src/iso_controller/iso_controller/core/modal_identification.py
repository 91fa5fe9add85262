"""Leg-space modal model from measured data: natural frequencies, damping and Psi.

What is measured in an identification run: the force f each actuator held over every sample
interval and the leg force sensors f_s; the passive force r = f - f_s (eq. 1). Without base
motion the plant (eq. 4, massless legs, proportional damping c = (c/k) k) is

    r(s) = H(s) f(s),  H(s) = (k + c s) J (M s^2 + D s + K)^-1 J^T
                            = sum_i (k + c s) psi_i psi_i^T / (s^2 + 2 zeta_i w_i s + w_i^2)

with psi_i the columns of Psi = J Phi (eqs. 5, 20): a sum of rank-one terms, one per mode, and
H(0) = I (at rest the springs take all the actuator force). The force is held between
samples, so the data obey the zero-order-hold sampled H_d(z) exactly; a continuous pole
lambda maps to p = exp(lambda / fs) and a residue A to B = A (p - 1) / lambda.

The fit (docs/identification.md):

1. One DFT of the whole record, no window. For a finite record of a sampled LTI system the
   DFT obeys Y(k) = H_d(z_k) U(k) + T(z_k) exactly, where the transient term
   T(z) = sum_p c_p z / (z - p) + conj has the plant's poles (Pintelon and Schoukens,
   "System Identification: A Frequency Domain Approach", ch. 2). Modelling T removes
   leakage and the start-up transient together, however short the record is against the
   ring-down 1 / (zeta w) of a lightly damped mode.
2. Pole-residue model H_d(z) = sum_p B_p / (z - p) + conj over the excitation band. Given the
   poles, the residues B_p (6 x 6) and transient vectors c_p are linear least squares, so
   only the poles are fitted by nonlinear least squares on the residual that remains
   (variable projection, scipy.optimize.least_squares).
3. Poles are added one at a time at the peak of what the model does not yet explain,
   refining all of them each time, until the residues account for six modes. A residue's
   singular values, scaled by k / w^2, count the modes at that pole: 1 for each mode
   (psi_i^T psi_i = w_i^2 / k, since Psi^T Psi = Omega^2 / k), so a repeated pair shows as 2;
   never more than 2 (MAX_MODES_PER_POLE: no mode of a 6-UPS mechanism repeats more).
4. Each residue is taken back to continuous time and to psi psi^T = A 2 j w_d / (k + c lambda);
   its singular vectors give the mass-normalised mode shapes. If the legs' stiffnesses
   differ, the residue is diag(k_legs) psi psi^T / k, not symmetric; the output-side vector
   (the eigenvector of H, which the law decouples on) is kept, scaled to |psi|^2 = w^2 / k.
5. Uncertainty: the same fit on disjoint segments of the record, standard deviation of the
   segment results divided by sqrt(segments).

With base motion, r = H f + G a: the base acceleration a (at the rig-frame origin) drives
the legs through the same modes, G(s) = -(k + c s) Psi diag(1 / (s^2 + 2 zeta w s + w^2))
Phi^-1 T, the same poles with other residues. Left out, it is a force the fit does not see
(low coherence, biased residues). Given the base accelerometers, their independent channels
(base_input) are more inputs of the model: their residues are fitted beside the legs' and
set aside, and the poles and the leg residues come out as with a still base.

A nonparametric estimate is kept beside it for the plot and the coherence gate: the H1
estimate S_ru S_uu^-1 over Hann-windowed segments, and each leg's multiple coherence.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import scipy.linalg
import scipy.optimize

__all__ = [
    'IdentificationError',
    'LegFrf',
    'LegModalModel',
    'RefusalLimits',
    'fitted_leg_frf',
    'identification_excitation',
    'base_input',
    'identify_leg_modes',
    'leg_frf_h1',
    'mode_subspace_agreement',
    'plant_input_output',
    'required_duration_s',
]

#: Modes of a 6-UPS mechanism.
MODES = 6
#: A residue singular value counts as a mode when it carries this share of one mode's
#: |psi|^2 = w^2 / k: a true mode gives about 1, noise and leakage a small fraction.
MODE_SHARE = 0.25
#: Poles are refined on the bins within this fraction of their frequency (or 20 bandwidths).
NEAR_POLE_FRACTION = 0.08
#: Modes one pole can carry. A 6-UPS mechanism is at most three-fold symmetric, and the
#: symmetry groups that allows (C3, C3v) have no irreducible representation larger than
#: two, so no mode is more than doubly repeated. A residue of apparent rank 3 or more is
#: the tail of modes outside the band leaking in, not three modes (seen with a 20-60 Hz
#: band on a rig whose modes are 34-95 Hz: two poles of "3 modes" each passed as six).
MAX_MODES_PER_POLE = 2


#: Which base sample goes with u[n] (the force held over [t_n, t_n+1)): base_accel[n + 1].
#: The residues absorb the rest of the phase, and the fit is the same to rounding with 0.
BASE_LEAD_SAMPLES = 1
#: Base channel combinations below this fraction of the largest are not inputs of the fit.
BASE_RANK_TOLERANCE = 1e-6


class IdentificationError(ValueError):
    """Data that cannot support an identification; the message says why and what to change."""


@dataclasses.dataclass(frozen=True)
class RefusalLimits:
    """When an identification is refused rather than returned.

    Attributes:
        min_coherence: median multiple coherence over the band, below which the data are
            dominated by noise or by forces that were not measured.
        decay_times_per_segment: a segment (one of `segments`) must last this many ring-down
            times 1 / (zeta w) of the least damped mode the rig file predicts, s/s.
        min_segment_s: and at least this long, s.
        segments: disjoint segments fitted for the uncertainty.
        max_relative_residual: rms of the model's misfit over rms of the measured DFT.
    """

    min_coherence: float = 0.8
    decay_times_per_segment: float = 1.0
    min_segment_s: float = 1.0
    segments: int = 5
    max_relative_residual: float = 0.2


def identification_excitation(sample_rate_hz: float, duration_s: float, force_limit_n: float,
                              band_hz=(10.0, 300.0), peak_fraction: float = 0.5,
                              fade_s: float = 0.1, seed: int = 0) -> np.ndarray:
    """Band-limited random actuator force, one independent signal per leg, (N, 6) in N.

    White Gaussian noise with every DFT bin outside band_hz set to zero (so nothing is put
    outside the band), scaled so each leg's peak is peak_fraction * force_limit_n, faded in
    and out over fade_s (raised cosine) so it starts and ends at zero force.

    Raises:
        IdentificationError: a value out of range, named.
    """
    fs = float(sample_rate_hz)
    if not (math.isfinite(fs) and fs > 0):
        raise IdentificationError(f'sample_rate_hz must be positive, got {sample_rate_hz}')
    if not (math.isfinite(duration_s) and duration_s > 2 * fade_s and duration_s > 0):
        raise IdentificationError(f'duration_s must be longer than twice fade_s ({fade_s} s), '
                                  f'got {duration_s}')
    if not (math.isfinite(force_limit_n) and force_limit_n > 0):
        raise IdentificationError(f'force_limit_n must be positive (N): the injection is '
                                  f'scaled to it, got {force_limit_n}')
    if not 0 < peak_fraction <= 1:
        raise IdentificationError(f'peak_fraction must be in (0, 1], got {peak_fraction}')
    low, high = (float(v) for v in band_hz)
    if not 0 <= low < high < fs / 2:
        raise IdentificationError(f'band_hz must satisfy 0 <= low < high < {fs / 2:g} Hz '
                                  f'(Nyquist), got {band_hz}')
    count = int(round(duration_s * fs))
    rng = np.random.default_rng(seed)
    spectrum = rng.standard_normal((count // 2 + 1, 6)) + 1j * rng.standard_normal(
        (count // 2 + 1, 6))
    frequencies = np.fft.rfftfreq(count, 1.0 / fs)
    spectrum[(frequencies < low) | (frequencies > high)] = 0.0
    force = np.fft.irfft(spectrum, count, axis=0)
    fade = int(round(fade_s * fs))
    if fade > 0:
        ramp = 0.5 - 0.5 * np.cos(np.pi * np.arange(fade) / fade)
        force[:fade] *= ramp[:, None]
        force[-fade:] *= ramp[::-1, None]
    peak = np.max(np.abs(force), axis=0)
    return force * (peak_fraction * force_limit_n / np.where(peak > 0, peak, 1.0))


def plant_input_output(applied_force, leg_force):
    """(u, y): the held force and the passive force of a record, aligned for H_d.

    Row n of a record is the sensor sample at t_n: applied_force[n] the force held over the
    interval that ends at t_n, leg_force[n] = applied_force[n] - r[n]. The plant state
    x[n+1] follows from x[n] and the force over [t_n, t_n+1), applied_force[n+1], so
    u[n] = applied_force[n + 1] and y[n] = r[n] (N - 1 rows each, N).
    """
    applied = np.asarray(applied_force, dtype=float)
    sensed = np.asarray(leg_force, dtype=float)
    if applied.shape != sensed.shape or applied.ndim != 2 or applied.shape[1] != 6:
        raise IdentificationError(f'applied_force and leg_force must both be (N, 6), got '
                                  f'{applied.shape} and {sensed.shape}')
    if not (np.all(np.isfinite(applied)) and np.all(np.isfinite(sensed))):
        raise IdentificationError('the record contains NaN or infinite forces (lost '
                                  'samples?); record again or cut the record to whole samples')
    return applied[1:], (applied - sensed)[:-1]


# -- nonparametric estimate ------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class LegFrf:
    """H1 estimate of the leg-space FRF r / f and each output leg's multiple coherence.

    frequencies_hz (F,); response (F, 6, 6) [k, output leg, input leg]; coherence (F, 6).
    """

    frequencies_hz: np.ndarray
    response: np.ndarray
    coherence: np.ndarray


def leg_frf_h1(u, y, sample_rate_hz: float, segment_s: float,
               band_hz=(0.0, math.inf)) -> LegFrf:
    """H1 = S_yu S_uu^-1 over Hann-windowed, half-overlapping segments of segment_s (s).

    u (N, 6 + m): the leg forces, then m more measured inputs (the base accelerations); the
    coherence is each output's multiple coherence with all of them, the response the leg
    forces' part (F, 6, 6). A windowed estimate leaks for modes that ring longer than a
    segment; it is the picture and the coherence gate, not what the modal fit uses (that is
    exact, see the module).
    """
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    length = int(round(segment_s * sample_rate_hz))
    if length < 8 or u.shape[0] < length:
        raise IdentificationError(f'a {segment_s:g} s segment needs {length} samples, the '
                                  f'record has {u.shape[0]}; record longer')
    step = length // 2
    starts = range(0, u.shape[0] - length + 1, step)
    window = np.hanning(length)[:, None]
    frequencies = np.fft.rfftfreq(length, 1.0 / sample_rate_hz)
    keep = (frequencies >= band_hz[0]) & (frequencies <= band_hz[1])
    inputs = u.shape[1]
    suu = np.zeros((int(keep.sum()), inputs, inputs), dtype=complex)
    syu = np.zeros((int(keep.sum()), 6, inputs), dtype=complex)
    syy = np.zeros((int(keep.sum()), 6))
    for start in starts:
        uf = np.fft.rfft(u[start:start + length] * window, axis=0)[keep]
        yf = np.fft.rfft(y[start:start + length] * window, axis=0)[keep]
        suu += np.einsum('ki,kj->kij', uf, uf.conj())
        syu += np.einsum('ki,kj->kij', yf, uf.conj())
        syy += np.abs(yf) ** 2
    response = np.linalg.solve(suu.transpose(0, 2, 1), syu.transpose(0, 2, 1)).transpose(0, 2, 1)
    explained = np.einsum('kij,kij->ki', response, syu.conj()).real
    with np.errstate(divide='ignore', invalid='ignore'):
        coherence = np.clip(np.where(syy > 0, explained / syy, 0.0), 0.0, 1.0)
    return LegFrf(frequencies[keep], response[:, :, :6], coherence)


# -- the pole-residue fit ----------------------------------------------------------------------

def _poles(parameters: np.ndarray, sample_rate_hz: float):
    """(lambda, p): continuous and sampled poles from [f_n Hz, zeta] pairs."""
    pairs = np.asarray(parameters, dtype=float).reshape(-1, 2)
    omega = 2 * np.pi * pairs[:, 0]
    zeta = pairs[:, 1]
    lam = omega * (-zeta + 1j * np.sqrt(np.maximum(1.0 - zeta ** 2, 0.0)))
    return lam, np.exp(lam / sample_rate_hz)


class _BandData:
    """The DFT of one record over the band, and the projection onto a set of poles."""

    def __init__(self, frequencies_hz, U, Y, sample_rate_hz: float, scale: float | None = None):
        """Bins frequencies_hz (K,) of the input and output DFTs U (K, 6 + m), Y (K, 6):
        the six leg forces first, then m measured inputs whose residues are fitted but not
        turned into modes (the base accelerations); `scale` the rms the misfit is measured
        against (default: of Y)."""
        self.sample_rate_hz = float(sample_rate_hz)
        self.frequencies_hz = frequencies_hz
        self.z = np.exp(2j * np.pi * frequencies_hz / sample_rate_hz)
        self.U, self.Y = U, Y
        self.inputs = U.shape[1]
        self.width = 2 * self.inputs + 2       # regressor columns per pole
        self.Y_real = np.vstack([Y.real, Y.imag])
        self.scale = scale or float(np.sqrt(np.mean(np.abs(Y) ** 2))) or 1.0
        self._cache = None

    @classmethod
    def of_record(cls, u, y, sample_rate_hz: float, band_hz) -> '_BandData':
        """One DFT of the whole record (no window), kept over band_hz."""
        frequencies = np.fft.rfftfreq(u.shape[0], 1.0 / sample_rate_hz)
        keep = (frequencies >= band_hz[0]) & (frequencies <= band_hz[1])
        return cls(frequencies[keep], np.fft.rfft(u, axis=0)[keep],
                   np.fft.rfft(y, axis=0)[keep], sample_rate_hz)

    def _columns(self, plus: np.ndarray, minus: np.ndarray) -> np.ndarray:
        """Complex regressor (K, width P) from per-pole g + g* and j (g - g*) columns (K, P)."""
        z = self.z[:, None]
        blocks = []
        for i in range(plus.shape[1]):
            blocks += [self.U * plus[:, i:i + 1], self.U * minus[:, i:i + 1],
                       z * plus[:, i:i + 1], z * minus[:, i:i + 1]]
        return np.hstack(blocks)

    def regressor(self, p: np.ndarray) -> np.ndarray:
        """Real regressor (2K, width P): per pole the real and imaginary parts of B (one
        column each per input) and of the transient vector c (2 columns)."""
        z = self.z[:, None]
        g, gc = 1.0 / (z - p[None, :]), 1.0 / (z - p.conj()[None, :])
        phi = self._columns(g + gc, 1j * (g - gc))
        return np.vstack([phi.real, phi.imag])

    def _evaluate(self, parameters):
        """(theta, residual, Q, phi-norms) for the poles of `parameters`, kept for the
        Jacobian that least_squares asks for at the same point."""
        key = np.asarray(parameters, dtype=float).tobytes()
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1]
        _, p = _poles(parameters, self.sample_rate_hz)
        phi = self.regressor(p)
        norms = np.linalg.norm(phi, axis=0)
        norms[norms == 0] = 1.0
        q, r = np.linalg.qr(phi / norms)
        coefficients = q.T @ self.Y_real
        theta = scipy.linalg.solve_triangular(r, coefficients) / norms[:, None] \
            if np.min(np.abs(np.diag(r))) > 1e-13 * np.max(np.abs(np.diag(r))) else \
            np.linalg.lstsq(phi, self.Y_real, rcond=None)[0]
        value = (theta, self.Y_real - q @ coefficients, q)
        self._cache = (key, value)
        return value

    def residual_matrix(self, parameters) -> np.ndarray:
        """The misfit (2K, 6) [real rows, then imaginary] left by the poles of `parameters`."""
        if np.size(parameters) == 0:
            return self.Y_real
        return self._evaluate(parameters)[1]

    def subset(self, keep: np.ndarray) -> '_BandData':
        """The same record on the bins `keep` (the DFT relation holds bin by bin)."""
        return _BandData(self.frequencies_hz[keep], self.U[keep], self.Y[keep],
                         self.sample_rate_hz, self.scale)

    def residual_vector(self, parameters: np.ndarray) -> np.ndarray:
        return (self._evaluate(parameters)[1] / self.scale).ravel()

    def jacobian(self, parameters: np.ndarray) -> np.ndarray:
        """d residual / d [f, zeta] per pole, Kaufman's variable-projection approximation
        -P_perp (d Phi / d alpha) theta: one projection per parameter, no finite differences."""
        theta, _, q = self._evaluate(parameters)
        pairs = np.asarray(parameters, dtype=float).reshape(-1, 2)
        lam, p = _poles(parameters, self.sample_rate_hz)
        omega, zeta = 2 * np.pi * pairs[:, 0], pairs[:, 1]
        root = np.sqrt(np.maximum(1.0 - zeta ** 2, 1e-12))
        dlam = {0: 2 * np.pi * (-zeta + 1j * root), 1: omega * (-1.0 - 1j * zeta / root)}
        z = self.z[:, None]
        g, gc = 1.0 / (z - p[None, :]), 1.0 / (z - p.conj()[None, :])
        columns = []
        for i in range(p.size):
            rows = slice(self.width * i, self.width * (i + 1))
            for which in (0, 1):
                dp = p[i] * dlam[which][i] / self.sample_rate_hz
                dg, dgc = g[:, i:i + 1] ** 2 * dp, gc[:, i:i + 1] ** 2 * np.conj(dp)
                dphi = self._columns(dg + dgc, 1j * (dg - dgc))
                change = dphi @ theta[rows]
                change = np.vstack([change.real, change.imag])
                change -= q @ (q.T @ change)
                columns.append(-(change / self.scale).ravel())
        return np.column_stack(columns)

    def residues(self, parameters: np.ndarray) -> np.ndarray:
        """Sampled residues B_p (P, 6, 6) [pole, output leg, input leg] of the leg forces."""
        theta = self._evaluate(parameters)[0]
        w, m = self.width, self.inputs
        out = np.empty((theta.shape[0] // w, 6, 6), dtype=complex)
        for i in range(out.shape[0]):
            block = theta[w * i:w * i + 2 * m]
            out[i] = (block[:6] + 1j * block[m:m + 6]).T
        return out


def _refine(data: _BandData, parameters: np.ndarray, max_evaluations: int = 50) -> np.ndarray:
    pairs = np.asarray(parameters, dtype=float).reshape(-1, 2)
    nyquist = data.sample_rate_hz / 2
    low = np.tile([data.frequencies_hz[0] * 0.5, 1e-5], pairs.shape[0])
    high = np.tile([nyquist * 0.99, 0.7], pairs.shape[0])
    start = np.clip(pairs.ravel(), low * 1.0001, high * 0.9999)
    # The poles are set by the bins near them: fit those (the residues and transients of
    # the whole band follow by linear least squares afterwards).
    near = np.zeros(data.frequencies_hz.size, dtype=bool)
    for f, zeta in pairs:
        width = max(NEAR_POLE_FRACTION, 20 * zeta) * f
        near |= np.abs(data.frequencies_hz - f) <= width
    if np.count_nonzero(near) >= 20 * pairs.shape[0]:
        data = data.subset(near)
    result = scipy.optimize.least_squares(data.residual_vector, start, jac=data.jacobian,
                                          bounds=(low, high), x_scale='jac', xtol=1e-9,
                                          ftol=1e-10, gtol=1e-10, max_nfev=max_evaluations)
    return result.x


def _modal_residues(data: _BandData, parameters, stiffness: float, c_over_k: float):
    """(lambda, shapes): continuous poles and per pole the modal matrix psi psi^T (its real
    part: A 2 j w_d / (k + c lambda) is real for a proportionally damped mode)."""
    lam, p = _poles(parameters, data.sample_rate_hz)
    residues = data.residues(parameters)
    shapes = []
    for i in range(p.size):
        continuous = residues[i] * lam[i] / (p[i] - 1.0)
        modal = continuous * 2j * lam[i].imag / (stiffness * (1.0 + c_over_k * lam[i]))
        shapes.append(modal.real)
    return lam, shapes


def _counts_of(lam, shapes, stiffness: float) -> list:
    """Modes carried by each pole: singular values of psi psi^T over one mode's w^2 / k."""
    counts = []
    for lam_i, shape in zip(lam, shapes):
        share = np.linalg.svd(shape, compute_uv=False) * stiffness / abs(lam_i) ** 2
        counts.append(min(int(np.count_nonzero(share > MODE_SHARE)), MAX_MODES_PER_POLE))
    return counts


def _mode_counts(data: _BandData, parameters, stiffness: float, c_over_k: float) -> list:
    return _counts_of(*_modal_residues(data, parameters, stiffness, c_over_k), stiffness)


def _fit_poles(data: _BandData, stiffness: float, c_over_k: float, modes: int = MODES,
               max_poles: int = 8):
    """Greedy pole addition (module docstring, step 3). Returns refined [f, zeta] pairs."""
    parameters = np.zeros(0)
    smooth = np.ones(5) / 5.0
    input_power = np.convolve(np.sum(np.abs(data.U[:, :6]) ** 2, axis=1), smooth,
                              mode='same')
    counts = []
    for _ in range(max_poles):
        residual = data.residual_matrix(parameters)
        half = residual.shape[0] // 2
        power = np.sum(residual[:half] ** 2 + residual[half:] ** 2, axis=1)
        ratio = np.convolve(power, smooth, mode='same') / np.maximum(input_power, 1e-300)
        peak_hz = float(data.frequencies_hz[int(np.argmax(ratio))])
        trial = _refine(data, np.concatenate([parameters, [peak_hz, 0.01]]))
        trial_counts = _mode_counts(data, trial, stiffness, c_over_k)
        if trial_counts[-1] == 0:
            break                   # the new pole explains no mode: nothing left to find
        parameters, counts = trial, trial_counts
        if sum(counts) >= modes:
            break
    return _split_merged(data, parameters, counts, stiffness, c_over_k)


def _split_merged(data: _BandData, parameters, counts, stiffness: float, c_over_k: float):
    """Try two poles where one carries several modes: two modes closer than their
    bandwidth first fit as one pole of rank 2. Kept split only if that halves the misfit
    and each new pole carries a mode; an exactly repeated pair stays one pole. The misfit
    compared is the one near the pole: other poles' misfit must not hide the gain."""
    pairs = np.asarray(parameters, dtype=float).reshape(-1, 2)
    for i in np.flatnonzero(np.asarray(counts) >= 2):
        f, zeta = pairs[i]
        near = np.abs(data.frequencies_hz - f) <= max(NEAR_POLE_FRACTION, 20 * zeta) * f
        if not near.any():
            continue                # a pole beyond the band: no data to split it on
        before = _misfit(data, pairs.ravel(), near)
        spread = max(zeta, 0.002)
        trial = np.vstack([np.delete(pairs, i, axis=0),
                           [[f * (1 - spread), zeta], [f * (1 + spread), zeta]]])
        trial = _refine(data, trial.ravel(), max_evaluations=20).reshape(-1, 2)
        trial_counts = _mode_counts(data, trial.ravel(), stiffness, c_over_k)
        separated = abs(trial[-1, 0] - trial[-2, 0]) > 1e-4 * f
        if separated and min(trial_counts[-2:]) >= 1 \
                and _misfit(data, trial.ravel(), near) < 0.5 * before:
            return _split_merged(data, trial.ravel(), trial_counts, stiffness, c_over_k)
    return pairs.ravel()


def _misfit(data: _BandData, parameters, bins=None) -> float:
    """rms of the misfit over all bins, or over the bins selected by `bins`."""
    residual = data.residual_matrix(parameters)
    if bins is not None:
        residual = residual[np.concatenate([bins, bins])]
    return float(np.sqrt(np.mean(residual ** 2)) / data.scale)


def _shapes_from_modal(shape: np.ndarray, count: int):
    """Mass-normalised output-side mode shapes (6, count) of one pole's modal matrix."""
    left, values, right_t = np.linalg.svd(shape)
    columns = []
    for j in range(count):
        u = left[:, j]
        alignment = abs(float(u @ right_t[j]))
        column = u * math.sqrt(values[j] * alignment)
        columns.append(column * np.sign(column[np.argmax(np.abs(column))]))
    return np.column_stack(columns)


@dataclasses.dataclass(frozen=True)
class _Fit:
    frequencies_hz: np.ndarray    # (6,)
    damping_ratios: np.ndarray    # (6,)
    psi: np.ndarray               # (6, 6)
    groups: tuple                 # modes per pole, in the order of the modes
    relative_residual: float
    parameters: np.ndarray


def _fit(data: _BandData, stiffness: float, c_over_k: float, parameters=None,
         modes: int = MODES) -> _Fit:
    if parameters is None:
        parameters = _fit_poles(data, stiffness, c_over_k, modes)
    else:
        parameters = _refine(data, parameters)
    lam, shapes = _modal_residues(data, parameters, stiffness, c_over_k)
    counts = _counts_of(lam, shapes, stiffness)
    order = np.argsort(np.abs(lam))
    frequencies, damping, columns, groups = [], [], [], []
    for i in order:
        if counts[i] == 0:
            continue
        columns.append(_shapes_from_modal(shapes[i], counts[i]))
        frequencies += [abs(lam[i]) / (2 * np.pi)] * counts[i]
        damping += [-lam[i].real / abs(lam[i])] * counts[i]
        groups.append(counts[i])
    psi = np.hstack(columns) if columns else np.zeros((6, 0))
    residual = data.residual_vector(parameters)
    return _Fit(np.array(frequencies), np.array(damping), psi, tuple(groups),
                float(np.sqrt(np.mean(residual ** 2))),
                parameters.reshape(-1, 2)[order].ravel())


def _align(psi: np.ndarray, reference: np.ndarray, groups) -> np.ndarray:
    """psi with each group of modes rotated (orthogonal Procrustes) onto the reference's:
    within a repeated pair any rotation is as good, so segments are compared aligned."""
    out = psi.copy()
    start = 0
    for count in groups:
        cols = slice(start, start + count)
        left, _, right_t = np.linalg.svd(psi[:, cols].T @ reference[:, cols])
        out[:, cols] = psi[:, cols] @ (left @ right_t)
        start += count
    return out


def mode_subspace_agreement(psi_a, psi_b, frequencies_hz, tolerance: float = 0.005):
    """Per mode, cos^2 of the largest principal angle between the spaces spanned by the
    modes of psi_a and psi_b at (nearly) the same frequency: the MAC of a single mode, and
    for a repeated pair the agreement of the pair's plane (any basis of it is a valid Psi)."""
    frequencies = np.asarray(frequencies_hz, dtype=float)
    out = np.empty(frequencies.size)
    for i, f in enumerate(frequencies):
        group = np.flatnonzero(np.abs(frequencies - f) <= tolerance * f)
        angles = scipy.linalg.subspace_angles(np.asarray(psi_a)[:, group],
                                              np.asarray(psi_b)[:, group])
        out[i] = math.cos(float(np.max(angles))) ** 2
    return out


@dataclasses.dataclass(frozen=True)
class LegModalModel:
    """An identified leg-space modal model, SI units (frequencies in Hz).

    Attributes:
        natural_frequencies_hz, damping_ratios: (6,) ascending, with *_std.
        psi: (6, 6) mass-normalised leg-space mode shapes, rows legs, columns modes
            (Psi = J Phi, eq. 20); psi_std the same shape.
        mode_groups: modes per identified pole (2 for a repeated pair: any orthogonal
            rotation of that pair's columns is an equally valid Psi).
        coherence: (6,) per mode, the share of the measured response within three
            half-power bandwidths of it that the model explains (1 - misfit / response
            power): the fit's coherence at that mode.
        band_coherence: median multiple coherence (H1, Hann segments) over the band.
        relative_residual: rms misfit of the model over rms of the measured DFT.
        sample_rate_hz, duration_s, band_hz: what the data were.
        psi_segments: (segments, 6, 6) the segment fits' Psi (aligned), for propagating
            the uncertainty to what is computed from Psi.
    """

    natural_frequencies_hz: np.ndarray
    natural_frequencies_hz_std: np.ndarray
    damping_ratios: np.ndarray
    damping_ratios_std: np.ndarray
    psi: np.ndarray
    psi_std: np.ndarray
    mode_groups: tuple
    coherence: np.ndarray
    band_coherence: float
    relative_residual: float
    sample_rate_hz: float
    duration_s: float
    band_hz: tuple
    psi_segments: np.ndarray
    pole_parameters: np.ndarray

    @property
    def omega(self) -> np.ndarray:
        return 2 * np.pi * self.natural_frequencies_hz


def _explained_share(data: _BandData, fit: _Fit) -> np.ndarray:
    """Per mode, 1 - misfit power / response power over the bins within three half-power
    bandwidths of it: the parametric counterpart of the coherence, free of the leakage
    that biases a windowed estimate near a lightly damped mode."""
    residual = data.residual_matrix(fit.parameters)
    half = residual.shape[0] // 2
    misfit = np.sum(residual[:half] ** 2 + residual[half:] ** 2, axis=1)
    response = np.sum(np.abs(data.Y) ** 2, axis=1)
    out = []
    for f, zeta in zip(fit.frequencies_hz, fit.damping_ratios):
        near = np.abs(data.frequencies_hz - f) <= max(3 * 2 * zeta * f, 2 * (
            data.frequencies_hz[1] - data.frequencies_hz[0]))
        out.append(1.0 - float(np.sum(misfit[near]) / max(np.sum(response[near]), 1e-300)))
    return np.array(out)


def required_duration_s(model, band_hz=(10.0, 300.0),
                        limits: RefusalLimits = RefusalLimits()):
    """(record s, segment s, ring-down s): how long an identification record must be.

    Each of limits.segments segments must hold decay_times_per_segment ring-down times
    1 / (zeta w) of the least damped mode the model predicts (zeta w = (c/k) w^2 / 2 for
    the rig's proportional damping), 20 periods of the band's low edge, and min_segment_s.
    """
    decay = float(np.max(2.0 / (model.c_over_k * model.omega ** 2))) if model.c_over_k > 0 \
        else math.inf
    segment = max(limits.min_segment_s, limits.decay_times_per_segment * decay,
                  20.0 / max(float(band_hz[0]), 1e-3))
    return limits.segments * segment, segment, decay


def _check_length(count: int, sample_rate_hz: float, model, limits: RefusalLimits,
                  band_hz) -> None:
    """Refuse a record too short for the segments the uncertainty needs."""
    needed, segment, decay = required_duration_s(model, band_hz, limits)
    have = count / sample_rate_hz
    if have < needed:
        raise IdentificationError(
            f'too short: the record lasts {have:.2f} s, the identification needs '
            f'{needed:.2f} s ({limits.segments} segments of {segment:.2f} s: at least '
            f'{limits.decay_times_per_segment:g} ring-down times 1/(zeta w) = {decay:.2f} s of '
            f'the least damped mode, and 20 periods of the band\'s low edge); record longer')


def base_input(base_accel, rows: int, lead: int = BASE_LEAD_SAMPLES) -> np.ndarray:
    """The base accelerations as the fit's extra inputs, aligned with plant_input_output's
    u[n] = applied_force[n + 1]: from row n of base_accel[n + lead] (rows rows), the
    independent combinations of its channels that move at all (a floor moving along z
    alone is one input, not six of which five are zero: those would make the fit singular).
    """
    base = np.asarray(base_accel, dtype=float)
    if base.ndim != 2 or base.shape[1] != 6 or base.shape[0] < rows + lead:
        raise IdentificationError(f'base_accel must be (N, 6) like the forces, got '
                                  f'{base.shape}')
    if not np.all(np.isfinite(base)):
        raise IdentificationError('the record contains NaN or infinite base accelerations')
    base = base[lead:lead + rows]
    _, singular, directions = np.linalg.svd(base, full_matrices=False)
    moving = singular > BASE_RANK_TOLERANCE * singular.max() if singular.max() > 0 else \
        np.zeros(6, bool)
    return base @ directions[moving].T


def identify_leg_modes(applied_force, leg_force, sample_rate_hz: float, model,
                       band_hz=(10.0, 300.0), limits: RefusalLimits = RefusalLimits(),
                       base_accel=None) -> LegModalModel:
    """Identify the leg-space modal model from one record (module docstring for the method).

    Args:
        applied_force, leg_force: (N, 6) per sample, N: the force the actuators held over
            the interval ending at the sample, and the leg force sensors (open or closed
            loop: the relation r = H f holds either way).
        base_accel: (N, 6) the base accelerometers' samples, or None for a still base: with
            them the base-driven part of r is fitted too (six more inputs sharing the
            poles), so the identification works on a floor that moves.
        sample_rate_hz: Hz.
        model: the MechanismModel of the rig file: its leg stiffness k and c/k turn
            residues into mode shapes; its modes only set how long a record must be.
        band_hz: the frequencies fitted, Hz: the band the injection excited.
        limits: when to refuse.

    Raises:
        IdentificationError: the reason (too short, low coherence, a mode missing, a poor
            fit), and what to change.
    """
    u, y = plant_input_output(applied_force, leg_force)
    if base_accel is not None:
        u = np.hstack([u, base_input(base_accel, u.shape[0])])
    band = (float(band_hz[0]), float(band_hz[1]))
    _check_length(u.shape[0], sample_rate_hz, model, limits, band)
    segment_count = u.shape[0] // limits.segments
    frf = leg_frf_h1(u, y, sample_rate_hz, segment_count / sample_rate_hz / 4, band)
    band_coherence = float(np.median(frf.coherence))
    if band_coherence < limits.min_coherence:
        raise IdentificationError(
            f'low coherence: the median multiple coherence over {band[0]:g}-{band[1]:g} Hz is '
            f'{band_coherence:.2f} (need {limits.min_coherence:g}): sensor noise or an '
            + ('unmeasured force dominates; inject more force' if base_accel is not None else
               'unmeasured force (base motion) dominates; inject more force, keep the base '
               'still or give the base accelerations'))
    stiffness, c_over_k = float(model.rig.stiffness), float(model.c_over_k)
    full_data = _BandData.of_record(u, y, sample_rate_hz, band)
    full = _fit(full_data, stiffness, c_over_k)
    # A pole outside the band is an extrapolation from the band's edge, not a measurement.
    inside = (full.frequencies_hz >= band[0]) & (full.frequencies_hz <= band[1])
    found = int(np.count_nonzero(inside))
    if found < MODES:
        listed = ', '.join(f'{f:.1f}' for f in full.frequencies_hz[inside])
        outside = ', '.join(f'{f:.1f}' for f in full.frequencies_hz[~inside])
        raise IdentificationError(
            f'a mode missing: found {found} of {MODES} modes ({listed} Hz) in '
            f'{band[0]:g}-{band[1]:g} Hz' + (f' ({outside} Hz outside it)' if outside else '')
            + '; widen the excitation band to cover every mode (the rig file has '
            f'{model.natural_frequencies_hz.min():.1f}-'
            f'{model.natural_frequencies_hz.max():.1f} Hz)')
    found = full.frequencies_hz.size
    if found > MODES:
        raise IdentificationError(
            f'{found} modes found, a 6-UPS mechanism has {MODES}: the data hold dynamics the '
            'model does not (leg resonances, a loose part?); narrow the band below them')
    if full.relative_residual > limits.max_relative_residual:
        raise IdentificationError(
            f'poor fit: the modal model leaves {full.relative_residual:.1%} of the response '
            f'unexplained (limit {limits.max_relative_residual:.0%}); check the record')
    segments = []
    for k in range(limits.segments):
        rows = slice(k * segment_count, (k + 1) * segment_count)
        data = _BandData.of_record(u[rows], y[rows], sample_rate_hz, band)
        segments.append(_fit(data, stiffness, c_over_k, full.parameters))
    usable = [s for s in segments if s.groups == full.groups]
    if len(usable) < 2:
        raise IdentificationError('the segments of the record disagree on the modes found: '
                                  'the data cannot support an uncertainty; record longer')
    root = math.sqrt(len(usable))
    psi_segments = np.array([_align(s.psi, full.psi, full.groups) for s in usable])
    coherence = _explained_share(full_data, full)
    return LegModalModel(
        natural_frequencies_hz=full.frequencies_hz,
        natural_frequencies_hz_std=np.std([s.frequencies_hz for s in usable], axis=0,
                                          ddof=1) / root,
        damping_ratios=full.damping_ratios,
        damping_ratios_std=np.std([s.damping_ratios for s in usable], axis=0, ddof=1) / root,
        psi=full.psi, psi_std=np.std(psi_segments, axis=0, ddof=1) / root,
        mode_groups=full.groups, coherence=coherence, band_coherence=band_coherence,
        relative_residual=full.relative_residual, sample_rate_hz=float(sample_rate_hz),
        duration_s=u.shape[0] / sample_rate_hz, band_hz=band, psi_segments=psi_segments,
        pole_parameters=full.parameters)


def fitted_leg_frf(identified: LegModalModel, frequencies_hz, stiffness: float,
                   c_over_k: float) -> np.ndarray:
    """The identified model's continuous leg-space FRF (F, 6, 6) at frequencies_hz:
    sum_i (k + c s) psi_i psi_i^T / (s^2 + 2 zeta_i w_i s + w_i^2)."""
    s = 2j * np.pi * np.asarray(frequencies_hz, dtype=float)
    w = identified.omega
    zeta = identified.damping_ratios
    modal = stiffness * (1.0 + c_over_k * s[:, None]) / (
        s[:, None] ** 2 + 2 * zeta * w * s[:, None] + w ** 2)
    return np.einsum('im,km,jm->kij', identified.psi, modal, identified.psi)
