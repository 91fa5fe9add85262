"""How long to wait, how long to record and how far to trust a frequency-response estimate
when the modes are lightly damped (pure numpy; no ROS).

A mode with natural frequency omega_i and damping ratio zeta_i rings down as
exp(-t / tau_i) with the decay time tau_i = 1 / (zeta_i omega_i). In open loop the rig's
damping c J^T J is proportional to its stiffness k J^T J (eq. 4), so zeta_i = (c/k) omega_i / 2
and tau_i = 2 / ((c/k) omega_i^2): the lowest mode rings longest (0.87 s on the default rig,
2.9 s on config/asymmetric_rig.yaml). Three rules follow from tau, docs/bags.md says why:

* transient: a run that starts from rest is not yet in steady state; what is left of the
  start-up ring-down after t is ~exp(-t / tau) of the response, so the first
  ``settle_time_s(tau)`` = tau ln(1 / TRANSIENT_TOLERANCE) are dropped before estimating;
* resolution at a resonance: a Welch estimate smooths the spectrum over the window's
  bandwidth B_e (Hann: 1.5 / T_segment), which flattens a peak of half-power bandwidth
  B_r = 2 zeta f_n = 1 / (pi tau) by about (B_e / B_r)^2 / 3 (``peak_bias``); off resonance
  (the isolation band, 1-10 Hz) the Hann window's side lobes make the bias negligible even
  for short segments;
* random error: with coherence gamma^2 and n averages, |H1| has a normalised random error
  sqrt(1 - gamma^2) / (|gamma| sqrt(2 n)) (``magnitude_random_error``).
"""

from __future__ import annotations

import math

import numpy as np

from .plant import DiscretePlant
from .settings import build_controller
from .simulate import ClosedLoop

__all__ = ['TRANSIENT_TOLERANCE', 'PEAK_BIAS_TOLERANCE', 'HANN_NOISE_BANDWIDTH_BINS',
           'modal_decay_times_s', 'loop_decay_time_s', 'settle_time_s', 'settle_for_loop',
           'half_power_bandwidth_hz', 'peak_bias', 'segment_for_peak_bias_s',
           'magnitude_random_error']

#: What may be left of the start-up ring-down when estimation starts, relative to the
#: response: 0.2 %, so that an estimate asked to hold to 1 % keeps most of its budget.
TRANSIENT_TOLERANCE = 2e-3
#: The bias at a resonance peak that a window chosen from the modes' decay aims for.
PEAK_BIAS_TOLERANCE = 0.01
#: The Hann window's equivalent noise bandwidth, in frequency bins (1 / T_segment each).
HANN_NOISE_BANDWIDTH_BINS = 1.5
#: Eigenvalues this close to the unit circle are the loop's marginal poles, which base
#: motion cannot excite (docs/control_law.md, on the high-pass): no session settles them.
_MARGINAL = 1e-6


def modal_decay_times_s(model) -> np.ndarray:
    """Open-loop decay time 1 / (zeta_i omega_i) of each mode, s (6,), in mode order.

    zeta_i = (c/k) omega_i / 2 for the rig's stiffness-proportional damping (eqs. 1, 4)."""
    return 2.0 / (model.c_over_k * np.asarray(model.omega, dtype=float) ** 2)


def loop_decay_time_s(plant, controller, plant_delay_samples: int = 0) -> float:
    """Decay time of the slowest excitable pole of the sampled loop, s.

    Args:
        plant: the DiscretePlant (its model and sample period).
        controller: the DiscreteController, or None for the open loop.
    The loop's poles z_k (core.simulate.ClosedLoop) decay as |z_k|^n, so
    tau = -dt / ln |z_k|; poles within 1e-6 of the unit circle are the marginal ones, which
    base motion does not excite, and are left out."""
    magnitudes = np.abs(ClosedLoop(plant, controller, plant_delay_samples).eigenvalues())
    decaying = magnitudes[(magnitudes > 0.0) & (magnitudes < 1.0 - _MARGINAL)]
    if decaying.size == 0:
        return 0.0
    return float(-plant.dt / math.log(decaying.max()))


def settle_time_s(decay_time_s: float, tolerance: float = TRANSIENT_TOLERANCE) -> float:
    """Time until the start-up ring-down has decayed to `tolerance`: tau ln(1 / tolerance)."""
    if not 0.0 < tolerance < 1.0:
        raise ValueError(f'tolerance must be in (0, 1), got {tolerance}')
    return float(decay_time_s) * math.log(1.0 / tolerance)


def settle_for_loop(model, settings, min_settle_s: float = 0.0):
    """(settle time s, decay time s) of a run of the loop `settings` make on `model`.

    The decay time is the sampled loop's slowest (loop_decay_time_s, at
    settings.sample_rate_hz; mode 'off': the open loop), the settle time settle_time_s of
    it, at least min_settle_s (the demo: one sweep period, for its steady-state check)."""
    controller = None if settings.mode == 'off' else build_controller(model, settings)
    decay = loop_decay_time_s(DiscretePlant(model, settings.sample_rate_hz), controller)
    return max(float(min_settle_s), settle_time_s(decay)), decay


def half_power_bandwidth_hz(decay_time_s) -> np.ndarray:
    """Half-power bandwidth 2 zeta f_n = 1 / (pi tau) of a resonance, Hz."""
    return 1.0 / (math.pi * np.asarray(decay_time_s, dtype=float))


def peak_bias(resolution_hz: float, decay_time_s) -> np.ndarray:
    """Approximate relative bias (low) of a Hann-window Welch estimate at a resonance peak:
    (B_e / B_r)^2 / 3 with B_e = 1.5 resolution and B_r = 1 / (pi tau)."""
    ratio = HANN_NOISE_BANDWIDTH_BINS * resolution_hz / half_power_bandwidth_hz(decay_time_s)
    return ratio ** 2 / 3.0


def segment_for_peak_bias_s(decay_time_s: float,
                            tolerance: float = PEAK_BIAS_TOLERANCE) -> float:
    """Welch segment length, s, whose peak bias (``peak_bias``) is `tolerance`:
    T = 1.5 pi tau / sqrt(3 tolerance) (27 tau for 1 %)."""
    return HANN_NOISE_BANDWIDTH_BINS * math.pi * float(decay_time_s) / math.sqrt(3 * tolerance)


def magnitude_random_error(coherence, averages: int) -> np.ndarray:
    """Normalised random error of |H1|, sqrt(1 - gamma^2) / (|gamma| sqrt(2 n)), per bin.

    n is the number of Welch segments; with 50 % overlap they are not quite independent,
    so this slightly understates the error. inf where the coherence is 0."""
    gamma2 = np.clip(np.asarray(coherence, dtype=float), 0.0, 1.0)
    with np.errstate(divide='ignore', invalid='ignore'):
        error = np.sqrt(1.0 - gamma2) / (np.sqrt(gamma2) * math.sqrt(2.0 * max(1, averages)))
    return np.where(gamma2 > 0.0, error, np.inf)
