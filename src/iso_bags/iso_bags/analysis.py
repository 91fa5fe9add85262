"""Transmissibility of a recorded session, per DOF and per mode (pure: numpy/scipy, no ROS).

Modal coordinates are the core's (``core.identify.modal_projection``): a base acceleration a
(the base plate's twist acceleration at the rig-frame origin) is the modal base motion
d_Phi = Phi^-1 T a (so ``modal_excitation(model)[:, j]`` is d_Phi = e_j), and a payload
acceleration q_dd (at its centre of mass) is q_Phi = Phi^-1 q_dd. Mode i's transmissibility
is q_Phi,i / d_Phi,i, the quantity of eqs. 12, 15 and 27 and of ``sampled_transmissibility``.

Estimator: H1 = S_xy / S_xx with Welch averaging (Hann window, 50 % overlap), coherence
|S_xy|^2 / (S_xx S_yy). Each mode is treated as one input and one output: exact when the loop
is modally decoupled (the isotropic law on its design model, and the open loop, since the
rig's damping c J^T J is proportional to its stiffness); a coupled loop shows up as low
coherence. Per mode, eta, the corner frequency and the damping ratio are fitted to eq. 27's
shape with ``core.identify.identify_mode`` (eq. 15 inverted for the effective modal loop gain
N = g_P + g_I/s + g_II/s^2, then eqs. 23-25), over a band where the coherence is good. That
fit weights every frequency by its relative error; Levy's direct fit of eq. 27
(``fit_second_order``) weights the top of the band by s^2 and is too sensitive to noise there
for measured data. Given the loop filter L(j w), the design values come out (as in the
offline demo); without it, the effective ones.

Lightly damped modes ring for seconds (decay time tau = 1 / (zeta omega), core/frf_plan.py),
so the estimate follows rules set by tau (docs/bags.md, Estimating a transmissibility): the
first tau ln(1 / 0.002) of the session are dropped (the start-up ring-down); without an
asked resolution, the Welch segment is long enough to resolve the narrowest peak to 1 %;
every bin carries its coherence and the random error that follows from it, and bins below
the coherence threshold are flagged and left out of the fits; and the analysis warns, in
words, where the session cannot support what was asked.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import scipy.signal

# ModalProjection and modal_projection are the core's, named here for the analysis' users
from iso_controller.core.frf_plan import (PEAK_BIAS_TOLERANCE, magnitude_random_error,
                                          modal_decay_times_s, peak_bias,
                                          segment_for_peak_bias_s, settle_time_s)
from iso_controller.core.identify import (ModalProjection, identify_mode, isotropy_spread,
                                          modal_projection)
from iso_controller.core.mechanism import MechanismModel

__all__ = ['ModalProjection', 'FrequencyResponse', 'ModeResult', 'SessionAnalysis',
           'modal_projection', 'h1_estimate', 'welch_segment', 'segment_from_decay',
           'analyse_session', 'compare_sessions', 'DOF_NAMES', 'CLOSED_LOOP_BAND_HZ',
           'OPEN_LOOP_BAND_HZ', 'MIN_AVERAGES']

DOF_NAMES = ('x', 'y', 'z', 'rx', 'ry', 'rz')
#: Default fit bands, Hz. Closed loop: up to 30 Hz, because the payload accelerometer (an
#: interval mean) also carries the ripple of the held actuator force, which grows with
#: frequency and with the mode's stiffness (at 10 kHz, against the exact sampled response at
#: the sample instants: ~1 % to 20 Hz, ~6 % at 40 Hz for the 115 Hz modes), and that biases
#: eta when the band reaches 50 Hz. Open loop: its resonances (42-115 Hz on the default rig)
#: need a wider band.
CLOSED_LOOP_BAND_HZ = (2.0, 30.0)
OPEN_LOOP_BAND_HZ = (2.0, 250.0)
#: Welch segments are at most a quarter of the analysed samples: with 50 % overlap that is
#: at least 7 averages; fewer than MIN_AVERAGES are warned about (random error, see
#: core.frf_plan.magnitude_random_error).
MIN_AVERAGES = 7


@dataclasses.dataclass
class FrequencyResponse:
    """H1 estimates of several channels: frequencies_hz (F,), response (F, C) complex,
    coherence (F, C) in [0, 1], averages (number of Welch segments)."""

    frequencies_hz: np.ndarray
    response: np.ndarray
    coherence: np.ndarray
    averages: int

    @property
    def random_error(self) -> np.ndarray:
        """(F, C) normalised random error of |H1| from the coherence and the averages."""
        return magnitude_random_error(self.coherence, self.averages)


def welch_segment(sample_rate_hz: float, samples: int, resolution_hz: float = 0.5) -> int:
    """Welch segment length: a power of two near fs / resolution, at most samples / 4."""
    target = max(16.0, sample_rate_hz / resolution_hz)
    length = 2 ** int(round(math.log2(target)))
    while length > max(16, samples // 4):
        length //= 2
    return int(length)


def segment_from_decay(sample_rate_hz: float, samples: int, decay_time_s: float) -> int:
    """Welch segment for a loop whose slowest decay time is tau: the power of two at least
    core.frf_plan.segment_for_peak_bias_s(tau) long (27 tau: 1 % at the narrowest peak), at
    most samples / 4."""
    wanted = segment_for_peak_bias_s(decay_time_s) * sample_rate_hz
    length = 2 ** max(4, int(math.ceil(math.log2(max(16.0, wanted)))))
    while length > max(16, samples // 4):
        length //= 2
    return int(length)


def h1_estimate(inputs: np.ndarray, outputs: np.ndarray, sample_rate_hz: float,
                segment: int) -> FrequencyResponse:
    """Channel-by-channel H1 = S_xy / S_xx and coherence of (N, C) inputs and outputs."""
    x = np.asarray(inputs, dtype=float)
    y = np.asarray(outputs, dtype=float)
    x = x - x.mean(axis=0)
    y = y - y.mean(axis=0)
    kw = dict(fs=sample_rate_hz, window='hann', nperseg=segment, noverlap=segment // 2,
              detrend=False, axis=0)
    f, sxx = scipy.signal.welch(x, **kw)
    _, syy = scipy.signal.welch(y, **kw)
    _, sxy = scipy.signal.csd(x, y, **kw)
    with np.errstate(divide='ignore', invalid='ignore'):
        h = sxy / sxx
        coherence = np.abs(sxy) ** 2 / (sxx * syy)
    averages = 1 + max(0, (x.shape[0] - segment) // (segment - segment // 2))
    return FrequencyResponse(f, h, np.nan_to_num(coherence), averages)


@dataclasses.dataclass
class ModeResult:
    """One mode's identification (eq. 27 fit) and its transmissibility figures."""

    mode: int
    natural_frequency_hz: float
    eta: float
    corner_hz: float
    damping_ratio: float
    fit_residual: float
    band_hz: tuple
    mean_coherence: float
    abs_t: dict           # frequency (Hz, as text) -> |T|
    peak_abs_t: float
    peak_frequency_hz: float
    abs_t_coherence: dict = dataclasses.field(default_factory=dict)     # same keys
    abs_t_random_error: dict = dataclasses.field(default_factory=dict)  # relative, same keys
    abs_t_valid: dict = dataclasses.field(default_factory=dict)   # coherence >= threshold
    decay_time_s: float = float('nan')    # the loop's decay time the rules used for it
    peak_bias: float = float('nan')       # expected flattening of its peak (frf_plan)

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclasses.dataclass
class SessionAnalysis:
    """Everything computed from one session: responses, per-mode results, isotropy."""

    label: str
    sample_rate_hz: float
    duration_s: float
    samples: int
    per_dof: FrequencyResponse
    per_mode: FrequencyResponse
    modes: list
    time_s: np.ndarray
    payload_accel: np.ndarray
    payload_rms: list     # per DOF, SI units
    transient_s: float = 0.0              # start of the session left out, s
    min_coherence: float = 0.8            # the gate of the fits and of abs_t_valid
    warnings: list = dataclasses.field(default_factory=list)   # what it cannot support

    def isotropy(self) -> dict:
        """Spread across the modes, (max - min) / mean, of eta, corner and damping."""
        return {key: isotropy_spread([getattr(m, key) for m in self.modes])
                for key in ('eta', 'corner_hz', 'damping_ratio')}

    def summary(self) -> dict:
        return {'label': self.label, 'sample_rate_hz': self.sample_rate_hz,
                'duration_s': self.duration_s, 'samples': self.samples,
                'transient_dropped_s': self.transient_s,
                'welch_averages': self.per_mode.averages,
                'resolution_hz': float(self.per_mode.frequencies_hz[1]),
                'min_coherence': self.min_coherence, 'warnings': list(self.warnings),
                'modes': [m.as_dict() for m in self.modes],
                'isotropy_spread': self.isotropy(),
                'payload_accel_rms': dict(zip(DOF_NAMES, self.payload_rms))}


def _at(f, h, f0):
    return float(abs(np.interp(f0, f, h.real) + 1j * np.interp(f0, f, h.imag)))


def _smoothing(bias: float, what: str) -> str:
    """What a window does to a peak, in words: the bias formula holds only while small."""
    return f'does not resolve {what}' if bias > 0.3 else \
        f'flattens {what} by about {100 * bias:.0f} %'


def analyse_session(base_accel, payload_accel, sample_rate_hz: float, model: MechanismModel,
                    label: str = 'session', band_hz=CLOSED_LOOP_BAND_HZ,
                    resolution_hz: float | None = 0.5, min_coherence: float = 0.8,
                    table_hz=(1.0, 5.0, 10.0, 50.0), loop_filter=None,
                    decay_time_s=None, transient_s: float | None = None) -> SessionAnalysis:
    """Transmissibility per DOF and per mode, and the eq.-27 fit per mode.

    Args:
        base_accel, payload_accel: (N, 6) rig-frame accelerations [m/s^2 x3, rad/s^2 x3],
            base at the rig-frame origin, payload at its centre of mass, one row per sample.
        sample_rate_hz: the sample rate, Hz.
        model: the rig's mechanism model (defines the modes).
        band_hz: fit band, Hz; only frequencies with coherence >= min_coherence are used.
        resolution_hz: target Welch resolution, Hz; None: from the decay (segment_from_decay).
        loop_filter: callable f_hz -> L(j 2 pi f) of the controller's band-limiting filter,
            or None (the identified values are then the effective ones).
        decay_time_s: the decay time of the loop that ran, s: a number for the whole loop
            (core.frf_plan.loop_decay_time_s) or one per mode; None: the open loop's,
            core.frf_plan.modal_decay_times_s(model), which a closed loop only shortens.
        transient_s: start of the session to leave out, s; None: the ring-down rule
            settle_time_s(max decay), but at most half the session (and then a warning).
    """
    base_accel = np.asarray(base_accel, dtype=float)
    payload_accel = np.asarray(payload_accel, dtype=float)
    if base_accel.shape != payload_accel.shape or base_accel.ndim != 2 \
            or base_accel.shape[1] != 6:
        raise ValueError(f'accelerations must be (N, 6) each, got {base_accel.shape} and '
                         f'{payload_accel.shape}')
    count = base_accel.shape[0]
    if count < 64:
        raise ValueError(f'{count} samples are too few for a transmissibility estimate')
    fs = float(sample_rate_hz)
    decay = np.broadcast_to(modal_decay_times_s(model) if decay_time_s is None
                            else np.asarray(decay_time_s, dtype=float), (6,)).copy()
    # one decay per mode: each mode's own resonance; one for the loop: its slowest pole
    per_mode_decay = decay_time_s is None or np.ndim(decay_time_s) == 1
    if not np.all(np.isfinite(decay) & (decay > 0)):
        raise ValueError(f'decay_time_s must be positive and finite (one number, or one per '
                         f'mode), got {decay_time_s}')
    warnings = []
    needed = settle_time_s(float(decay.max()))
    if transient_s is None:
        transient_s = min(needed, 0.5 * count / fs)
        if transient_s < needed:
            warnings.append(
                f'the session ({count / fs:.3g} s) is too short for the loop\'s ring-down: '
                f'its slowest decay is {decay.max():.3g} s per e-fold, so the first '
                f'{needed:.3g} s should be left out before estimating; left out only '
                f'{transient_s:.3g} s (half the session): record a longer one')
    elif not 0.0 <= transient_s < count / fs:
        raise ValueError(f'transient_s must be in [0, {count / fs:g}) s (the session), got '
                         f'{transient_s}')
    first = int(round(transient_s * fs))
    base, payload = base_accel[first:], payload_accel[first:]
    if base.shape[0] < 64:
        raise ValueError(f'{base.shape[0]} samples are left after the transient: too few')
    if resolution_hz is None:
        segment = segment_from_decay(fs, base.shape[0], float(decay.max()))
    else:
        if not resolution_hz > 0:
            raise ValueError(f'resolution_hz must be positive, got {resolution_hz}')
        segment = welch_segment(fs, base.shape[0], resolution_hz)
    projection = modal_projection(model)
    per_dof = h1_estimate(base, payload, fs, segment)
    per_mode = h1_estimate(projection.base_modal(base), projection.payload_modal(payload),
                           fs, segment)
    f = per_mode.frequencies_hz
    resolution = float(f[1])
    if per_mode.averages < MIN_AVERAGES:
        warnings.append(f'{per_mode.averages} Welch averages (fewer than {MIN_AVERAGES}): '
                        'the random error is large; record a longer session')
    random_error = per_mode.random_error
    modes = []
    for i in range(6):
        h, coh = per_mode.response[:, i], per_mode.coherence[:, i]
        good = (coh >= min_coherence) & (f >= band_hz[0]) & (f <= band_hz[1])
        try:
            lf = None if loop_filter is None else loop_filter(f[good])
            fit = identify_mode(f[good], h[good], float(model.omega[i]), model.c_over_k,
                                lf, band_hz)
            values = (fit.eta, fit.corner_hz, fit.damping_ratio, fit.residual)
        except ValueError:
            values = (float('nan'),) * 4
        in_band = (f >= band_hz[0]) & (f <= band_hz[1])
        mag = np.abs(h)
        valid = (f > 0) & np.isfinite(mag)
        peak = int(np.argmax(np.where(valid, mag, -np.inf)))
        keys = [f'{t:g}' for t in table_hz]
        coherence_at = {k: float(np.interp(t, f, coh)) for k, t in zip(keys, table_hz)}
        bias = float(peak_bias(resolution, decay[i]))
        modes.append(ModeResult(
            mode=i + 1, natural_frequency_hz=float(model.natural_frequencies_hz[i]),
            eta=float(values[0]), corner_hz=float(values[1]), damping_ratio=float(values[2]),
            fit_residual=float(values[3]), band_hz=tuple(float(b) for b in band_hz),
            mean_coherence=float(np.mean(coh[in_band])) if in_band.any() else float('nan'),
            abs_t={k: _at(f, h, t) for k, t in zip(keys, table_hz)},
            peak_abs_t=float(mag[peak]), peak_frequency_hz=float(f[peak]),
            abs_t_coherence=coherence_at,
            abs_t_random_error={k: float(np.interp(t, f, random_error[:, i]))
                                for k, t in zip(keys, table_hz)},
            abs_t_valid={k: bool(coherence_at[k] >= min_coherence) for k in keys},
            decay_time_s=float(decay[i]), peak_bias=bias))
        low = [k for k in keys if coherence_at[k] < min_coherence]
        if low:
            warnings.append(f'mode {i + 1}: coherence below {min_coherence:g} at '
                            f'{", ".join(low)} Hz: |T| there is not trustworthy (flagged)')
        if per_mode_decay and bias > PEAK_BIAS_TOLERANCE:
            segment_s = segment_for_peak_bias_s(decay[i])
            warnings.append(
                f'mode {i + 1} ({model.natural_frequencies_hz[i]:.2f} Hz, decay '
                f'{decay[i]:.3g} s): its half-power bandwidth is '
                f'{1 / (math.pi * decay[i]):.3g} Hz and the resolution {resolution:.3g} Hz '
                f'{_smoothing(bias, "its peak")}; for 1 % use '
                f'segments of {segment_s:.3g} s (--resolution-hz {1 / segment_s:.2g}) and a '
                f'session of at least {needed + 4.5 * segment_s:.3g} s. Off resonance the '
                'estimate is unaffected')
    loop_bias = float(peak_bias(resolution, decay.max()))
    if not per_mode_decay and loop_bias > PEAK_BIAS_TOLERANCE:
        segment_s = segment_for_peak_bias_s(decay.max())
        warnings.append(
            f'the loop\'s slowest pole (decay {decay.max():.3g} s, bandwidth '
            f'{1 / (math.pi * decay.max()):.3g} Hz) is narrower than the resolution '
            f'{resolution:.3g} Hz, which {_smoothing(loop_bias, "a feature that narrow")}; for 1 % '
            f'use segments of {segment_s:.3g} s '
            f'(--resolution-hz {1 / segment_s:.2g}) and a session of at least '
            f'{needed + 4.5 * segment_s:.3g} s')
    rms = np.sqrt(np.mean((payload_accel - payload_accel.mean(axis=0)) ** 2, axis=0))
    return SessionAnalysis(label=label, sample_rate_hz=fs, duration_s=count / fs,
                           samples=count, per_dof=per_dof, per_mode=per_mode, modes=modes,
                           time_s=np.arange(count) / fs, payload_accel=payload_accel,
                           payload_rms=[float(v) for v in rms],
                           transient_s=first / fs, min_coherence=float(min_coherence),
                           warnings=warnings)


def compare_sessions(closed: SessionAnalysis, open_loop: SessionAnalysis) -> dict:
    """Closed against open loop, per mode: peak |T| (dB) of each, the closed/open ratio at
    the open loop's resonance (dB), and the payload rms ratio per DOF."""
    modes = []
    for c, o in zip(closed.modes, open_loop.modes):
        fc = closed.per_mode.frequencies_hz
        hc = closed.per_mode.response[:, c.mode - 1]
        at_resonance = _at(fc, hc, o.peak_frequency_hz)
        modes.append({'mode': c.mode,
                      'open_peak_db': 20 * math.log10(o.peak_abs_t),
                      'open_peak_hz': o.peak_frequency_hz,
                      'closed_peak_db': 20 * math.log10(c.peak_abs_t),
                      'closed_at_open_peak_db': 20 * math.log10(at_resonance),
                      'reduction_at_open_peak_db':
                          20 * math.log10(o.peak_abs_t / at_resonance)})
    rms_ratio = {name: (c / o if o > 0 else float('nan'))
                 for name, c, o in zip(DOF_NAMES, closed.payload_rms, open_loop.payload_rms)}
    return {'closed': closed.label, 'open': open_loop.label, 'modes': modes,
            'payload_rms_ratio': rms_ratio}
