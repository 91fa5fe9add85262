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
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import scipy.signal

# ModalProjection and modal_projection are the core's, named here for the analysis' users
from iso_controller.core.identify import (ModalProjection, identify_mode, isotropy_spread,
                                          modal_projection)
from iso_controller.core.mechanism import MechanismModel

__all__ = ['ModalProjection', 'FrequencyResponse', 'ModeResult', 'SessionAnalysis',
           'modal_projection', 'h1_estimate', 'welch_segment', 'analyse_session',
           'compare_sessions', 'DOF_NAMES', 'CLOSED_LOOP_BAND_HZ', 'OPEN_LOOP_BAND_HZ']

DOF_NAMES = ('x', 'y', 'z', 'rx', 'ry', 'rz')
#: Default fit bands, Hz. Closed loop: up to 30 Hz, because the payload accelerometer (an
#: interval mean) also carries the ripple of the held actuator force, which grows with
#: frequency and with the mode's stiffness (at 10 kHz, against the exact sampled response at
#: the sample instants: ~1 % to 20 Hz, ~6 % at 40 Hz for the 115 Hz modes), and that biases
#: eta when the band reaches 50 Hz. Open loop: its resonances (42-115 Hz on the default rig)
#: need a wider band.
CLOSED_LOOP_BAND_HZ = (2.0, 30.0)
OPEN_LOOP_BAND_HZ = (2.0, 250.0)


@dataclasses.dataclass
class FrequencyResponse:
    """H1 estimates of several channels: frequencies_hz (F,), response (F, C) complex,
    coherence (F, C) in [0, 1], averages (number of Welch segments)."""

    frequencies_hz: np.ndarray
    response: np.ndarray
    coherence: np.ndarray
    averages: int


def welch_segment(sample_rate_hz: float, samples: int, resolution_hz: float = 0.5) -> int:
    """Welch segment length: a power of two near fs / resolution, at most samples / 4."""
    target = max(16.0, sample_rate_hz / resolution_hz)
    length = 2 ** int(round(math.log2(target)))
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

    def isotropy(self) -> dict:
        """Spread across the modes, (max - min) / mean, of eta, corner and damping."""
        return {key: isotropy_spread([getattr(m, key) for m in self.modes])
                for key in ('eta', 'corner_hz', 'damping_ratio')}

    def summary(self) -> dict:
        return {'label': self.label, 'sample_rate_hz': self.sample_rate_hz,
                'duration_s': self.duration_s, 'samples': self.samples,
                'welch_averages': self.per_mode.averages,
                'resolution_hz': float(self.per_mode.frequencies_hz[1]),
                'modes': [m.as_dict() for m in self.modes],
                'isotropy_spread': self.isotropy(),
                'payload_accel_rms': dict(zip(DOF_NAMES, self.payload_rms))}


def _at(f, h, f0):
    return float(abs(np.interp(f0, f, h.real) + 1j * np.interp(f0, f, h.imag)))


def analyse_session(base_accel, payload_accel, sample_rate_hz: float, model: MechanismModel,
                    label: str = 'session', band_hz=CLOSED_LOOP_BAND_HZ,
                    resolution_hz: float = 0.5, min_coherence: float = 0.8,
                    table_hz=(1.0, 5.0, 10.0, 50.0), loop_filter=None) -> SessionAnalysis:
    """Transmissibility per DOF and per mode, and the eq.-27 fit per mode.

    Args:
        base_accel, payload_accel: (N, 6) rig-frame accelerations [m/s^2 x3, rad/s^2 x3],
            base at the rig-frame origin, payload at its centre of mass, one row per sample.
        sample_rate_hz: the sample rate, Hz.
        model: the rig's mechanism model (defines the modes).
        band_hz: fit band, Hz; only frequencies with coherence >= min_coherence are used.
        resolution_hz: target Welch resolution, Hz.
        loop_filter: callable f_hz -> L(j 2 pi f) of the controller's band-limiting filter,
            or None (the identified values are then the effective ones).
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
    segment = welch_segment(sample_rate_hz, count, resolution_hz)
    projection = modal_projection(model)
    per_dof = h1_estimate(base_accel, payload_accel, sample_rate_hz, segment)
    per_mode = h1_estimate(projection.base_modal(base_accel),
                           projection.payload_modal(payload_accel), sample_rate_hz, segment)
    f = per_mode.frequencies_hz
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
        modes.append(ModeResult(
            mode=i + 1, natural_frequency_hz=float(model.natural_frequencies_hz[i]),
            eta=float(values[0]), corner_hz=float(values[1]), damping_ratio=float(values[2]),
            fit_residual=float(values[3]), band_hz=tuple(float(b) for b in band_hz),
            mean_coherence=float(np.mean(coh[in_band])) if in_band.any() else float('nan'),
            abs_t={f'{t:g}': _at(f, h, t) for t in table_hz},
            peak_abs_t=float(mag[peak]), peak_frequency_hz=float(f[peak])))
    rms = np.sqrt(np.mean((payload_accel - payload_accel.mean(axis=0)) ** 2, axis=0))
    return SessionAnalysis(label=label, sample_rate_hz=float(sample_rate_hz),
                           duration_s=count / float(sample_rate_hz), samples=count,
                           per_dof=per_dof, per_mode=per_mode, modes=modes,
                           time_s=np.arange(count) / float(sample_rate_hz),
                           payload_accel=payload_accel, payload_rms=[float(v) for v in rms])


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
