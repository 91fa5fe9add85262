"""Running per-mode estimates of the isolation from a sliding window (pure: numpy, no ROS).

The estimator is iso_analyze's (iso_bags.analysis): the modal base and payload
accelerations (the design's modal coordinates), H1 = S_xy / S_xx per mode with Welch
averaging (Hann window, 50 % overlap), and the eq.-27 fit of core.identify.identify_mode over
the band where the coherence reaches min_coherence, with the loop's filter L(s) divided out
so the design's values come out. What the monitor adds:

* each figure's standard deviation: every H1 bin has a normalised random error that follows
  from its coherence and the number of averages (core.frf_plan.magnitude_random_error); the
  fit is repeated on responses perturbed by that error (relative, in magnitude and phase,
  independent from bin to bin) and the spread of the fits is the figure's std;
* the transmissibility of each mode on a fixed log-spaced grid, for plotting;
* the comparison with the design, and which modes left a band around it.
"""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np

from iso_bags.analysis import CLOSED_LOOP_BAND_HZ, OPEN_LOOP_BAND_HZ, h1_estimate, welch_segment
from iso_controller.core.control_law import FilterSpec, filter_response
from iso_controller.core.design import transmissibility_isotropic
from iso_controller.core.frf_plan import magnitude_random_error
from iso_controller.core.identify import identify_mode, modal_projection

__all__ = ['Design', 'SampleWindow', 'ModeEstimate', 'WindowEstimate', 'estimate_window',
           'grid_db', 'design_db', 'deviations', 'drifted', 'FIGURES']

#: The three figures of eq. 27, as ModeEstimate and Design name them.
FIGURES = ('eta', 'corner_hz', 'damping_ratio')


@dataclasses.dataclass(frozen=True)
class Design:
    """The law the loop runs and its model (what iso_interfaces/ControllerDesign carries)."""

    revision: int
    mode: str                      # isotropic, decentralized, off
    eta: float
    corner_hz: float
    damping_ratio: float
    sample_rate_hz: float
    force_limit_n: float           # 0: none
    filters: FilterSpec
    natural_frequencies_hz: np.ndarray   # (6,)
    c_over_k: float                # s
    base_to_modal: np.ndarray      # (6, 6): d = base_to_modal a_base
    payload_to_modal: np.ndarray   # (6, 6): q = payload_to_modal q_dd

    @classmethod
    def of(cls, model, settings, revision: int = 0) -> 'Design':
        """The design of a law built with `settings` on `model` (a MechanismModel), as
        the controller publishes it: for offline estimates."""
        projection = modal_projection(model)
        return cls(revision, settings.mode, settings.eta, settings.corner_frequency_hz,
                   settings.damping_ratio, settings.sample_rate_hz,
                   float(settings.force_limit_n), settings.filters(),
                   np.asarray(model.natural_frequencies_hz, dtype=float), model.c_over_k,
                   projection.base, projection.payload)

    @property
    def omega(self) -> np.ndarray:
        return 2 * math.pi * np.asarray(self.natural_frequencies_hz, dtype=float)

    @property
    def compares(self) -> bool:
        """Whether eq. 27's figures are a design to hold the loop to (the isotropic law)."""
        return self.mode == 'isotropic'

    def fit_band_hz(self) -> tuple:
        """iso_analyze's default bands: the closed loop's, or the open loop's resonances."""
        return CLOSED_LOOP_BAND_HZ if self.mode != 'off' else OPEN_LOOP_BAND_HZ

    def loop_filter(self, frequencies_hz) -> np.ndarray | None:
        """L(j 2 pi f) to divide out of a closed loop's fit (None with the law off)."""
        if self.mode == 'off':
            return None
        return filter_response(self.filters, 2j * math.pi * np.asarray(frequencies_hz))

    def figures(self) -> dict:
        return {'eta': self.eta, 'corner_hz': self.corner_hz,
                'damping_ratio': self.damping_ratio}


class SampleWindow:
    """The newest samples of the base and payload accelerations, (N, 6) each, in a ring of
    `capacity` samples. The sample index must count up by one: a gap or a step back empties
    the window (a Welch estimate needs consecutive samples), and restart() empties it on
    purpose (a law change); after either, the first `skip` samples are left out (what was in
    flight and the ring-down of the change)."""

    def __init__(self, capacity: int, skip: int = 0):
        if capacity < 64:
            raise ValueError(f'a window needs at least 64 samples, got {capacity}')
        self.capacity = int(capacity)
        self.skip = int(skip)
        self._base = np.zeros((self.capacity, 6))
        self._payload = np.zeros((self.capacity, 6))
        self._head = 0                 # the ring row the next sample goes to
        self.count = 0                 # samples held
        self.next_index = None         # the index the next sample must have
        self._to_skip = self.skip
        self.restarts = 0

    def restart(self) -> None:
        self.count = 0
        self.next_index = None
        self._to_skip = self.skip
        self.restarts += 1

    def add(self, first_index: int, base, payload) -> str | None:
        """Append consecutive samples first_index, first_index + 1, ...; returns why the
        window restarted (a gap, a step back) or None."""
        base = np.asarray(base, dtype=float).reshape(-1, 6)
        payload = np.asarray(payload, dtype=float).reshape(-1, 6)
        note = None
        if self.next_index is not None and first_index != self.next_index:
            note = (f'{first_index - self.next_index} samples missing before sample '
                    f'{first_index}' if first_index > self.next_index else
                    f'the source restarted (sample {first_index} after {self.next_index - 1})')
            self.restart()
        self.next_index = int(first_index) + base.shape[0]
        drop = min(self._to_skip, base.shape[0])
        self._to_skip -= drop
        base, payload = base[drop:][-self.capacity:], payload[drop:][-self.capacity:]
        # written in place, not shifted: a full 10 kHz window is 100 000 rows, and moving it
        # for every 10 ms batch cost 6 % of a core
        rows = (self._head + np.arange(base.shape[0])) % self.capacity
        self._base[rows] = base
        self._payload[rows] = payload
        self._head = (self._head + base.shape[0]) % self.capacity
        self.count = min(self.count + base.shape[0], self.capacity)
        return note

    @property
    def last_index(self) -> int | None:
        return None if self.next_index is None else self.next_index - 1

    @property
    def first_index(self) -> int | None:
        return None if self.next_index is None else self.next_index - self.count

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(base, payload), (count, 6) each, oldest first (copies)."""
        rows = (self._head - self.count + np.arange(self.count)) % self.capacity
        return self._base[rows], self._payload[rows]


@dataclasses.dataclass(frozen=True)
class ModeEstimate:
    """One mode's eq.-27 figures from the window, each with its standard deviation."""

    eta: float
    eta_std: float
    corner_hz: float
    corner_hz_std: float
    damping_ratio: float
    damping_ratio_std: float
    mean_coherence: float          # over the fit band
    fit_residual: float

    def figure(self, name: str) -> tuple[float, float]:
        return getattr(self, name), getattr(self, name + '_std')


@dataclasses.dataclass(frozen=True)
class WindowEstimate:
    """The estimate of one window: per mode, and the H1 responses it came from."""

    modes: tuple                   # six ModeEstimate
    frequencies_hz: np.ndarray     # (F,)
    response: np.ndarray           # (F, 6) complex, q_i / d_i
    coherence: np.ndarray          # (F, 6)
    averages: int
    samples: int

    def values(self, name: str) -> np.ndarray:
        return np.array([getattr(m, name) for m in self.modes])


def _fit(f, h, omega, c_over_k, loop_filter, band):
    try:
        fit = identify_mode(f, h, omega, c_over_k, loop_filter, band)
    except (ValueError, np.linalg.LinAlgError):
        return (math.nan,) * 4
    return fit.eta, fit.corner_hz, fit.damping_ratio, fit.residual


def estimate_window(base_accel, payload_accel, design: Design, band_hz=None,
                    resolution_hz: float = 0.5, min_coherence: float = 0.8,
                    draws: int = 40, seed: int = 0) -> WindowEstimate:
    """Per-mode eta, corner frequency and damping ratio of a window, with their std.

    Args:
        base_accel, payload_accel: (N, 6) rig-frame accelerations, one row per sample
            (base at the rig-frame origin, payload at its centre of mass; SI).
        design: the law that ran and its model (modal coordinates, filter, frequencies).
        band_hz: the fit band, Hz (default: design.fit_band_hz(), iso_analyze's).
        resolution_hz: Welch resolution, Hz (iso_analyze --resolution-hz).
        min_coherence: bins below it are left out of the fit.
        draws: perturbed fits for the standard deviations (0: no std, NaN); 40 give the
            std to about 11 % and cost a tenth of the Welch estimate at 10 kHz.
    """
    base = np.asarray(base_accel, dtype=float) @ design.base_to_modal.T
    payload = np.asarray(payload_accel, dtype=float) @ design.payload_to_modal.T
    if base.shape[0] < 64:
        raise ValueError(f'{base.shape[0]} samples are too few for an estimate')
    band = tuple(band_hz or design.fit_band_hz())
    fs = float(design.sample_rate_hz)
    segment = welch_segment(fs, base.shape[0], resolution_hz)
    h1 = h1_estimate(base, payload, fs, segment)
    f = h1.frequencies_hz
    error = magnitude_random_error(h1.coherence, h1.averages)
    rng = np.random.default_rng(seed)
    omega = design.omega
    modes = []
    for i in range(6):
        coherence = h1.coherence[:, i]
        good = (coherence >= min_coherence) & (f >= band[0]) & (f <= band[1])
        in_band = (f >= band[0]) & (f <= band[1])
        mean_coherence = float(np.mean(coherence[in_band])) if in_band.any() else math.nan
        fg, hg = f[good], h1.response[good, i]
        lf = design.loop_filter(fg)
        values = _fit(fg, hg, omega[i], design.c_over_k, lf, band)
        spread = (math.nan,) * 3
        if draws > 0 and math.isfinite(values[0]):
            eps = np.nan_to_num(error[good, i], nan=1.0)
            samples = np.array([_fit(fg, hg * (1.0 + eps * (rng.standard_normal(fg.size)
                                                           + 1j * rng.standard_normal(fg.size))),
                                     omega[i], design.c_over_k, lf, band)[:3]
                                for _ in range(draws)])
            with warnings.catch_warnings():     # a figure no perturbed fit gave: NaN
                warnings.simplefilter('ignore', RuntimeWarning)
                spread = tuple(float(v) for v in np.nanstd(samples, axis=0))
        modes.append(ModeEstimate(
            eta=float(values[0]), eta_std=spread[0], corner_hz=float(values[1]),
            corner_hz_std=spread[1], damping_ratio=float(values[2]),
            damping_ratio_std=spread[2], mean_coherence=mean_coherence,
            fit_residual=float(values[3])))
    return WindowEstimate(tuple(modes), f, h1.response, h1.coherence, h1.averages,
                          base.shape[0])


def grid_db(estimate: WindowEstimate, grid_hz, min_coherence: float = 0.8) -> np.ndarray:
    """(6, G) |T| of each mode on grid_hz, dB, interpolated between the H1 bins; NaN where
    the coherence there is below min_coherence or the grid is outside the bins."""
    f = estimate.frequencies_hz
    grid = np.asarray(grid_hz, dtype=float)
    out = np.full((6, grid.size), np.nan)
    inside = (grid >= f[1]) & (grid <= f[-1])
    with np.errstate(divide='ignore'):
        magnitude_db = 20 * np.log10(np.abs(estimate.response))
    for i in range(6):
        trusted = np.interp(grid, f, estimate.coherence[:, i]) >= min_coherence
        values = np.interp(grid, f, magnitude_db[:, i])
        out[i] = np.where(inside & trusted & np.isfinite(values), values, np.nan)
    return out


def design_db(design: Design, grid_hz) -> np.ndarray:
    """eq. 27 with the design's eta, corner and damping on grid_hz, dB (no filter)."""
    s = 2j * math.pi * np.asarray(grid_hz, dtype=float)
    t = transmissibility_isotropic(s, design.c_over_k, design.eta,
                                   2 * math.pi * design.corner_hz, design.damping_ratio)
    return 20 * np.log10(np.abs(t))


def deviations(estimate: WindowEstimate, design: Design) -> dict:
    """{figure: (6,) (estimate - design) / design}; NaN when the law is not isotropic."""
    out = {}
    for name, target in design.figures().items():
        values = estimate.values(name)
        out[name] = (values - target) / target if design.compares and target else \
            np.full(6, np.nan)
    return out


def drifted(deviation: dict, band: float) -> np.ndarray:
    """(6,) bool: a mode with a figure further than `band` (relative) from its design (a
    figure that could not be estimated is not counted here)."""
    stacked = np.abs(np.stack([deviation[name] for name in FIGURES]))
    return np.any(np.nan_to_num(stacked, nan=0.0) > band, axis=0)
