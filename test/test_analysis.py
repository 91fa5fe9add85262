"""Transmissibility analysis: a known FRF is recovered from a bag, and the modal projection
agrees with the core's exact sampled frequency response.

Known FRF: per mode, eq. 27 (core.design.transmissibility_isotropic) with its own eta,
corner and damping, simulated with scipy.signal from seeded random modal base motion,
mapped to rig-frame base and payload accelerations with the rig's modes, and written as
SensorFrame messages, or as an in-process loop publishes them (every sample in
SensorFrameBatch messages, every 100th on sensor_frame).
"""
import json
import subprocess

import numpy as np
import pytest
import scipy.signal

from iso_controller.core.design import transmissibility_isotropic
from iso_controller.core.frequency import modal_excitation, sampled_transmissibility
from iso_controller.core.frf_plan import loop_decay_time_s, modal_decay_times_s, settle_time_s
from iso_controller.core.mechanism import mechanism_model
from iso_controller.core.plant import DiscretePlant
from iso_controller.core.rig import default_rig
from iso_controller.core.settings import ControllerSettings, build_controller
from iso_controller.core.simulate import simulate

from conftest import installed_executable
from iso_bags import write_session
from iso_bags.analysis import analyse_session, h1_estimate

FS = 1000.0
ETA = np.array([0.5, 0.5, 0.4, 0.6, 0.5, 0.5])
CORNER_HZ = np.array([5.0, 4.0, 6.0, 5.0, 7.0, 5.5])
ZETA = np.array([1.0, 0.7, 1.0, 1.2, 0.9, 0.8])


@pytest.fixture(scope='module')
def model():
    return mechanism_model(default_rig())


def _eq27_session(model, seconds=160.0, noise=1e-3, seed=7):
    rng = np.random.default_rng(seed)
    count = int(seconds * FS)
    t = np.arange(count) / FS
    d_modal = rng.standard_normal((count, 6))
    q_modal = np.empty_like(d_modal)
    for i in range(6):
        w = 2 * np.pi * CORNER_HZ[i]
        # eq. 27 as a transfer function; check it against the core's formula first
        num = [ETA[i] * w ** 2 * model.c_over_k, ETA[i] * w ** 2]
        den = [1.0, 2 * ZETA[i] * w, w ** 2]
        s = 2j * np.pi * np.array([1.0, 5.0, 30.0])
        np.testing.assert_allclose(np.polyval(num, s) / np.polyval(den, s),
                                   transmissibility_isotropic(s, model.c_over_k, ETA[i], w,
                                                              ZETA[i]))
        _, q_modal[:, i], _ = scipy.signal.lsim((num, den), d_modal[:, i], t)
    base = d_modal @ modal_excitation(model).T            # T a = Phi d_Phi
    payload = q_modal @ model.Phi.T                       # q_dd = Phi q_Phi
    payload = payload + noise * np.std(payload, axis=0) * rng.standard_normal(payload.shape)
    return base, payload


@pytest.mark.parametrize('batch', [None, 100], ids=['per-sample', 'in-process'])
def test_known_frf_recovered_from_a_bag(tmp_path, model, ros_env, batch):
    base, payload = _eq27_session(model)
    bag = write_session(tmp_path / 'eq27', FS, np.zeros_like(base), base, payload,
                        start_ns=10**18, batch=batch)
    out = tmp_path / 'out'
    proc = subprocess.run([installed_executable('iso_bags', 'iso_analyze'), str(bag),
                           '--out', str(out), '--resolution-hz', '0.25'],
                          env=ros_env, capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    summary = json.loads((out / 'analysis.json').read_text())
    assert summary['sessions'][0]['samples'] == base.shape[0]   # every sample, not every 100th
    modes = summary['sessions'][0]['modes']
    for i, mode in enumerate(modes):
        assert mode['corner_hz'] == pytest.approx(CORNER_HZ[i], rel=0.02), (i, mode)
        assert mode['damping_ratio'] == pytest.approx(ZETA[i], rel=0.02), (i, mode)
        assert mode['eta'] == pytest.approx(ETA[i], rel=0.02), (i, mode)
        assert mode['mean_coherence'] > 0.9
    spread = summary['sessions'][0]['isotropy_spread']['corner_hz']
    assert spread == pytest.approx(np.ptp(CORNER_HZ) / np.mean(CORNER_HZ), rel=0.05)
    for name in ('transmissibility_eq27.png', 'payload_accel_eq27.png'):
        assert (out / name).stat().st_size > 10_000


def test_noise_lowers_coherence_not_the_estimate(model):
    base, payload = _eq27_session(model, seconds=60.0, noise=0.3, seed=3)
    result = analyse_session(base, payload, FS, model, min_coherence=0.5)
    clean = analyse_session(*_eq27_session(model, seconds=60.0, seed=3), FS, model)
    assert all(m.mean_coherence < c.mean_coherence - 0.05
               for m, c in zip(result.modes, clean.modes))


def test_modal_projection_agrees_with_the_exact_sampled_response(model):
    """Simulate the sampled closed loop at 10 kHz, analyse it, compare with
    sampled_transmissibility (displacements at the sample instants). The accelerometer's
    interval mean also carries the held-force ripple, which grows with frequency: the two
    agree to ~1 % at 2-20 Hz at 10 kHz (at 40 Hz the 115 Hz modes differ by ~6 %)."""
    settings = ControllerSettings(sample_rate_hz=10000.0)
    rng = np.random.default_rng(5)
    count = 300_000
    # random base motion mostly at low frequency, all six axes
    b, a = scipy.signal.butter(2, 60.0, fs=settings.sample_rate_hz)
    base = scipy.signal.lfilter(b, a, rng.standard_normal((count, 6)), axis=0)
    plant = DiscretePlant(model, settings.sample_rate_hz)
    result = simulate(plant, build_controller(model, settings), base)
    analysis = analyse_session(result.base_accel, result.payload_accel,
                               settings.sample_rate_hz, model)
    f = analysis.per_mode.frequencies_hz
    pick = (f >= 2.0) & (f <= 20.0)
    exact = sampled_transmissibility(DiscretePlant(model, settings.sample_rate_hz),
                                     build_controller(model, settings), f[pick])
    estimate = analysis.per_mode.response[pick]
    for i in range(6):
        ratio = estimate[:, i] / exact[:, i, i]
        assert np.median(np.abs(ratio - 1)) < 0.015, (i, ratio)
        assert np.max(np.abs(ratio - 1)) < 0.06, (i, ratio)


def test_open_and_closed_loop_compared(tmp_path, model, ros_env):
    settings = ControllerSettings(sample_rate_hz=10000.0, corner_frequency_hz=6.0)
    rng = np.random.default_rng(9)
    count = 120_000
    b, a = scipy.signal.butter(2, 300.0, fs=settings.sample_rate_hz)
    base = scipy.signal.lfilter(b, a, rng.standard_normal((count, 6)), axis=0)
    bags = {}
    for label, controller in (('closed', build_controller(model, settings)), ('open', None)):
        r = simulate(DiscretePlant(model, settings.sample_rate_hz), controller, base)
        bags[label] = write_session(tmp_path / label, settings.sample_rate_hz, r.sensor_force,
                                    r.base_accel, r.payload_accel)
    out = tmp_path / 'out'
    proc = subprocess.run([installed_executable('iso_bags', 'iso_analyze'),
                           str(bags['closed']), '--open-loop', str(bags['open']),
                           '--out', str(out), '--set', 'corner_frequency_hz=6'],
                          env=ros_env, capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    summary = json.loads((out / 'analysis.json').read_text())
    open_modes = summary['open_loop']['modes']
    for i, mode in enumerate(open_modes):   # the open loop's corner is the natural frequency
        assert mode['corner_hz'] == pytest.approx(model.natural_frequencies_hz[i], rel=0.03)
    for mode in summary['sessions'][0]['modes']:   # filter removed: the design comes out
        assert mode['corner_hz'] == pytest.approx(6.0, rel=0.05)
        assert mode['eta'] == pytest.approx(0.5, rel=0.05)
    comparison = summary['comparisons'][0]
    assert all(m['reduction_at_open_peak_db'] > 20 for m in comparison['modes'])
    assert 'reduction at the open-loop peaks' in proc.stdout
    # the start-up ring-down left out: the open loop's modes', the closed loop's own
    open_decay = modal_decay_times_s(model).max()
    assert summary['open_loop']['transient_dropped_s'] == pytest.approx(
        settle_time_s(open_decay), abs=1e-3)
    closed_decay = loop_decay_time_s(DiscretePlant(model, settings.sample_rate_hz),
                                     build_controller(model, settings))
    assert summary['sessions'][0]['transient_dropped_s'] == pytest.approx(
        settle_time_s(closed_decay), abs=1e-3)
    # 12 s cannot resolve the open loop's 42 Hz peaks (half-power bandwidth 0.37 Hz): said
    assert any(w.startswith('mode 1 (42.08 Hz') for w in summary['open_loop']['warnings'])
    assert 'warning: mode 1 (42.08 Hz' in proc.stdout
    for mode in summary['sessions'][0]['modes']:   # each |T| with its coherence and error
        assert mode['abs_t_valid']['1'] and mode['abs_t_coherence']['1'] >= 0.8
        assert 0 < mode['abs_t_random_error']['1'] < 0.2    # 12 s: ~10 averages


def test_bad_estimation_options_are_refused(tmp_path, ros_env):
    for option in (['--decay-s', '-1'], ['--resolution-hz', '0'], ['--transient-s', '-2']):
        proc = subprocess.run([installed_executable('iso_bags', 'iso_analyze'),
                               str(tmp_path / 'no_bag')] + option, env=ros_env,
                              capture_output=True, text=True, timeout=60)
        assert proc.returncode == 2 and option[0] in proc.stderr, proc.stderr


def test_h1_is_exact_for_a_pure_gain():
    rng = np.random.default_rng(1)
    x = rng.standard_normal((8192, 2))
    fr = h1_estimate(x, x * [2.0, -0.5], 100.0, 256)
    np.testing.assert_allclose(fr.response[1:], np.broadcast_to([2.0, -0.5], fr.response[1:].shape))
    np.testing.assert_allclose(fr.coherence[1:], 1.0)
