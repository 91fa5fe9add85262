"""iso_sim_rig: the simulator on the rig's in-process loop, over real DDS.

Lockstep, its batch topics carry every sample and equal the offline core loop to rounding;
free-running on the wall clock, every sample is answered or counted as missed (what holds
at any load), and its records reach the graph.
"""
from __future__ import annotations

import json

import numpy as np
import yaml

from batch_probe import BatchProbe
from conftest import REPO_ROOT, installed_executable

from iso_controller.core.excitation import AxisExcitation, BaseExcitation
from iso_controller.core.mechanism import mechanism_model
from iso_controller.core.plant import DiscretePlant
from iso_controller.core.rig import default_rig
from iso_controller.core.settings import ControllerSettings, start_controller
from iso_controller.core.simulate import simulate

RATE = 10000.0


def params(path, sim: dict, controller: dict):
    path.write_text(yaml.safe_dump({'iso_plant_sim': {'ros__parameters': sim},
                                    'iso_controller': {'ros__parameters': controller}}))
    return path


def test_lockstep_sim_rig_equals_the_offline_loop(ros_process, rclpy_context, tmp_path):
    samples = 4000
    probe = BatchProbe(rclpy_context)
    try:
        file = params(tmp_path / 'sim.yaml', {
            'sample_rate_hz': RATE, 'clock_mode': 'lockstep', 'duration_s': samples / RATE,
            'wait_for_subscribers': 1, 'excitation.z.kind': 'sine',
            'excitation.z.amplitude': 0.2, 'excitation.z.frequency_hz': 23.0},
            {'sample_rate_hz': RATE})
        sim = ros_process([installed_executable('iso_plant_sim', 'iso_sim_rig'), '--ros-args',
                           '--params-file', str(file)])
        probe.spin_until(lambda: probe.samples() >= samples, 120.0, 'every sample')
        assert sim.popen.wait(timeout=30) == 0, sim.tail()
        got = probe.arrays()
    finally:
        probe.close()
    np.testing.assert_array_equal(got['index'], np.arange(samples))
    model = mechanism_model(default_rig())
    base = BaseExcitation({'z': AxisExcitation('sine', 0.2, frequency_hz=23.0)},
                          RATE).samples(0, samples)
    reference = simulate(DiscretePlant(model, RATE),
                         start_controller(model, ControllerSettings()), base, lifted=False)
    for measured, expected in ((got['payload_accel'], reference.payload_accel),
                               (got['leg_force'], reference.sensor_force),
                               (got['command'], reference.command)):
        assert np.max(np.abs(measured - expected)) / np.max(np.abs(expected)) < 1e-9


def test_free_running_sim_rig_accounts_for_every_sample(ros_process, rclpy_context, tmp_path):
    rate, seconds = 2000.0, 3.0
    summary = tmp_path / 'summary.json'
    probe = BatchProbe(rclpy_context)
    try:
        file = params(tmp_path / 'sim.yaml', {
            'sample_rate_hz': rate, 'clock_mode': 'realtime', 'duration_s': seconds,
            'wait_for_subscribers': 1, 'excitation.z.kind': 'random',
            'excitation.z.amplitude': 0.05, 'excitation.z.end_hz': 200.0,
            'loop.summary_file': str(summary)},
            {'sample_rate_hz': rate, 'loop_delay_samples': 1, 'lowpass_hz': 600.0,
             'force_limit_n': 50.0})
        sim = ros_process([installed_executable('iso_plant_sim', 'iso_sim_rig'), '--ros-args',
                           '--params-file', str(file)])
        # take the batches while it runs (a probe that does not spin drops the oldest)
        probe.spin_until(lambda: sim.poll() is not None, 60.0, 'the simulation to end')
        assert sim.poll() == 0, sim.tail()
        result = json.loads(summary.read_text())
        probe.spin_until(lambda: probe.samples() >= result['samples'], 20.0, 'the records')
        got = probe.arrays()
    finally:
        probe.close()
    assert result['simulated_samples'] == int(rate * seconds)
    assert result['samples'] == result['answered'] + result['missed']
    # every tick of the simulated rig is a sample the loop saw (answered or missed)
    assert result['samples'] == result['simulated_samples'] or \
        result['samples'] == result['simulated_samples'] + 1
    assert result['records_lost'] == 0
    np.testing.assert_array_equal(np.diff(got['index']), 1)
    assert np.all(np.isfinite(got['command'])) and np.abs(got['command']).max() <= 50.0


def test_the_shipped_sim_rig_publishes_one_batch_per_drain(ros_process, rclpy_context):
    """config/sim_in_process.yaml as shipped, for 3 s: one batch message per drain
    (publish_period_s, 10 ms), as docs/loop.md says. A drain that went on while the loop
    kept writing sent 270 batches a second of 19 samples (median) here."""
    probe = BatchProbe(rclpy_context)
    try:
        sim = ros_process([installed_executable('iso_plant_sim', 'iso_sim_rig'), '--ros-args',
                           '--params-file', str(REPO_ROOT / 'config' / 'sim_in_process.yaml'),
                           '-p', 'duration_s:=3.0', '-p', 'wait_for_subscribers:=1'])
        probe.spin_until(lambda: sim.poll() is not None, 60.0, 'the simulation to end')
        assert sim.poll() == 0, sim.tail()
        probe.spin(0.5)
        arrivals = np.asarray(probe.command_arrivals)
        counts = [m.count for m in probe.commands]
    finally:
        probe.close()
    drains = (arrivals[-1] - arrivals[0]) / 0.01
    print(f'{arrivals.size} batches over {arrivals[-1] - arrivals[0]:.2f} s '
          f'({drains:.0f} drain periods), median {np.median(counts):g} samples each')
    assert arrivals.size <= 1.5 * drains + 3, (arrivals.size, drains)
