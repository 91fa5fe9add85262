"""The discrete design on the real nodes: the simulator and the controller as two processes,
lockstep over topics at 1 kHz, the controller switched live between designs.

* With one sample of loop delay (the simulator applies each command from the next sample
  on) the discrete design at 1 kHz needs the base acceleration (its accelerometer-aided
  predictor, test_discrete_design.py): on the frame input the node takes it live, and the
  eta, corner and damping identified over topics equal the offline run's to 1 %; on the
  legs input, which carries no base acceleration, the node refuses it with that reason.
* Without the extra sample the discrete design passes: switched on live it does not jump,
  and the identified eta, corner and damping of every mode over topics equal the offline
  run's to 1 %; the exact sampled loop of that design is the design within 5 %.
* Either way the live switch is the offline loop switched at the same sample, command for
  command (to 1e-9): the sample is found where the live commands depart from the loop that
  never switched, so the no-jump bound is taken at the switch itself, whatever the phase of
  the sweep the switch fell on (a busy machine moves it).

Offline is the core's SimulatedRig (the stepper the simulator node runs) with the same
sweep and the same controller, identified from the same readings. At 1 kHz the readings
(interval means: the base's half-sample lag, the held force's ripple) identify some modes
well apart from the design, which the exact displacement response and the payload's motion
between samples (test_discrete_design.py) do not: like is compared with like.
"""
from __future__ import annotations

import numpy as np
import pytest

from conftest import installed_executable
from loop_support import excitation_parameters, write_params
from loop_probe import LoopProbe

from iso_controller import topics
from iso_controller.core.excitation import BaseExcitation
from iso_controller.core.frequency import sampled_transmissibility
from iso_controller.core.identify import (identify_modes, modal_sweep,
                                          periodic_modal_transmissibility)
from iso_controller.core.mechanism import mechanism_model
from iso_controller.core.plant import DiscretePlant
from iso_controller.core.rig import default_rig
from iso_controller.core.settings import (ControllerSettings, build_controller, build_law,
                                          compensates, replay_seconds)
from iso_controller.core.simulated_rig import SimulatedRig

RATE_HZ = 1000.0
PERIOD = 500                 # sweep period, samples (0.5 s: 2 Hz resolution)
SETTLE = 4000                # samples after a change (4 s: the slowest pole, >= 1.4/s, is gone)
BAND_HZ = (1.0, 20.0)
CAPACITY = 30_000


def offline_readings(model, settings):
    """The same loop offline in steady state: two sweep periods of (base, payload) readings."""
    delay = settings.loop_delay_samples
    samples = SETTLE + 4 * PERIOD
    rig = SimulatedRig(default_rig(), RATE_HZ,
                       BaseExcitation(modal_sweep(model, PERIOD / RATE_HZ), RATE_HZ),
                       extra_delay_samples=delay)
    controller = build_controller(model, settings)
    base, payload = np.empty((samples, 6)), np.empty((samples, 6))
    for n in range(samples):
        reading = rig.reading()
        base[n], payload[n] = reading.base_accel, reading.payload_accel
        rig.apply(controller.step(reading.leg_force, base_accel=reading.base_accel))
    return base[-2 * PERIOD:], payload[-2 * PERIOD:]


def offline_commands(model, settings, samples, switch_to=None, switch_at=None):
    """The commands of the same lockstep loop offline, switched to the law of `switch_to`
    (swap_law, as the node does) before sample `switch_at`: (samples, 6) N."""
    rig = SimulatedRig(default_rig(), RATE_HZ,
                       BaseExcitation(modal_sweep(model, PERIOD / RATE_HZ), RATE_HZ),
                       extra_delay_samples=settings.loop_delay_samples)
    controller = build_controller(model, settings)
    commands = np.empty((samples, 6))
    for n in range(samples):
        if n == switch_at:
            controller.swap_law(build_law(model, switch_to),
                                delay_compensation=compensates(switch_to),
                                replay_s=replay_seconds(switch_to))
        reading = rig.reading()
        commands[n] = controller.step(reading.leg_force, base_accel=reading.base_accel)
        rig.apply(commands[n])
    return commands


def live_switch_sample(live, before):
    """The sample the live loop switched laws at: where its commands (rows the probe got)
    first depart from the loop that never switched, `before`. Candidates: that row and
    the rows the probe missed just before it."""
    got = ~np.isnan(live).any(axis=1)
    departed = got & (np.abs(live - before).max(axis=1, initial=0.0) > 1e-9)
    assert departed.any(), 'the live commands never departed from the continuous law'
    first = int(np.argmax(departed))
    previous = np.flatnonzero(got[:first])
    return list(range(int(previous[-1]) + 1 if previous.size else 0, first + 1))


def modal_response(model, base, payload):
    f, t = periodic_modal_transmissibility(model, base, payload, RATE_HZ, PERIOD)
    keep = (f >= BAND_HZ[0]) & (f <= BAND_HZ[1])
    return f[keep], t[keep]


def start_pair(ros_process, probe, tmp_path, model, settings):
    ctl_params = write_params(tmp_path / 'ctl.yaml', 'iso_controller', {
        'input': 'frame', 'sample_rate_hz': settings.sample_rate_hz,
        'lowpass_hz': settings.lowpass_hz, 'loop_delay_samples': settings.loop_delay_samples})
    controller = ros_process([installed_executable('iso_controller', 'iso_controller_node'),
                              '--ros-args', '--params-file', str(ctl_params)])
    probe.wait_for_publisher(topics.ACTUATOR_COMMAND_TOPIC)
    sim_params = write_params(tmp_path / 'sim.yaml', 'iso_plant_sim', {
        'sample_rate_hz': RATE_HZ, 'extra_delay_samples': settings.loop_delay_samples,
        'wait_for_subscribers': 2, 'publish_legs': False, 'publish_imu': False,
        'clock_every': 0, **excitation_parameters(modal_sweep(model, PERIOD / RATE_HZ))})
    sim = ros_process([installed_executable('iso_plant_sim', 'iso_plant_sim'),
                       '--ros-args', '--params-file', str(sim_params)])
    return controller, sim


def steady_window(probe, start, tries=8):
    """Two whole sweep periods from `start` on that the probe received completely (on a
    busy machine the probe, not the loop, may miss a burst of frames: the next periods)."""
    for k in range(tries):
        first = start + k * PERIOD
        probe.wait_for_sample(first + 2 * PERIOD - 1, timeout=180.0)
        window = slice(first, first + 2 * PERIOD)
        if not (np.isnan(probe.payload_accel[window]).any()
                or np.isnan(probe.base_accel[window]).any()):
            return probe.base_accel[window], probe.payload_accel[window]
    raise AssertionError(f'the probe missed samples in every window from {start} on')


def test_the_legs_input_refuses_a_design_that_needs_the_base_acceleration(
        ros_process, rclpy_context, tmp_path):
    """The six WrenchStamped topics carry no base acceleration: at 1 kHz with one extra
    sample the node refuses the discrete design, says why, and keeps the continuous one."""
    params = write_params(tmp_path / 'ctl.yaml', 'iso_controller', {
        'input': 'legs', 'sample_rate_hz': RATE_HZ, 'lowpass_hz': 300.0,
        'loop_delay_samples': 1})
    probe = LoopProbe(rclpy_context, CAPACITY, sample_rate_hz=RATE_HZ)
    try:
        controller = ros_process([installed_executable('iso_controller', 'iso_controller_node'),
                                  '--ros-args', '--params-file', str(params)])
        probe.wait_for_publisher(topics.ACTUATOR_COMMAND_TOPIC)
        result, = probe.set_parameters('iso_controller', design='discrete')
        assert not result.successful
        assert 'no corner below' in result.reason and 'without the base acceleration' in \
            result.reason, result.reason
        assert probe.get_parameters('iso_controller', 'design') == ['continuous']
        assert controller.poll() is None
    finally:
        probe.close()


@pytest.mark.parametrize('delay', [0, 1])
def test_the_discrete_design_switched_on_live_over_topics_equals_offline(
        ros_process, rclpy_context, tmp_path, delay):
    """Continuous, then the discrete design switched on live: no jump, and over topics the
    loop is the offline loop (identified eta, corner and damping to 1 %); its exact sampled
    loop is the design within 5 %. With one extra sample the law feeds the base
    acceleration (in sensor_frame) forward."""
    model = mechanism_model(default_rig())
    continuous = ControllerSettings(sample_rate_hz=RATE_HZ, lowpass_hz=300.0,
                                    loop_delay_samples=delay)
    discrete = continuous.replace(design='discrete')
    probe = LoopProbe(rclpy_context, CAPACITY, sample_rate_hz=RATE_HZ)
    try:
        controller, sim = start_pair(ros_process, probe, tmp_path, model, continuous)
        probe.wait_for_sample(SETTLE, timeout=120.0)
        steady_start = probe.last_index - 2 * PERIOD
        result, = probe.set_parameters('iso_controller', design='turbo')
        assert not result.successful and 'design must be one of' in result.reason
        result, = probe.set_parameters('iso_controller', design='discrete')
        assert result.successful, result.reason
        switch = probe.last_index
        if delay:
            controller.wait_for_output('design discrete (base acceleration fed forward)',
                                       timeout=30.0)
        start = switch + SETTLE
        base, payload = steady_window(probe, start)

        # The switch over topics is the offline loop's switch at the same sample, exactly:
        # up to it the commands are the continuous loop's, from it the switched loop's.
        span = switch + 1000
        probe.wait_for_sample(span - 1, timeout=120.0)
        live = probe.command[:span]
        unswitched = offline_commands(model, continuous, span)
        switched = {at: offline_commands(model, continuous, span, discrete, at)
                    for at in live_switch_sample(live, unswitched)}
        error = {at: np.nanmax(np.abs(live - commands)) for at, commands in switched.items()}
        at = min(error, key=error.get)
        assert error[at] < 1e-9, error
        # No jump: the command at the switch departs from what the continuous law would
        # have sent by far less than a sample's step, and the steps through the fade (one
        # blend time, 20 samples) are no larger than those either law takes by itself over
        # a sweep period (the sweep's fast end dominates them). The new closed loop then
        # settles: at the sweep's fast end its steps reach 1.6 times the discrete law's
        # own for a sweep period, depending on the phase of the switch (the same offline).
        before = probe.command[steady_start:steady_start + PERIOD]
        around = switched[at][at - 200:at + 20]
        after = probe.command[start:start + PERIOD]
        for part in (before, after):
            assert not np.isnan(part).any(), 'samples lost'
        step = [np.max(np.abs(np.diff(p, axis=0))) for p in (before, around, after)]
        departure = np.abs(live[at] - unswitched[at]).max()
        assert departure < 0.5 * min(step[0], step[2]), (departure, step)
        assert step[1] < 1.5 * max(step[0], step[2]), step

        # Identified over topics against the same loop offline.
        f, over_topics = modal_response(model, base, payload)
        measured = identify_modes(model, f, over_topics, discrete, band_hz=BAND_HZ)
        _, offline_t = modal_response(model, *offline_readings(model, discrete))
        offline = identify_modes(model, f, offline_t, discrete, band_hz=BAND_HZ)
        # (the readings give the 115 Hz modes no second-order shape at 1 kHz: nan on both
        # sides; their transmissibility is compared directly)
        error = np.abs(over_topics / offline_t - 1.0)
        assert error.max() < 0.01, error.max(axis=0)
        for name in ('eta', 'corner_hz', 'damping_ratio'):
            np.testing.assert_allclose(getattr(measured, name), getattr(offline, name),
                                       rtol=0.01, err_msg=name)
        # and the exact sampled loop of that design is the design
        exact_t = sampled_transmissibility(
            DiscretePlant(model, RATE_HZ), build_controller(model, discrete), f,
            plant_delay_samples=delay)
        exact = identify_modes(model, f, np.einsum('kii->ki', exact_t), discrete,
                               band_hz=BAND_HZ)
        np.testing.assert_allclose(exact.corner_hz, 5.0, rtol=0.05)
        np.testing.assert_allclose(exact.damping_ratio, 1.0, rtol=0.05)
        np.testing.assert_allclose(exact.eta, 0.5, rtol=0.05)
        assert controller.poll() is None and sim.poll() is None
        print({f'{delay} extra sample(s): max |T_topics / T_offline - 1|': error.max(),
               'switch at': at, 'departure N': departure, 'steps N': step, **{
                   f'{name} {label}': getattr(found, name).round(4).tolist()
                   for name in ('eta', 'corner_hz', 'damping_ratio')
                   for label, found in (('topics', measured), ('offline run', offline),
                                        ('exact', exact))}})
    finally:
        probe.close()
