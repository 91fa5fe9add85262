"""The monitor's estimator and bookkeeping without ROS (iso_monitor.estimate, .health): on
the offline closed loop it reads the design it ran, it sees a payload that changed untold,
and its window and health counts keep to the sample index."""
from __future__ import annotations

import math

import numpy as np
import pytest

from iso_controller.core.design import transmissibility_isotropic
from iso_controller.core.excitation import BaseExcitation
from iso_controller.core.frequency import sampled_transmissibility
from iso_controller.core.identify import modal_random
from iso_controller.core.mechanism import mechanism_model
from iso_controller.core.plant import DiscretePlant
from iso_controller.core.rig import default_rig
from iso_controller.core.settings import ControllerSettings, start_controller
from iso_controller.core.simulate import simulate
from iso_monitor.estimate import (Design, SampleWindow, design_db, deviations, drifted,
                                  estimate_window, grid_db)
from iso_monitor.health import ACTION_HOLD, ACTION_MISSED, ACTION_RUN, LoopHealth

RATE = 2000.0
SECONDS = 13.0
WINDOW = 10.0


def session(true_model, law_model, settings):
    """(base, payload) of the offline loop: the law built on law_model, the plant
    true_model, a random base motion on all six axes that moves every mode alike."""
    base = BaseExcitation(modal_random(law_model, start_hz=1.0),
                          RATE).samples(0, int(SECONDS * RATE))
    result = simulate(DiscretePlant(true_model, RATE), start_controller(law_model, settings),
                      base)
    keep = slice(-int(WINDOW * RATE), None)
    return base[keep], result.payload_accel[keep]


@pytest.fixture(scope='module')
def nominal():
    model = mechanism_model(default_rig())
    settings = ControllerSettings(sample_rate_hz=RATE, design='discrete')
    return model, settings, session(model, model, settings)


def test_the_estimate_reads_the_design_the_loop_ran(nominal):
    model, settings, (base, payload) = nominal
    design = Design.of(model, settings)
    estimate = estimate_window(base, payload, design, band_hz=(2.0, 20.0))
    assert estimate.averages >= 4 and estimate.frequencies_hz[1] == pytest.approx(0.49, 0.01)
    corner, damping, eta = (estimate.values(n) for n in ('corner_hz', 'damping_ratio', 'eta'))
    print('corner', corner.round(3), 'damping', damping.round(3), 'eta', eta.round(3))
    np.testing.assert_allclose(corner, settings.corner_frequency_hz, rtol=0.02)
    np.testing.assert_allclose(damping, settings.damping_ratio, rtol=0.06)
    # eta reads up to ~10 % low at 2 kHz: the held force's ripple on the payload (docs)
    np.testing.assert_allclose(eta, settings.eta, rtol=0.12)
    for name in ('eta', 'corner_hz', 'damping_ratio'):
        std = estimate.values(name + '_std')
        assert np.all((std > 0) & (std < 0.02 * abs(estimate.values(name)))), (name, std)
    assert not drifted(deviations(estimate, design), 0.15).any()
    # the same window, the same figures: the std comes from a seeded draw
    again = estimate_window(base, payload, design, band_hz=(2.0, 20.0))
    np.testing.assert_array_equal(again.values('eta_std'), estimate.values('eta_std'))


def test_a_payload_changed_untold_leaves_the_band(nominal):
    model, settings, _ = nominal
    rig = model.rig
    heavier = mechanism_model(rig.with_payload(1.5 * rig.mass, rig.center_of_mass,
                                               1.5 * np.asarray(rig.inertia)))
    base, payload = session(heavier, model, settings)
    design = Design.of(model, settings)
    estimate = estimate_window(base, payload, design, band_hz=(2.0, 20.0))
    deviation = deviations(estimate, design)
    print({k: v.round(3) for k, v in deviation.items()})
    assert drifted(deviation, 0.15).all()
    # a law that is not isotropic has no design to hold the modes to
    off = Design.of(model, settings.replace(mode='decentralized'))
    assert not drifted(deviations(estimate, off), 0.15).any()


def test_the_transmissibility_grid_flags_what_the_coherence_does_not_support(nominal):
    model, settings, (base, payload) = nominal
    design = Design.of(model, settings)
    grid = np.geomspace(1.0, 200.0, 40)
    estimate = estimate_window(base, payload, design, draws=0)
    measured = grid_db(estimate, grid, 0.8)
    assert measured.shape == (6, 40)
    # what the sampled loop does, exactly (core.frequency), below 10 Hz: above it the
    # payload's sampled acceleration carries the held force's steps, which read the
    # 115 Hz modes' |T| 3 dB low at 20 Hz at this rate (docs/monitor.md)
    near = (grid > 2.0) & (grid < 10.0)
    exact = sampled_transmissibility(DiscretePlant(model, RATE),
                                     start_controller(model, settings), grid[near])
    exact_db = 20 * np.log10(np.abs(np.diagonal(exact, axis1=1, axis2=2))).T
    error = np.abs(measured[:, near] - exact_db)
    print('largest |measured - exact| at 2-10 Hz', error.max().round(3), 'dB')
    assert np.all(error < 1.0)
    noise = estimate_window(base, np.random.default_rng(1).standard_normal(base.shape),
                            design, draws=0)
    assert np.isnan(grid_db(noise, grid, 0.8)).mean() > 0.9
    assert all(math.isnan(v) or v < 0.5 for v in noise.values('mean_coherence'))
    s = 2j * np.pi * grid
    expected = 20 * np.log10(np.abs(transmissibility_isotropic(
        s, model.c_over_k, settings.eta, 2 * np.pi * settings.corner_frequency_hz,
        settings.damping_ratio)))
    np.testing.assert_allclose(design_db(design, grid), expected)


def test_the_window_keeps_the_newest_consecutive_samples():
    window = SampleWindow(100, skip=10)
    rows = np.arange(60 * 6, dtype=float).reshape(60, 6)
    assert window.add(0, rows, -rows) is None
    assert window.count == 50 and window.first_index == 10 and window.last_index == 59
    assert window.add(60, rows, -rows) is None
    assert window.count == 100 and window.first_index == 20 and window.last_index == 119
    base, payload = window.arrays()
    np.testing.assert_array_equal(base[-60:], rows)
    np.testing.assert_array_equal(payload, -base)
    note = window.add(125, rows, rows)
    assert note == '5 samples missing before sample 125'
    assert window.first_index == 135 and window.count == 50       # restarted, skip again
    assert 'restarted' in window.add(0, rows, rows)
    window.restart()
    window.add(7, rows[:5], rows[:5])
    assert window.count == 0                                       # still skipping
    with pytest.raises(ValueError):
        SampleWindow(10)


def test_the_health_counts_what_the_records_say():
    health = LoopHealth()
    force = np.zeros((10, 6))
    force[3, 2] = 50.0
    force[4, 0] = -20.0
    action = np.full(10, ACTION_RUN)
    action[5], action[6] = ACTION_HOLD, ACTION_MISSED
    within = np.ones(10, bool)
    within[[6, 7]] = False
    latency = np.full(10, 100_000)
    latency[6] = 0
    safe = np.zeros(10, bool)
    safe[9] = True
    health.add(0, force, safe, 50.0, action, within, latency)
    health.add(15, force, safe, 50.0)                 # 5 samples lost between
    counts = health.take()
    assert (counts.samples, counts.missing_samples, counts.late_samples,
            counts.missed_samples, counts.held_samples, counts.safe_state_samples,
            counts.saturated_samples) == (20, 5, 1, 1, 1, 2, 2)
    assert counts.worst_leg_force_n == 50.0
    assert health.take().samples == 0
