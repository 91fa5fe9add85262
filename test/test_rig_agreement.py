"""A controller and the rig it commands agree on the sample rate and the rig, or the
controller does not command it (rig_info.py, docs/nodes.md).

Over topics the rig process (iso_plant_sim, iso_daq_bridge) announces what it samples on the
latched `rig_info` topic; a controller that disagrees answers every sample with zero force
and safe_state, and says why in controller/status and /diagnostics. In one process (iso_rig)
a disagreement refuses the start in one line.
"""
from __future__ import annotations

import time

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.qos import QoSProfile, ReliabilityPolicy

from conftest import installed_executable, start_udp_bridge
from loop_probe import LoopProbe

from iso_controller import topics
from iso_controller.rig_info import rig_disagreement
from iso_interfaces.msg import ActuatorCommand, RigInfo

QOS = QoSProfile(depth=topics.SAMPLE_QUEUE_DEPTH, reliability=ReliabilityPolicy.RELIABLE)


def test_rig_disagreement_names_both_sides_and_the_fix():
    info = RigInfo(source='iso_daq_bridge', rig_name='bench_rig', sample_rate_hz=1000.0)
    rate = rig_disagreement(info, 'bench_rig', 10000.0)
    assert '1000 Hz' in rate and '10000 Hz' in rate and 'sample_rate_hz' in rate
    name = rig_disagreement(info, 'default_6ups', 1000.0)
    assert "'bench_rig'" in name and "'default_6ups'" in name and 'rig_file' in name
    assert rig_disagreement(info, 'bench_rig', 1000.0) is None
    unnamed = RigInfo(source='iso_plant_sim', rig_name='', sample_rate_hz=1000.0)
    assert rig_disagreement(unnamed, 'default_6ups', 1000.0) is None


class CommandWatch:
    """Every actuator_command and controller diagnostic the probe sees."""

    def __init__(self, probe: LoopProbe):
        self.commands, self.diagnostics = [], []
        probe.node.create_subscription(ActuatorCommand, topics.ACTUATOR_COMMAND_TOPIC,
                                       self.commands.append, QOS)
        probe.node.create_subscription(
            DiagnosticArray, topics.DIAGNOSTICS_TOPIC,
            lambda m: self.diagnostics.extend(s for s in m.status
                                              if s.name == 'iso_controller: loop'), 50)


def test_a_simulator_at_another_rate_gets_zero_force_and_the_reason(ros_process,
                                                                    rclpy_context):
    probe = LoopProbe(rclpy_context, 1000, sample_rate_hz=1000.0)
    watch = CommandWatch(probe)
    ctl = ros_process([installed_executable('iso_controller', 'iso_controller_node'),
                       '--ros-args', '-p', 'status_rate_hz:=20.0'])    # 10 kHz, its default
    probe.wait_for_publisher(topics.ACTUATOR_COMMAND_TOPIC)
    sim = ros_process([installed_executable('iso_plant_sim', 'iso_plant_sim'), '--ros-args',
                       '-p', 'sample_rate_hz:=1000.0', '-p', 'duration_s:=0.2',
                       '-p', 'wait_for_subscribers:=1', '-p', 'excitation.z.kind:=sine',
                       '-p', 'excitation.z.amplitude:=0.5'])
    probe.spin_until(lambda: sim.poll() is not None, 60.0, 'the simulator to run 200 samples')
    assert sim.poll() == 0, sim.tail()
    probe.spin_until(lambda: probe.status is not None and probe.status.fault, 10.0,
                     'a controller status naming the refusal')
    assert '1000 Hz' in probe.status.fault and '10000 Hz' in probe.status.fault
    assert probe.status.safe_state
    probe.spin_until(lambda: any(d.level == DiagnosticStatus.ERROR for d in watch.diagnostics),
                     10.0, 'diagnostics at ERROR')
    error = next(d for d in watch.diagnostics if d.level == DiagnosticStatus.ERROR)
    assert error.message.startswith('REFUSED, zero force')
    values = {kv.key: kv.value for kv in error.values}
    assert values['rig_check'] == 'refused'
    # Lockstep ran to its end only because every sample was answered, each with zero force.
    assert len(watch.commands) >= 200
    assert all(c.safe_state and not np.any(c.force) for c in watch.commands)
    assert 'refusing to command the rig' in ctl.output()
    assert ctl.poll() is None
    probe.close()


def test_a_bridge_of_another_rig_is_refused_and_one_of_this_rig_is_not(ros_process,
                                                                      rclpy_context):
    probe = LoopProbe(rclpy_context, 10)
    watch = CommandWatch(probe)
    start_udp_bridge(ros_process, '-p', 'sample_rate_hz:=10000.0', '-p', 'rig_name:=bench_rig')
    ros_process([installed_executable('iso_controller', 'iso_controller_node'),
                 '--ros-args', '-p', 'status_rate_hz:=20.0', '-p', 'input:=frame'])
    probe.spin_until(lambda: any(kv.key == 'rig_check' and kv.value == 'refused'
                                 for d in watch.diagnostics for kv in d.values),
                     20.0, "the controller refusing the bridge's rig")
    assert "'bench_rig'" in probe.status.fault and "'default_6ups'" in probe.status.fault
    probe.close()


def test_a_bridge_that_agrees_is_commanded(ros_process, rclpy_context):
    probe = LoopProbe(rclpy_context, 10)
    watch = CommandWatch(probe)
    start_udp_bridge(ros_process, '-p', 'sample_rate_hz:=10000.0',
                     '-p', 'rig_name:=default_6ups')
    ros_process([installed_executable('iso_controller', 'iso_controller_node'),
                 '--ros-args', '-p', 'status_rate_hz:=20.0', '-p', 'input:=frame'])
    probe.spin_until(lambda: any(kv.key == 'rig_check' and kv.value == 'agrees'
                                 for d in watch.diagnostics for kv in d.values),
                     20.0, 'the controller accepting the bridge')
    assert not probe.status.fault
    probe.close()


def test_iso_rig_refuses_to_start_for_another_rig_in_one_line(ros_process, tmp_path):
    params = tmp_path / 'rig.yaml'
    params.write_text(yaml.safe_dump({
        'iso_controller': {'ros__parameters': {'sample_rate_hz': 10000.0}},
        'iso_daq_bridge': {'ros__parameters': {'sample_rate_hz': 10000.0, 'udp_port': 0,
                                               'rig_name': 'bench_rig'}}}))
    rig = ros_process([installed_executable('iso_daq_bridge', 'iso_rig'), '--ros-args',
                       '--params-file', str(params)])
    assert rig.popen.wait(timeout=30) == 2
    out = rig.output()
    assert 'cannot start' in out and "'bench_rig'" in out and 'rig_file' in out
    assert 'Traceback' not in out


def _announcements(context, start, timeout_s=30.0):
    """The rig_info messages (latched) a probe gets from the process start() starts."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from iso_controller.rig_info import RIG_INFO_QOS

    node = rclpy.create_node('rig_info_probe', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    got = []
    node.create_subscription(RigInfo, topics.RIG_INFO_TOPIC, got.append, RIG_INFO_QOS)
    try:
        proc = start()
        deadline = time.monotonic() + timeout_s
        while not got and proc.poll() is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
    finally:
        executor.shutdown()
        node.destroy_node()
    return got, proc


#: (package, executable, params file sections, the announcement expected) of the two
#: in-process rigs.
IN_PROCESS_RIGS = [
    ('iso_daq_bridge', 'iso_rig',
     {'iso_controller': {'sample_rate_hz': 2000.0},
      'iso_daq_bridge': {'sample_rate_hz': 2000.0, 'udp_port': 0, 'rig_name': 'default_6ups'}},
     ('iso_daq_bridge', 'default_6ups', 2000.0)),
    ('iso_plant_sim', 'iso_sim_rig',
     {'iso_plant_sim': {'sample_rate_hz': 2000.0, 'clock_mode': 'realtime', 'duration_s': 5.0},
      'iso_controller': {'sample_rate_hz': 2000.0, 'loop_delay_samples': 1,
                         'force_limit_n': 50.0}},
     ('iso_plant_sim', '', 2000.0)),
]


@pytest.mark.parametrize('package, executable, sections, expected', IN_PROCESS_RIGS,
                         ids=[r[1] for r in IN_PROCESS_RIGS])
def test_the_in_process_rigs_announce_what_they_sample(ros_process, rclpy_context, tmp_path,
                                                       package, executable, sections,
                                                       expected):
    """rig_info on every path: iso_rig says its rig's name and rate (from its bridge node),
    iso_sim_rig its rate, as the two-process rig and simulator do."""
    params = tmp_path / 'params.yaml'
    params.write_text(yaml.safe_dump({node: {'ros__parameters': values}
                                      for node, values in sections.items()}))
    got, proc = _announcements(rclpy_context, lambda: ros_process(
        [installed_executable(package, executable), '--ros-args', '--params-file',
         str(params)]))
    assert got, proc.tail()
    assert (got[0].source, got[0].rig_name, got[0].sample_rate_hz) == expected
