"""Frequency-response estimates of lightly damped modes, offline over the core simulator.

The same analysis functions the demo (iso_plant_sim/demo_report.py, with the demo's own
settle rule) and iso_analyze (iso_bags.analysis) use, fed by the core's lifted simulation of
the sampled loop at 10 kHz, against the loop's exact sampled response
(core.frequency.sampled_transmissibility). Two rigs: the default one (modes 42-115 Hz, open-
loop decay 0.87 s) and config/asymmetric_rig.yaml (27-107 Hz, damping 0.002-0.008, decay
2.9 s), whose ring-down made a 2 s settle read mode 1's |T| at 1 Hz 30 % off.
"""
import numpy as np
import pytest
import scipy.signal

from iso_controller.core.excitation import BaseExcitation
from iso_controller.core.frequency import modal_excitation, sampled_transmissibility
from iso_controller.core.frf_plan import (loop_decay_time_s, magnitude_random_error,
                                          modal_decay_times_s, peak_bias,
                                          segment_for_peak_bias_s, settle_for_loop,
                                          settle_time_s)
from iso_controller.core.identify import modal_sweep
from iso_controller.core.mechanism import mechanism_model
from iso_controller.core.plant import DiscretePlant
from iso_controller.core.rig import default_rig, load_rig
from iso_controller.core.settings import ControllerSettings, build_controller
from iso_controller.core.simulate import simulate

from conftest import REPO_ROOT
from iso_bags.analysis import analyse_session
from iso_plant_sim import demo_report

FS = 10000.0
PERIOD_S = 1.0          # the demo's sweep period: 1 Hz harmonics
ISOLATION_BAND_HZ = (1.0, 10.0)


@pytest.fixture(scope='module', params=['default', 'asymmetric'])
def model(request):
    rig = default_rig() if request.param == 'default' else \
        load_rig(REPO_ROOT / 'config' / 'asymmetric_rig.yaml')
    return mechanism_model(rig)


@pytest.fixture(scope='module')
def asymmetric():
    return mechanism_model(load_rig(REPO_ROOT / 'config' / 'asymmetric_rig.yaml'))


def _controller(model, mode):
    return None if mode == 'off' else build_controller(
        model, ControllerSettings(mode=mode, sample_rate_hz=FS))


def _demo_run(model, mode, settle_s=None):
    """A demo run over the core simulator: settle (the demo's rule unless given), then the
    period before the window and the window, analysed as the demo analyses its bags."""
    settings = ControllerSettings(mode=mode, sample_rate_hz=FS)
    rule_settle, decay = settle_for_loop(model, settings, min_settle_s=PERIOD_S)
    settle = rule_settle if settle_s is None else settle_s
    period = int(round(PERIOD_S * FS))
    total = int(round(settle * FS)) + period
    base = BaseExcitation(modal_sweep(model, PERIOD_S), FS).samples(0, total)
    result = simulate(DiscretePlant(model, FS), _controller(model, mode), base)
    window, before = slice(total - period, total), slice(total - 2 * period, total - period)
    record = demo_report.RunRecord(
        mode, settings, FS, period, result.base_accel[window], result.payload_accel[window],
        result.command[window], settle_s=settle, decay_time_s=decay,
        base_before=result.base_accel[before], payload_before=result.payload_accel[before])
    return demo_report.analyse_run(model, record)


def _isolation_band_error(model, mode, f, estimate):
    """max over 1-10 Hz of | |T_est| / |T_exact| - 1 |, per mode (6,)."""
    band = (f >= ISOLATION_BAND_HZ[0]) & (f <= ISOLATION_BAND_HZ[1])
    exact = sampled_transmissibility(DiscretePlant(model, FS), _controller(model, mode),
                                     f[band])
    exact = np.stack([exact[:, i, i] for i in range(6)], axis=1)
    return np.max(np.abs(np.abs(estimate[band]) / np.abs(exact) - 1.0), axis=0)


def test_decay_times_follow_the_modes(asymmetric):
    decay = modal_decay_times_s(asymmetric)
    zeta = asymmetric.c_over_k * asymmetric.omega / 2
    np.testing.assert_allclose(decay, 1.0 / (zeta * asymmetric.omega))
    assert 0.0019 < zeta[0] < 0.0021 and 2.8 < decay[0] < 3.0
    # the sampled open loop's slowest pole is mode 1's ring-down
    assert loop_decay_time_s(DiscretePlant(asymmetric, FS), None) == \
        pytest.approx(decay.max(), rel=1e-3)
    assert settle_time_s(decay.max()) == pytest.approx(decay.max() * np.log(500.0))
    # the window that resolves a peak to 1 %, and the bias of a coarser one
    assert peak_bias(1.0 / segment_for_peak_bias_s(decay[0]), decay[0]) == pytest.approx(0.01)
    assert peak_bias(0.5, decay[0]) > 0.5


def test_random_error_from_coherence():
    error = magnitude_random_error([1.0, 0.99, 0.0], 50)
    assert error[0] == 0.0 and np.isinf(error[2])
    assert error[1] == pytest.approx(np.sqrt(0.01) / (np.sqrt(0.99) * 10.0))


def test_open_loop_modal_transmissibility_within_1_percent(model):
    """The demo's open loop, settled by its rule: |T| at 1-10 Hz within 1 % of the exact
    sampled response on both rigs, the steady-state check agreeing, no warning."""
    run = _demo_run(model, 'off')
    error = _isolation_band_error(model, 'off', run.frequencies_hz, run.modal)
    assert np.all(error < 0.01), error
    assert np.all(demo_report.isolation_band_settling_error(run) < 0.01)
    assert demo_report.warnings([run]) == []
    np.testing.assert_allclose(run.eta, 1.0, atol=0.01)   # open loop: eta = 1


def test_a_short_settle_is_flagged_and_its_error_bounded(asymmetric):
    """The 2 s settle the demo had: mode 1 reads far off at 1 Hz, the check sees it, and its
    bound on the transient covers the actual error."""
    run = _demo_run(asymmetric, 'off', settle_s=2.0)
    error = _isolation_band_error(asymmetric, 'off', run.frequencies_hz, run.modal)
    assert error[0] > 0.1
    bound = demo_report.isolation_band_settling_error(run)
    assert np.all(bound >= 0.5 * error), (bound, error)
    text = ' '.join(demo_report.warnings([run]))
    assert 'not in steady state' in text and '--settle-s' in text


@pytest.mark.parametrize('mode', ['isotropic', 'decentralized'])
def test_closed_loop_estimates_hold_too(model, mode):
    """The closed loops settle by the same rule (the isotropic loop's 0.3 Hz high-pass pole
    rings for 0.52 s: 1 s of settle read |T| 1.7 % off); both within 1 % at 1-10 Hz."""
    run = _demo_run(model, mode)
    error = _isolation_band_error(model, mode, run.frequencies_hz, run.modal)
    assert np.all(error < 0.01), error
    assert demo_report.warnings([run]) == []
    if mode == 'isotropic':
        np.testing.assert_allclose(run.eta, 0.5, rtol=0.02)
        np.testing.assert_allclose(run.corner_hz, 5.0, rtol=0.02)


def test_welch_estimate_of_a_random_session(asymmetric, tmp_path):
    """iso_analyze's estimator on 40 s of random base motion, open loop: the start-up
    ring-down is left out, |T| holds to 1 % at 1-10 Hz with its coherence and random error
    reported, and the warning says the 0.5 Hz resolution cannot resolve mode 1's peak."""
    rng = np.random.default_rng(11)
    count = int(40 * FS)
    b, a = scipy.signal.butter(2, 300.0, fs=FS)
    modal_base = scipy.signal.lfilter(b, a, rng.standard_normal((count, 6)), axis=0)
    result = simulate(DiscretePlant(asymmetric, FS), None,
                      modal_base @ modal_excitation(asymmetric).T)
    analysis = analyse_session(result.base_accel, result.payload_accel, FS, asymmetric,
                               band_hz=(2.0, 250.0))
    assert analysis.transient_s == pytest.approx(settle_time_s(modal_decay_times_s(
        asymmetric).max()), abs=1e-3)
    fr = analysis.per_mode
    error = _isolation_band_error(asymmetric, 'off', fr.frequencies_hz, fr.response)
    assert np.all(error < 0.01), error
    for mode in analysis.modes:
        assert all(mode.abs_t_valid[k] for k in ('1', '5', '10'))
        assert mode.abs_t_coherence['1'] > 0.99 and mode.abs_t_random_error['1'] < 0.01
        assert mode.abs_t['1'] == pytest.approx(1.0, abs=0.01)
    warnings = ' '.join(analysis.warnings)
    assert 'mode 1 (27.05 Hz' in warnings and 'does not resolve its peak' in warnings


def test_welch_warns_when_the_session_is_too_short(asymmetric):
    rng = np.random.default_rng(2)
    count = int(8 * FS)
    base = rng.standard_normal((count, 6)) @ modal_excitation(asymmetric).T
    result = simulate(DiscretePlant(asymmetric, FS), None, base)
    analysis = analyse_session(result.base_accel, result.payload_accel, FS, asymmetric)
    assert analysis.transient_s == pytest.approx(4.0)     # half the session, not 18 s
    assert any('too short for the loop' in w for w in analysis.warnings)


def test_low_coherence_bins_are_flagged(asymmetric):
    """Sensor noise on the payload: the 50 Hz bin's coherence drops below the gate and is
    flagged, and the fit leaves it out."""
    rng = np.random.default_rng(4)
    count = int(30 * FS)
    b, a = scipy.signal.butter(2, 20.0, fs=FS)   # little base motion above 20 Hz
    base = scipy.signal.lfilter(b, a, rng.standard_normal((count, 6)), axis=0) \
        @ modal_excitation(asymmetric).T
    result = simulate(DiscretePlant(asymmetric, FS), None, base)
    noisy = result.payload_accel + 0.05 * np.std(result.payload_accel, axis=0) \
        * rng.standard_normal(result.payload_accel.shape)
    analysis = analyse_session(result.base_accel, noisy, FS, asymmetric, decay_time_s=0.5)
    flagged = [m for m in analysis.modes if not m.abs_t_valid['50']]
    assert flagged and all(m.abs_t_coherence['50'] < 0.8 for m in flagged)
    assert all(m.abs_t_valid['1'] for m in analysis.modes)
    assert any('coherence below 0.8 at 50 Hz' in w for w in analysis.warnings)


def test_bad_decay_time_is_refused(asymmetric):
    rng = np.random.default_rng(0)
    data = rng.standard_normal((4096, 6))
    with pytest.raises(ValueError, match='decay_time_s must be positive'):
        analyse_session(data, data, FS, asymmetric, decay_time_s=0.0)
