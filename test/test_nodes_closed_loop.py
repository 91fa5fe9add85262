"""Closed-loop behaviour over topics: isotropy, payload change, live parameters, mode switch.

One lockstep run at 10 kHz of the two nodes in separate processes, driven through phases by
the test over real services and parameters. Each phase is measured on one steady window of a
periodic sweep along the base direction that excites every mode equally, identified per mode
(core/identify.py) against the design: the continuous loop with the same filters, which for
the paper's design identifies as exactly eta 0.5, 5 Hz, damping 1.

The controller takes the compact sensor_frame here (the six-topic join is covered by
test_nodes_lockstep.py) so that the 70 000 samples take about a minute.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from geometry_msgs.msg import Point

from conftest import installed_executable
from loop_support import (SWEEP_PERIOD_S, excitation_parameters,
                          identify_window, write_params)
from loop_probe import LoopProbe

from iso_controller import topics
from iso_controller.core.design import decentralized_damping
from iso_controller.core.identify import isotropy_spread, modal_sweep
from iso_controller.core.mechanism import mechanism_model
from iso_controller.core.rig import default_rig
from iso_controller.core.settings import ControllerSettings
from iso_interfaces.srv import SetPayload

SETTLE = 10_000          # samples after a change before a window starts (1 s)
WINDOW = 5_000           # one sweep period (0.5 s)
# Samples the probe keeps (20 s at 10 kHz): the lockstep loop runs on while the test
# computes and calls services; beside two CPU hogs the last window started past 85 000,
# and 90 000 cut it short.
CAPACITY = 200_000


def payload_request(rig):
    request = SetPayload.Request()
    request.mass = float(rig.mass)
    request.center_of_mass = Point(x=float(rig.center_of_mass[0]),
                                   y=float(rig.center_of_mass[1]),
                                   z=float(rig.center_of_mass[2]))
    request.inertia = [float(v) for v in np.asarray(rig.inertia).ravel()]
    return request


@pytest.fixture
def loop(ros_process, rclpy_context, tmp_path):
    rig = default_rig()
    model = mechanism_model(rig)
    probe = LoopProbe(rclpy_context, CAPACITY)
    controller = ros_process([installed_executable('iso_controller', 'iso_controller_node'),
                              '--ros-args', '-p', 'input:=frame'])
    probe.wait_for_publisher(topics.ACTUATOR_COMMAND_TOPIC)
    params = write_params(tmp_path / 'sim.yaml', 'iso_plant_sim', {
        'wait_for_subscribers': 2, 'publish_legs': False, 'publish_imu': False,
        'clock_every': 0, **excitation_parameters(modal_sweep(model, SWEEP_PERIOD_S))})
    sim = ros_process([installed_executable('iso_plant_sim', 'iso_plant_sim'),
                       '--ros-args', '--params-file', str(params)])
    yield probe, rig, model, controller, sim
    probe.close()


def window(probe, start):
    assert start + WINDOW <= probe.capacity, f'window at {start} beyond the probe\'s capacity'
    probe.wait_for_sample(start + WINDOW - 1, timeout=180.0)
    sl = slice(start, start + WINDOW)
    assert not np.isnan(probe.payload_accel[sl]).any(), 'samples lost in the window'
    return probe.base_accel[sl], probe.payload_accel[sl]


def assert_isotropic(corner, damping, eta, corner_hz=5.0, tol=0.05):
    for name, values, design in (('corner', corner, corner_hz), ('damping', damping, 1.0),
                                 ('eta', eta, 0.5)):
        assert np.all(np.abs(values / design - 1.0) < tol), f'{name} per mode {values}'
        spread = isotropy_spread(values)
        assert spread < tol, f'{name} spread {spread:.3f}: {values}'


def test_closed_loop_isotropy_payload_parameters_and_modes(loop):
    probe, rig, model, controller, sim = loop
    settings = ControllerSettings()
    cli_payload = probe.node.create_client(SetPayload, '/iso_controller/set_payload')
    sim_payload = probe.node.create_client(SetPayload, '/iso_plant_sim/set_true_payload')
    report = {}

    # -- invalid parameters are refused with a reason; the loop keeps its old law ------------
    probe.wait_for_sample(2000)
    for name, value, words in (('eta', 1.5, 'eta'), ('eta', 0.0, 'eta'),
                               ('corner_frequency_hz', math.nan, 'corner'),
                               ('corner_frequency_hz', -1.0, 'corner'),
                               ('corner_frequency_hz', 80.0, 'negative'),
                               ('damping_ratio', 0.0, 'damping')):
        result, = probe.set_parameters('iso_controller', **{name: value})
        assert not result.successful, (name, value)
        assert words in result.reason.lower() or name in result.reason, result.reason
    assert probe.get_parameters('iso_controller', 'eta', 'corner_frequency_hz',
                                'damping_ratio') == [0.5, 5.0, 1.0]
    before = probe.last_index
    probe.spin_until(lambda: probe.last_index > before + 100, 30.0,
                     'the loop to go on after the refused values')

    # -- the paper's design: every mode the same, as designed ----------------------------------
    corner, damping, eta = identify_window(model, settings, *window(probe, SETTLE))
    report['design'] = (corner, damping, eta)
    assert_isotropic(corner, damping, eta)

    # -- switch to the decentralized baseline live: no jump, then the paper's anisotropy ------
    def wait_for_commands(last):
        # commands travel on their own topic and may lag the frames on a loaded machine
        probe.spin_until(lambda: not np.isnan(probe.command[last]).any(), 60.0,
                         f'the commands up to sample {last}')

    def switch_mode(mode, steady_start):
        wait_for_commands(steady_start + WINDOW - 101)
        steady = probe.command[steady_start:steady_start + WINDOW - 100]  # last ones in flight
        assert not np.isnan(steady).any()
        step_before = np.max(np.abs(np.diff(steady, axis=0)))
        result, = probe.set_parameters('iso_controller', mode=mode)
        assert result.successful, result.reason
        # The switch happened in the controller at or before the sample count its first
        # status in the new mode reports; this probe may lag behind it on a loaded machine,
        # so its own last index is no bound.
        probe.spin_until(lambda: probe.status is not None and probe.status.mode == mode,
                         20.0, f'a controller status in mode {mode}')
        switch = max(probe.last_index, int(probe.status.samples))
        # what the new law asks by itself: its steps over a whole sweep period, once settled
        probe.wait_for_sample(switch + 2000 + WINDOW)
        wait_for_commands(switch + 2000 + WINDOW - 100)
        after = probe.command[switch + 2000:switch + 2000 + WINDOW - 100]
        step_after = np.max(np.abs(np.diff(after, axis=0)))
        around = probe.command[switch - 500:switch + 1000]
        assert not np.isnan(around).any() and not np.isnan(after).any()
        step_around = np.max(np.abs(np.diff(around, axis=0)))
        report[f'switch to {mode}: largest step around / before / after (N)'] = \
            np.array([step_around, step_before, step_after])
        assert step_around < 1.5 * max(step_before, step_after), report
        return switch

    switch = switch_mode('decentralized', SETTLE)
    # 1.5 s after the switch: the switch leaves a slow transient whose size depends on the
    # sweep's phase at the switch (which the machine's load decides). Identified offline
    # over eight phases, the damping was up to 9 % off 0.5 s after it, up to 6 % after 1 s,
    # and within 0.5 % after 1.5 s.
    start = switch + 3 * SETTLE // 2
    _, damping, _ = identify_window(model, settings.replace(mode='decentralized'),
                                    *window(probe, start), band=(1.0, 200.0))
    expected = decentralized_damping(model.omega, settings.decentralized_gain_i,
                                     model.c_over_k)
    report['decentralized damping'] = damping
    np.testing.assert_allclose(damping, expected, rtol=0.05)
    assert 0.2 < damping.min() < 0.24 and 0.54 < damping.max() < 0.6   # Sec. II.B
    switch_mode('isotropic', start)

    # -- the true payload changes (+50 % mass, centre of mass shifted); nobody tells the controller
    heavier = rig.with_payload(rig.mass * 1.5, rig.center_of_mass + np.array([0.01, 0.0, 0.01]),
                               np.asarray(rig.inertia) * 1.5)
    true_model = mechanism_model(heavier)
    reply = probe.call(sim_payload, payload_request(heavier))
    assert reply.success, reply.message
    start = probe.last_index + SETTLE
    corner, damping, eta = identify_window(true_model, settings, *window(probe, start))
    report['payload changed'] = (corner, damping, eta)
    worst = max(np.max(np.abs(corner / 5.0 - 1)), np.max(np.abs(damping - 1)),
                np.max(np.abs(eta / 0.5 - 1)))
    assert worst > 0.10, f'a 50 % heavier payload should break the design: {report}'
    assert isotropy_spread(eta) > 0.05

    # -- tell the controller: isotropy is back ------------------------------------------------
    reply = probe.call(cli_payload, payload_request(heavier))
    assert reply.success, reply.message
    np.testing.assert_allclose(reply.natural_frequencies_hz, true_model.natural_frequencies_hz,
                               rtol=1e-9)
    start = probe.last_index + SETTLE
    corner, damping, eta = identify_window(true_model, settings, *window(probe, start))
    report['payload told'] = (corner, damping, eta)
    assert_isotropic(corner, damping, eta)

    # -- a valid live change moves the corner as predicted -------------------------------------
    result, = probe.set_parameters('iso_controller', corner_frequency_hz=7.0)
    assert result.successful, result.reason
    start = probe.last_index + SETTLE
    corner, damping, eta = identify_window(true_model, settings.replace(corner_frequency_hz=7.0),
                                           *window(probe, start))
    report['corner 7 Hz'] = (corner, damping, eta)
    assert_isotropic(corner, damping, eta, corner_hz=7.0)

    # the controller saw every sample and dropped nothing
    probe.spin_until(lambda: probe.status is not None, 5.0, 'controller status')
    assert probe.status.dropped_messages == 0 and probe.status.missing_samples == 0
    assert controller.poll() is None and sim.poll() is None
    print({k: [np.round(v, 4).tolist() for v in np.atleast_2d(val)] for k, val in report.items()})
