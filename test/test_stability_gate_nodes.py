"""The stability gate and latched faults over real parameters, services and topics
(docs/safety.md): iso_sim_rig in lockstep, driven by this test as a user would with
`ros2 param set` and `ros2 service call`.
"""
from __future__ import annotations

import re

import yaml
from std_srvs.srv import Trigger

from conftest import installed_executable
from loop_probe import LoopProbe


def sim_rig(ros_process, tmp_path, controller=None):
    file = tmp_path / 'sim_rig.yaml'
    file.write_text(yaml.safe_dump({
        'iso_plant_sim': {'ros__parameters': {
            'clock_mode': 'lockstep', 'wait_for_subscribers': 0,
            'excitation.z.kind': 'sine', 'excitation.z.amplitude': 0.2,
            'excitation.z.frequency_hz': 7.0}},
        'iso_controller': {'ros__parameters': {'status_rate_hz': 20.0, **(controller or {})}}}))
    return ros_process([installed_executable('iso_plant_sim', 'iso_sim_rig'), '--ros-args',
                        '--params-file', str(file)])


def samples_after(probe, count, what):
    """Wait for `count` more loop samples (controller/status), return the status then."""
    probe.spin_until(lambda: probe.status is not None, 30.0, 'status')
    start = probe.status.samples
    probe.spin_until(lambda: probe.status.samples >= start + count, 60.0, what)
    return probe.status


def resumes_without_a_new_fault(probe, sim):
    """The fault ends, and 2 s of the loop later there is none."""
    probe.spin_until(lambda: not probe.status.safe_state, 30.0, 'the resume')
    status = samples_after(probe, 20000, '2 s after the fault was cleared')
    assert not status.safe_state and status.fault == ''
    assert sim.poll() is None, sim.tail()


def test_an_unstable_damping_ratio_is_refused_with_the_nearest_value_that_passes(
        ros_process, rclpy_context, tmp_path):
    sim = sim_rig(ros_process, tmp_path)
    probe = LoopProbe(rclpy_context, 1000)
    try:
        samples_after(probe, 2000, 'the loop to run')
        (result,) = probe.set_parameters('iso_controller', damping_ratio=0.001)
        assert not result.successful
        assert 'stability gate' in result.reason and 'running law is kept' in result.reason, \
            result.reason
        nearest = re.search(r'nearest value that passes is damping_ratio = ([0-9.e+-]+)',
                            result.reason)
        assert nearest, result.reason
        value = float(nearest.group(1))
        assert 0.001 < value < 1.0
        assert probe.get_parameters('iso_controller', 'damping_ratio') == [1.0]
        # The value it names is accepted, and the loop runs on it without a fault.
        (result,) = probe.set_parameters('iso_controller', damping_ratio=value)
        assert result.successful, result.reason
        status = samples_after(probe, 20000, '2 s on the accepted value')
        assert not status.safe_state and status.fault == '', status.fault
        # Just below it is refused.
        (result,) = probe.set_parameters('iso_controller', damping_ratio=0.9 * value)
        assert not result.successful and 'stability gate' in result.reason
        assert sim.poll() is None, sim.tail()
    finally:
        probe.close()


def test_a_command_fault_stays_latched_until_reset(ros_process, rclpy_context, tmp_path):
    """A command beyond fault_force_n (here set below what the law asks for, so the law
    trips it at once) latches: zero force for as long as it takes, no resume by itself;
    ~/reset_fault clears it, and after the cause is gone the loop runs without a new fault."""
    sim = sim_rig(ros_process, tmp_path)
    probe = LoopProbe(rclpy_context, 1000)
    reset = probe.node.create_client(Trigger, '/iso_controller/reset_fault')
    try:
        samples_after(probe, 2000, 'the loop to run')
        reply = probe.call(reset, Trigger.Request())
        assert not reply.success and 'no fault' in reply.message
        (result,) = probe.set_parameters('iso_controller', fault_force_n=1e-3)
        assert result.successful, result.reason
        probe.spin_until(lambda: probe.status.safe_state, 30.0, 'the fault')
        assert 'latched' in probe.status.fault and '~/reset_fault' in probe.status.fault
        # Far longer than recovery_samples (10): still in fault, the same one.
        status = samples_after(probe, 20000, '2 s in fault')
        assert status.safe_state and 'fault_force_n' in status.fault
        (result,) = probe.set_parameters('iso_controller', fault_force_n=10000.0)
        assert result.successful
        status = samples_after(probe, 5000, 'a supervisor change alone')
        assert status.safe_state, 'a supervisor parameter must not clear the fault'
        reply = probe.call(reset, Trigger.Request())
        assert reply.success and 'fault_force_n' in reply.message, reply.message
        resumes_without_a_new_fault(probe, sim)
    finally:
        probe.close()


def test_a_law_change_that_passes_the_gate_clears_a_latched_fault(
        ros_process, rclpy_context, tmp_path):
    sim = sim_rig(ros_process, tmp_path, {'fault_force_n': 1e-3})
    probe = LoopProbe(rclpy_context, 1000)
    try:
        probe.spin_until(lambda: probe.status is not None and probe.status.safe_state, 60.0,
                         'the fault')
        (result,) = probe.set_parameters('iso_controller', fault_force_n=10000.0)
        assert result.successful
        assert samples_after(probe, 5000, 'the fault to stay').safe_state
        (result,) = probe.set_parameters('iso_controller', corner_frequency_hz=6.0)
        assert result.successful, result.reason
        resumes_without_a_new_fault(probe, sim)
    finally:
        probe.close()
