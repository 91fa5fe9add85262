"""iso_monitor over real topics, beside the lockstep simulated rig (iso_sim_rig): its
per-mode figures are iso_analyze's on a bag of the same session, it follows a live corner
change to the new design within its window plus one report, and it WARNs on /diagnostics
when the payload changes and the controller is not told."""
from __future__ import annotations

import json
import signal
import subprocess
import time

import numpy as np
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Point

from batch_probe import BatchProbe
from conftest import installed_executable
from loop_support import excitation_parameters

from iso_controller import topics
from iso_controller.core.identify import modal_random
from iso_controller.core.mechanism import mechanism_model
from iso_controller.core.rig import default_rig
from iso_interfaces.msg import MonitorReport
from iso_interfaces.srv import SetPayload

RATE = 2000.0     # lockstep: some 7 s of samples per second of wall time
MONITOR = 'iso_monitor: isotropy'


def session_params(path, duration_s: float, wait_for_subscribers: int, rate=RATE,
                   controller=None):
    """iso_sim_rig (or iso_plant_sim) at `rate`, lockstep, the discrete design (the one made
    for this rate), and a random base motion on all six axes, along the direction that moves
    every mode alike."""
    sim = {'clock_mode': 'lockstep', 'sample_rate_hz': rate, 'duration_s': duration_s,
           'wait_for_subscribers': wait_for_subscribers,
           **excitation_parameters(modal_random(mechanism_model(default_rig())))}
    path.write_text(yaml.safe_dump({
        'iso_plant_sim': {'ros__parameters': sim},
        'iso_controller': {'ros__parameters': {'sample_rate_hz': rate, 'design': 'discrete',
                                               **(controller or {})}}}))
    return path


class MonitorProbe(BatchProbe):
    """The batch probe, also taking the monitor's reports and its diagnostics."""

    def __init__(self, context):
        super().__init__(context, name='monitor_probe')
        self.reports, self.warnings = [], []
        self.node.create_subscription(MonitorReport, topics.MONITOR_MODES_TOPIC,
                                      self._on_report, 50)
        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS_TOPIC,
                                      self._on_diagnostics, 50)

    def _on_report(self, msg):
        self.reports.append((time.monotonic(), msg))

    def _on_diagnostics(self, msg):
        for status in msg.status:
            if status.name == MONITOR and status.level == DiagnosticStatus.WARN:
                self.warnings.append((time.monotonic(), status.message))

    def report(self, predicate, timeout, what, since=0.0):
        found = {}

        def done():
            for at, msg in self.reports:
                if at >= since and predicate(msg):
                    found['report'] = (at, msg)
                    return True
            return False
        self.spin_until(done, timeout, what)
        return found['report']


def monitor(ros_process, **values):
    args = [installed_executable('iso_monitor', 'iso_monitor'), '--ros-args']
    for name, value in values.items():
        args += ['-p', f'{name}:={value}']
    return ros_process(args)


def test_the_monitor_agrees_with_iso_analyze_on_a_bag_of_the_session(
        ros_process, rclpy_context, tmp_path):
    seconds = 13.0
    params = session_params(tmp_path / 'sim.yaml', seconds, wait_for_subscribers=3)
    bag = tmp_path / 'session'
    recorder = ros_process([installed_executable('iso_bags', 'iso_record'), str(bag),
                            '--rescan-s', '0.2', '--topics', '/sensor_frame_batch',
                            '/actuator_command_batch'])
    recorder.wait_for_output('iso_record: recording to', timeout=30)
    # 10 s: the window holds 4 Welch segments of 0.5 Hz resolution (4096 samples each)
    monitor(ros_process, window_s=10.0, settle_s=1.0)
    probe = MonitorProbe(rclpy_context)
    try:
        sim = ros_process([installed_executable('iso_plant_sim', 'iso_sim_rig'), '--ros-args',
                           '--params-file', str(params)])
        probe.spin_until(lambda: sim.poll() is not None, 120.0, 'the session to end')
        assert sim.poll() == 0, sim.tail()
        last = int(RATE * seconds) - 1
        _, report = probe.report(lambda m: m.last_sample_index == last and m.valid, 20.0,
                                 'a report on the whole window at the end of the session')
    finally:
        probe.close()
    recorder.popen.send_signal(signal.SIGINT)
    assert recorder.popen.wait(timeout=30) == 0, recorder.tail()
    assert report.window_s == 10.0 and report.first_sample_index == last + 1 - 10 * RATE
    assert report.held_samples == report.missed_samples == report.safe_state_samples == 0

    out = tmp_path / 'analysis'
    analysed = subprocess.run(
        [installed_executable('iso_bags', 'iso_analyze'), str(bag), '--out', str(out),
         '--no-plots', '--params', str(params), '--node', 'iso_controller', '--band-hz', '2', '20',
         '--resolution-hz', '0.5', '--transient-s', str(report.first_sample_index / RATE)],
        capture_output=True, text=True, timeout=120)
    assert analysed.returncode == 0, analysed.stdout + analysed.stderr
    modes = json.loads((out / 'analysis.json').read_text())['sessions'][0]['modes']
    for field, key in (('eta', 'eta'), ('corner_frequency_hz', 'corner_hz'),
                       ('damping_ratio', 'damping_ratio')):
        monitored = np.asarray(getattr(report, field))
        analysed_values = np.array([m[key] for m in modes])
        print(field, monitored.round(4), analysed_values.round(4))
        np.testing.assert_allclose(monitored, analysed_values, rtol=0.01)
    # the figures have an uncertainty, and the session is what the design asks, within it
    assert np.all(np.asarray(report.eta_std) > 0)
    assert not any(report.drifted), report.note


def test_the_monitor_follows_a_corner_change_and_warns_on_an_untold_payload(
        ros_process, rclpy_context, tmp_path):
    window = 10.0
    params = session_params(tmp_path / 'sim.yaml', 0.0, wait_for_subscribers=2)
    monitor(ros_process, window_s=window, settle_s=1.0, min_window_s=window)
    probe = MonitorProbe(rclpy_context)
    try:
        ros_process([installed_executable('iso_plant_sim', 'iso_sim_rig'), '--ros-args',
                     '--params-file', str(params)])
        # past the start (the law fades in on a moving rig, its high-pass rings down)
        _, before = probe.report(lambda m: m.valid and m.first_sample_index >= 3 * RATE,
                                 60.0, 'a steady estimate')
        np.testing.assert_allclose(before.corner_frequency_hz, 5.0, rtol=0.03)
        assert not probe.warnings, probe.warnings[-1]

        (result,) = probe.set_parameters('iso_controller', corner_frequency_hz=7.0)
        assert result.successful, result.reason
        changed = time.monotonic()
        at, after = probe.report(lambda m: m.design_revision == before.design_revision + 1
                                 and m.valid, 60.0, 'an estimate of the new law',
                                 since=changed)
        print(f'new law estimated {at - changed:.2f} s after the change: corner '
              f'{np.round(after.corner_frequency_hz, 3)}')
        assert at - changed <= window + 1.0 + 0.5        # the window, a report, a margin
        np.testing.assert_allclose(after.corner_frequency_hz, 7.0, rtol=0.03)
        assert not probe.warnings, probe.warnings[-1]

        rig = default_rig()
        heavier = SetPayload.Request(
            mass=1.5 * rig.mass, inertia=[float(v) for v in 1.5 * np.ravel(rig.inertia)],
            center_of_mass=Point(x=float(rig.center_of_mass[0]),
                                 y=float(rig.center_of_mass[1]),
                                 z=float(rig.center_of_mass[2])))
        reply = probe.call(SetPayload, '/iso_plant_sim/set_true_payload', heavier)
        assert reply.success, reply.message
        told = time.monotonic()
        probe.spin_until(lambda: probe.warnings, window + 2.0, 'the monitor\'s WARN')
        warned, text = probe.warnings[0]
        print(f'WARN {warned - told:.2f} s after the untold payload change: {text}')
        assert 'from the design' in text
        _, drifted = probe.report(lambda m: any(m.drifted), 10.0, 'a report of the drift',
                                  since=told)
        assert drifted.design_revision == after.design_revision    # no law change told it
    finally:
        probe.close()


def test_the_monitor_reads_the_topic_path_too(ros_process, rclpy_context, tmp_path):
    """iso_plant_sim and iso_controller_node over sensor_frame and actuator_command (no
    batches there): the monitor takes every sample from the per-sample topics."""
    params = session_params(tmp_path / 'sim.yaml', 11.0, wait_for_subscribers=2,
                            controller={'input': 'frame'})
    monitor(ros_process, window_s=10.0, settle_s=1.0)
    probe = MonitorProbe(rclpy_context)
    try:
        ros_process([installed_executable('iso_controller', 'iso_controller_node'),
                     '--ros-args', '--params-file', str(params)])
        sim = ros_process([installed_executable('iso_plant_sim', 'iso_plant_sim'),
                           '--ros-args', '--params-file', str(params),
                           '-p', 'publish_legs:=false', '-p', 'publish_imu:=false'])
        probe.spin_until(lambda: sim.poll() is not None, 180.0, 'the session to end')
        assert sim.poll() == 0, sim.tail()
        _, report = probe.report(lambda m: m.window_s == 10.0, 20.0, 'a whole window')
    finally:
        probe.close()
    print('corner', np.round(report.corner_frequency_hz, 3), 'eta', np.round(report.eta, 3))
    assert report.valid, report.note
    np.testing.assert_allclose(report.corner_frequency_hz, 5.0, rtol=0.05)
    assert not any(report.drifted), report.note
