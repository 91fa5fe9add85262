"""The safety policy's pure logic: joining and judging samples, the supervisor, restarting
without a jump, saturation without windup, and a biased force sensor (docs/safety.md).

These run the real core loop (plant and controller) without ROS; the node-level behaviour
over topics is in test_faults_nodes.py.
"""
from __future__ import annotations


import numpy as np
import pytest

from iso_controller.core.excitation import AxisExcitation, BaseExcitation
from iso_controller.core.mechanism import mechanism_model
from iso_controller.core.rig import default_rig
from iso_controller.core.control_law import ControlLaw
from iso_controller.core.settings import (ControllerSettings, UnstableLoop, build_controller,
                                          build_gains, controller_for)
from iso_controller.core.simulate import simulate
from iso_controller.core.plant import DiscretePlant
from iso_controller.sample_join import DUPLICATE, SampleJoiner
from iso_controller.core.supervisor import HOLD, RESUME, RUN, ZERO, Supervisor, SupervisorConfig
from iso_controller.core.simulated_rig import SensorErrors, SimulatedRig

P = 100_000                      # sample period, ns (10 kHz)


@pytest.fixture(scope='module')
def model():
    return mechanism_model(default_rig())


# -- joining ------------------------------------------------------------------------------
def feed(joiner, stamp, values, valid=None, legs=range(6)):
    out = []
    for leg in legs:
        out += joiner.add(stamp, leg, values[leg], True if valid is None else valid[leg])
    return out


def test_joiner_completes_and_answers_resends_once():
    j = SampleJoiner(6, P)
    assert feed(j, 0, np.arange(6.0))[0].complete
    again = feed(j, 0, np.arange(6.0))               # lockstep resend of a sample answered
    assert again == [DUPLICATE]
    assert feed(j, 0, np.arange(6.0)) == [DUPLICATE]  # every resend round answered once
    assert j.counters.duplicates == 12 and j.counters.completed == 1


def test_joiner_marks_invalid_values_and_frames():
    j = SampleJoiner(6, P)
    values = np.array([1, 2, np.nan, 4, 5, 6.0])
    valid = [True, True, True, True, False, True]       # leg 5: wrong frame_id
    sample, = feed(j, 0, values, valid)
    assert not sample.complete
    assert list(sample.valid) == [True, True, False, True, False, True]
    assert np.isnan(sample.values[2]) and np.isnan(sample.values[4])
    assert j.counters.rejected == 2 and j.counters.faulty == 1


def test_joiner_finalises_a_sample_with_a_dead_leg():
    j = SampleJoiner(6, P)
    values = np.ones(6)
    assert feed(j, 0, values, legs=range(5)) == []        # leg 6 never reports
    # free-running: a message two periods newer finalises it
    out = feed(j, 2 * P, values, legs=[0])
    assert len(out) == 1 and not out[0].complete and out[0].stamp_ns == 0
    # lockstep: the same sample sent again finalises it
    j2 = SampleJoiner(6, P)
    feed(j2, 0, values, legs=range(5))
    out = feed(j2, 0, values, legs=range(5))
    assert len(out) == 1 and list(out[0].valid) == [True] * 5 + [False]
    assert j2.counters.incomplete == 1


def test_joiner_drops_old_and_counts_gaps():
    j = SampleJoiner(6, P)
    feed(j, 5 * P, np.ones(6))
    assert feed(j, 3 * P, np.ones(6)) == []
    assert j.counters.out_of_order == 6
    feed(j, 9 * P, np.ones(6))
    assert j.counters.missing == 3


# -- supervisor -----------------------------------------------------------------------------
def test_supervisor_holds_then_faults_then_resumes():
    s = Supervisor(SupervisorConfig(dropout_samples=3, recovery_samples=2))
    good, bad = np.ones(6, bool), np.array([1, 1, 1, 0, 1, 1], bool)
    assert s.on_sample(good) == RUN
    assert [s.on_sample(bad) for _ in range(3)] == [HOLD, HOLD, ZERO]
    assert s.in_fault and 'leg 4' in s.reason
    assert [s.on_sample(good), s.on_sample(bad), s.on_sample(good), s.on_sample(good)] == \
        [ZERO, ZERO, ZERO, RESUME]
    assert not s.in_fault and s.on_sample(good) == RUN


def test_supervisor_refuses_nan_and_runaway_commands():
    s = Supervisor(SupervisorConfig(fault_force_n=100.0))
    assert s.check_command(np.full(6, 99.0))
    assert not s.check_command(np.array([0, 0, 0, 0, 0, np.nan]))
    assert 'NaN' in s.reason
    s = Supervisor(SupervisorConfig(fault_force_n=100.0))
    assert not s.check_command(np.full(6, 101.0)) and 'diverging' in s.reason


def test_the_nearest_stable_value_passes_and_just_beyond_it_does_not(model):
    """nearest_stable_setting, as the controller's refusal names it: four significant
    digits, on the passing side of the gate's boundary."""
    from iso_controller.core.settings import build_law, nearest_stable_setting
    current = ControllerSettings()
    for name, wanted in (('damping_ratio', 0.001), ('corner_frequency_hz', 1.0)):
        found_name, value = nearest_stable_setting(model, current,
                                                   current.replace(**{name: wanted}))
        assert found_name == name and wanted < value < getattr(current, name)
        assert float(f'{value:.4g}') == value
        build_law(model, current.replace(**{name: value}))             # passes
        with pytest.raises(UnstableLoop):
            build_law(model, current.replace(**{name: 0.99 * value}))  # just beyond: not


def test_a_command_fault_latches_until_cleared_a_dropout_does_not():
    s = Supervisor(SupervisorConfig(fault_force_n=100.0, recovery_samples=2))
    good, bad = np.ones(6, bool), np.array([1, 1, 1, 0, 1, 1], bool)
    assert not s.check_command(np.full(6, 101.0))
    assert s.in_fault and s.latched and '~/reset_fault' in s.reason
    # Whole samples do not end it: a diverging loop does not stop because the sensors work.
    assert [s.on_sample(good) for _ in range(1000)] == [ZERO] * 1000
    assert s.in_fault and 'diverging' in s.reason
    assert s.clear('~/reset_fault') and not s.in_fault and s.reason == ''
    # It resumes at the next whole sample (a bad one keeps zero), saying why.
    assert [s.on_sample(bad), s.on_sample(good), s.on_sample(good)] == [ZERO, RESUME, RUN]
    assert s.resumed_because == '~/reset_fault' and s.faults == 1
    assert not s.clear('again')                  # nothing to clear
    # A dropout still ends by itself, and says so.
    assert [s.on_sample(bad) for _ in range(10)][-1] == ZERO and not s.latched
    assert [s.on_sample(good), s.on_sample(good)] == [ZERO, RESUME]
    assert s.resumed_because == 'sensors are back'


# -- restart without a jump -------------------------------------------------------------------
def test_restart_fades_in_from_zero(model):
    """After a fault (actuators at zero), restarting the law starts its command at zero and
    lets it rise to the law's: no step in the actuator force."""
    fs = 10_000.0
    rig = SimulatedRig(model.rig, fs, BaseExcitation({'z': AxisExcitation(
        'sine', 0.5, frequency_hz=3.0)}, fs))
    controller = build_controller(model, ControllerSettings())
    commands = []
    for n in range(7000):
        if 4000 <= n < 4100:                  # a fault: zero force, the law not run
            command = np.zeros(6)
        else:
            if n == 4100:
                controller.restart()
            command = controller.step(rig.reading().leg_force)
        commands.append(command)
        rig.apply(command)
    commands = np.array(commands)
    assert np.all(commands[4100] == 0.0)
    rise = commands[4100:6000]
    # the force rises from zero: no single step of more than a few % of what it then reaches
    assert np.abs(np.diff(rise, axis=0)).max() < 0.05 * np.abs(rise).max()
    # and then it is the law again: the loop isolates as before
    assert np.abs(commands[6000:7000]).max() > 0.5 * np.abs(commands[2000:3000]).max()


# -- saturation -----------------------------------------------------------------------------
FS = 10_000.0
BURST = 2500                      # 0.25 s: two whole periods of 8 Hz, ending at a zero


def run_saturation(model, controller_limit, plant_limit, report_applied, samples=8000):
    rig = SimulatedRig(model.rig, FS, BaseExcitation({'z': AxisExcitation(
        'sine', 0.3, frequency_hz=8.0)}, FS), force_limit_n=plant_limit)
    controller = build_controller(model, ControllerSettings(force_limit_n=controller_limit))
    accel, command = np.zeros((samples, 6)), np.zeros((samples, 6))
    for n in range(samples):
        if n == BURST:
            rig.set_excitation(BaseExcitation({}, FS))
        reading = rig.reading()
        accel[n] = reading.payload_accel
        command[n] = controller.step(reading.leg_force,
                                     reading.applied_force if report_applied else None)
        rig.apply(command[n])
    return accel, command


def test_saturation_is_clamped_and_recovers_without_windup(model):
    """The law is a filter of the measured passive force r = f_applied - f_s, never of the
    error between what it asked and what the actuators gave, so it has no state to wind up,
    provided r uses the force actually applied: the clipped command (force_limit_n set to
    the actuators' limit) or the rig's applied_force. A controller that takes r from its
    unclipped command instead accumulates the clipped excess in its command: windup."""
    linear, linear_command = run_saturation(model, 0.0, None, False)
    limit = 0.6 * np.abs(linear_command).max()
    runs = {name: run_saturation(model, *args) for name, args in (
        ('limit known', (limit, limit, False)), ('applied reported', (0.0, limit, True)),
        ('unaware', (0.0, limit, False)))}
    report = {}
    for name in ('limit known', 'applied reported'):
        accel, command = runs[name]
        if name == 'limit known':
            assert np.abs(command).max() <= limit * (1 + 1e-12)
        # it did saturate: the actuators were held at the limit for many samples
        assert np.count_nonzero(np.abs(command).max(axis=1) >= limit) > 100
        deviation = np.abs(accel - linear).max(axis=1)
        early = deviation[BURST:BURST + 500].max()             # first 50 ms after
        late = deviation[BURST + 4000:BURST + 5500].max()      # 0.4 to 0.55 s after
        report[name] = (early, late)
        # after saturation the loop returns to the linear response with the design's
        # own dynamics: nothing stored up comes out later
        assert late < 0.1 * early, (name, early, late)
    # the same two runs agree: knowing the limit or being told the applied force is one law
    np.testing.assert_allclose(runs['limit known'][0], runs['applied reported'][0],
                               rtol=1e-9, atol=1e-9)
    unaware_command = runs['unaware'][1]
    report['unaware peak command / limit'] = float(np.abs(unaware_command).max() / limit)
    assert np.abs(unaware_command).max() > 1.5 * limit       # its command ran away: windup
    print(report)


def test_larger_gains_ask_for_more_force(model):
    """The paper: gains are limited by actuator saturation. For its disturbance (0.1 m/s^2,
    0 to 400 Hz in 1 s) the force the design asks for grows as the corner comes down."""
    base = BaseExcitation.paper_sweep('z', FS).samples(0, int(FS))
    peaks = {}
    for corner in (20.0, 10.0, 5.0, 2.5):
        controller = build_controller(model, ControllerSettings(corner_frequency_hz=corner))
        result = simulate(DiscretePlant(model, FS), controller, base)
        peaks[corner] = float(np.abs(result.command).max())
    print('peak leg force (N) by corner frequency (Hz):', peaks)
    values = [peaks[c] for c in (20.0, 10.0, 5.0, 2.5)]
    assert all(a < b for a, b in zip(values, values[1:])), peaks


# -- a biased force sensor --------------------------------------------------------------------
def drift(model, highpass_hz, seconds=30.0, fs=2000.0):
    """Payload displacement (m) at the end of each second, 1 mN bias on leg 1."""
    settings = ControllerSettings(sample_rate_hz=fs, lowpass_hz=300.0, highpass_hz=highpass_hz)
    rig = SimulatedRig(model.rig, fs, BaseExcitation({}, fs),
                       sensor_errors=SensorErrors(force_bias_n=(1e-3, 0, 0, 0, 0, 0)))
    if highpass_hz:
        controller = build_controller(model, settings)
    else:
        # The stability gate refuses this law (its pole at z = 1 is the drift shown here):
        # built past the gate, to show why.
        with pytest.raises(UnstableLoop, match=r'\|z\| = 1 '):
            build_controller(model, settings)
        law = ControlLaw.isotropic(model, build_gains(model, settings), settings.filters())
        controller = controller_for(law.discretize(fs), settings)
    per_second = []
    for n in range(int(seconds * fs)):
        rig.apply(controller.step(rig.reading().leg_force))
        if (n + 1) % int(fs) == 0:
            per_second.append(float(np.abs(rig.plant.state[:3]).max()))
    return np.array(per_second)


def test_sensor_bias_leaves_the_payload_bounded(model):
    with_highpass = drift(model, 1.0)
    without = drift(model, 0.0, seconds=10.0)
    print('1 mN bias, |payload offset| (m) at 10/20/30 s with the high-pass:',
          with_highpass[[9, 19, 29]], 'at 5/10 s without:', without[[4, 9]])
    # with the 2nd-order high-pass: a bounded offset, no drift over 30 s
    assert with_highpass[20:].max() <= 1.05 * with_highpass[5:20].max() + 1e-12
    # without it the offset grows as t^2 (docs/control_law.md, on the high-pass)
    assert without[9] > 3.0 * without[4]
    assert without[9] > 10.0 * with_highpass.max()
