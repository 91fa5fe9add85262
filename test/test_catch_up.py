"""DiscreteController.catch_up: N missed samples in one propagation equal N steps of the law
with the held command as what the actuators got; LoopRuntime runs the law over a backlog
with it. Pure Python, no ROS."""
from __future__ import annotations

import numpy as np
import pytest

from iso_controller.core.controller import CATCH_UP_CHUNK
from iso_controller.core.mechanism import mechanism_model
from iso_controller.core.rig import default_rig
from iso_controller.core.settings import ControllerSettings, build_controller

RATE = 10000.0


@pytest.fixture(scope='module')
def model():
    return mechanism_model(default_rig())


def _inputs(rng, count):
    return (rng.normal(0.0, 5.0, (count, 6)), rng.normal(0.0, 5.0, (count, 6)),
            rng.normal(0.0, 0.1, (count, 6)))


def _law_recursion(law, x, r_prev, extrapolation, sensor, applied, base, held):
    """x after the samples, by the law's own definition (DiscreteLaw: x' = a x + B u, u =
    [r_hat; base acceleration where taken; sent command where taken])."""
    b, _ = law.input_matrices()
    for k in range(sensor.shape[0]):
        r = applied[k] - sensor[k]
        r_hat = r + extrapolation * (r - r_prev)
        u = [r_hat] + ([base[k]] if law.uses_base_accel else []) \
            + ([held] if law.uses_sent_command else [])
        x = law.a @ x + b @ np.concatenate(u)
        r_prev = r
    return x


# The discrete design at 1 kHz with one extra sample has predictors: it takes the base
# acceleration and the sent command too (84 states); at 10 kHz it does not (48).
LAWS = {'continuous 10 kHz': ('continuous', RATE, 600.0),
        'discrete 10 kHz': ('discrete', RATE, 600.0),
        'discrete 1 kHz, predictors': ('discrete', 1000.0, 300.0)}


@pytest.mark.parametrize('law', list(LAWS))
@pytest.mark.parametrize('count', [1, 7, CATCH_UP_CHUNK, 3 * CATCH_UP_CHUNK + 5])
def test_catch_up_equals_the_laws_steps_with_the_held_command(model, law, count):
    design, rate, lowpass = LAWS[law]
    settings = ControllerSettings(sample_rate_hz=rate, loop_delay_samples=1, design=design,
                                  lowpass_hz=lowpass)
    controller = build_controller(model, settings)
    if law.endswith('predictors'):
        assert controller.law.uses_base_accel and controller.law.uses_sent_command
    rng = np.random.default_rng(count)
    sensor, applied, base = _inputs(rng, 300)
    for k in range(300):
        command = controller.step(sensor[k], applied[k], base[k])
    before = controller.state()
    history_before = controller.samples
    sensor, applied, base = _inputs(rng, count)
    assert controller.catch_up(sensor, applied, base) == count
    expected = _law_recursion(controller.law, before.law_state, before.r_prev,
                              controller.extrapolation, sensor, applied, base, command)
    after = controller.state()
    scale = np.max(np.abs(expected)) + 1e-300
    assert np.max(np.abs(after.law_state - expected)) / scale < 1e-9
    # the pipeline holds what the actuators kept; the history gained the N rows
    assert np.all(after.commands == command)
    assert controller.samples == history_before + count
    r = applied[-1] - sensor[-1]
    np.testing.assert_array_equal(after.r_prev, r)
    np.testing.assert_allclose(controller.input_history()[-1],
                               r + controller.extrapolation * (r - (applied[-2] - sensor[-2])
                                                               if count > 1 else
                                                               r - before.r_prev))


def test_catch_up_without_a_reported_applied_force_runs_on_the_pipeline(model):
    """applied_force None: the force applied at each missed sample is the pipeline's delayed
    command, then the held one, as step() would take it from the commands actually kept."""
    settings = ControllerSettings(sample_rate_hz=RATE, loop_delay_samples=2)
    controller = build_controller(model, settings)
    rng = np.random.default_rng(5)
    sensor, _, _ = _inputs(rng, 200)
    for k in range(200):
        controller.step(sensor[k])
    pipeline = controller.state().commands          # newest first
    held = pipeline[0]
    before = controller.state()
    sensor, _, _ = _inputs(rng, 10)
    controller.catch_up(sensor)
    applied = np.vstack([pipeline[::-1], np.repeat(held[None], 10, axis=0)])[:10]
    expected = _law_recursion(controller.law, before.law_state, before.r_prev,
                              controller.extrapolation, sensor, applied, None, held)
    np.testing.assert_allclose(controller.state().law_state, expected, rtol=1e-9,
                               atol=1e-12 * np.max(np.abs(expected)))


def test_catch_up_refuses_non_finite_input_and_changes_nothing(model):
    controller = build_controller(model, ControllerSettings(sample_rate_hz=RATE))
    rng = np.random.default_rng(2)
    sensor, applied, base = _inputs(rng, 50)
    for k in range(50):
        controller.step(sensor[k], applied[k], base[k])
    before = controller.state()
    bad = sensor[:5].copy()
    bad[3, 2] = np.nan
    with pytest.raises(ValueError, match='NaN or infinite'):
        controller.catch_up(bad, applied[:5], base[:5])
    after = controller.state()
    np.testing.assert_array_equal(after.law_state, before.law_state)
    assert controller.samples == 50


def test_a_fade_after_a_law_change_decays_over_the_missed_samples(model):
    """A law change's fade and a restart's ramp advance by the samples caught up, as steps
    would advance them: the next command equals that of a controller that stepped."""
    settings = ControllerSettings(sample_rate_hz=RATE)
    rng = np.random.default_rng(9)
    sensor, applied, base = _inputs(rng, 400)
    results = []
    for catch in (False, True):
        controller = build_controller(model, settings)
        controller.restart()
        for k in range(300):
            controller.step(sensor[k], applied[k], base[k])
        controller.swap_law(build_controller(model, ControllerSettings(
            sample_rate_hz=RATE, corner_frequency_hz=7.0)).law)
        if catch:
            controller.catch_up(sensor[300:340], applied[300:340], base[300:340])
        else:
            for k in range(300, 340):
                controller.step(sensor[k], applied[k], base[k])
        results.append(controller.step(sensor[340], applied[340], base[340]))
    stepped, caught = results
    # the continuous design takes no sent command, so the two agree exactly but for rounding
    np.testing.assert_allclose(caught, stepped, rtol=1e-9, atol=1e-9)
