"""Faults over real topics (docs/safety.md): bad sensor messages, a dead force sensor, abuse
of parameters and services, a controller killed and restarted. Real nodes in their own
processes; the test process plays the rig where it must craft bad messages.
"""
from __future__ import annotations

import math
import os
import signal

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Point, WrenchStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger

from conftest import installed_executable
from loop_probe import LoopProbe

from iso_controller import topics
from iso_controller.core.rig import default_rig, default_rig_path
from iso_interfaces.msg import ActuatorCommand, SensorFrame
from iso_interfaces.srv import SetPayload

QOS = QoSProfile(depth=topics.SAMPLE_QUEUE_DEPTH, reliability=ReliabilityPolicy.RELIABLE)
PERIOD_NS = 100_000


class FakeRig:
    """Publishes crafted leg messages and keeps every command and diagnostic it gets."""

    def __init__(self, probe: LoopProbe):
        node = probe.node
        self.probe = probe
        self.pubs = [node.create_publisher(WrenchStamped, t, QOS) for t in topics.LEG_FORCE_TOPICS]
        self.commands = {}
        self.diagnostics = []
        node.create_subscription(ActuatorCommand, topics.ACTUATOR_COMMAND_TOPIC,
                                 self._on_command, QOS)
        node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS_TOPIC,
                                 lambda m: self.diagnostics.extend(m.status), 50)

    def _on_command(self, msg):
        stamp = topics.stamp_to_ns(msg.header.stamp)
        self.commands.setdefault(stamp, []).append((np.array(msg.force), msg.safe_state))

    def send(self, index, forces, frames=None, legs=range(6)):
        stamp_ns = index * PERIOD_NS
        for leg in legs:
            msg = WrenchStamped()
            topics.set_stamp(msg.header.stamp, stamp_ns)
            msg.header.frame_id = topics.LEG_FRAMES[leg] if frames is None else frames[leg]
            msg.wrench.force.z = float(forces[leg])
            self.pubs[leg].publish(msg)
        return stamp_ns

    def answer(self, stamp_ns, timeout=5.0):
        self.probe.spin_until(lambda: stamp_ns in self.commands, timeout,
                              f'an answer to stamp {stamp_ns}')
        return self.commands[stamp_ns][-1]

    def controller_levels(self):
        return [s.level for s in self.diagnostics if s.name == 'iso_controller: loop']


@pytest.fixture
def controller(ros_process):
    def start(*args):
        return ros_process([installed_executable('iso_controller', 'iso_controller_node'),
                            '--ros-args', *args])
    return start


def test_bad_sensor_messages_are_counted_and_never_give_a_nan_command(
        controller, rclpy_context):
    probe = LoopProbe(rclpy_context, 10)
    rig = FakeRig(probe)
    ctl = controller('-p', 'status_rate_hz:=20.0')
    probe.wait_for_publisher(topics.ACTUATOR_COMMAND_TOPIC)
    probe.spin_until(lambda: all(p.get_subscription_count() for p in rig.pubs), 20.0,
                     'the controller subscribing the legs')
    probe.spin_for(0.5)
    rng = np.random.default_rng(4)
    good = lambda: rng.standard_normal(6)              # noqa: E731
    answers = [rig.answer(rig.send(n, good())) for n in range(5)]
    assert all(not safe and np.all(np.isfinite(f)) for f, safe in answers)

    nan = good()
    nan[2] = math.nan
    held, safe = rig.answer(rig.send(5, nan))           # NaN on leg 3: hold
    assert not safe and np.array_equal(held, answers[-1][0])
    frames = list(topics.LEG_FRAMES)
    frames[4] = 'wrong_frame'
    held2, _ = rig.answer(rig.send(6, good(), frames))  # wrong frame_id on leg 5: hold
    assert np.array_equal(held2, held)
    fresh, _ = rig.answer(rig.send(7, good()))
    assert np.all(np.isfinite(fresh)) and not np.array_equal(fresh, held)
    # a resend of the last sample is answered again, with the same command
    rig.send(7, good())
    probe.spin_until(lambda: len(rig.commands[7 * PERIOD_NS]) >= 2, 5.0, 'a second answer')
    assert np.array_equal(rig.commands[7 * PERIOD_NS][1][0], fresh)
    # out of order: dropped, not answered
    rig.send(3, good())
    # a leg missing (leg 2 never reports sample 8): finalised by sample 10, answered by hold
    rig.send(8, good(), legs=[0, 2, 3, 4, 5])
    rig.answer(rig.send(10, good()))
    assert np.array_equal(rig.answer(8 * PERIOD_NS)[0], fresh)
    probe.spin_for(0.3)
    assert len(rig.commands[3 * PERIOD_NS]) == 1            # the original answer only

    for forces, _ in (c for answers_ in rig.commands.values() for c in answers_):
        assert np.all(np.isfinite(forces))
    probe.spin_until(lambda: DiagnosticStatus.WARN in rig.controller_levels(), 5.0,
                     'diagnostics at WARN')
    warn = [s for s in rig.diagnostics if s.level == DiagnosticStatus.WARN][0]
    assert 'invalid sensor values' in warn.message
    values = {kv.key: kv.value for kv in rig.diagnostics[-1].values}
    assert int(values['rejected']) == 2 and int(values['out_of_order']) == 6
    assert int(values['incomplete']) == 1 and int(values['faulty']) == 2
    assert ctl.poll() is None
    probe.close()


def lockstep_pair(ros_process, probe, sim_args=(), controller_args=()):
    ctl = ros_process([installed_executable('iso_controller', 'iso_controller_node'),
                       '--ros-args', '-p', 'status_rate_hz:=20.0', *controller_args])
    probe.wait_for_publisher(topics.ACTUATOR_COMMAND_TOPIC)
    sim = ros_process([installed_executable('iso_plant_sim', 'iso_plant_sim'), '--ros-args',
                       '-p', 'wait_for_subscribers:=1', '-p', 'excitation.z.kind:=sine',
                       '-p', 'excitation.z.amplitude:=0.2', '-p', 'excitation.z.frequency_hz:=7.0',
                       *sim_args])
    return ctl, sim


def test_sensor_dropout_zeroes_the_actuators_then_resumes_without_a_jump(
        ros_process, rclpy_context):
    probe = LoopProbe(rclpy_context, 200_000)
    diagnostics = []
    probe.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS_TOPIC,
                                   lambda m: diagnostics.extend(m.status), 50)
    ctl, sim = lockstep_pair(ros_process, probe, ['-p', 'resend_timeout_s:=0.005'],
                             ['-p', 'dropout_samples:=10', '-p', 'recovery_samples:=10'])
    probe.wait_for_sample(3000)
    (result,) = probe.set_parameters('iso_plant_sim', drop_legs=[3])
    assert result.successful, result.reason
    cut = probe.last_index
    probe.spin_until(lambda: probe.status is not None and probe.status.safe_state, 30.0,
                     'the controller to report a fault')
    assert 'leg 3' in probe.status.fault
    probe.spin_until(lambda: any(s.level == DiagnosticStatus.ERROR for s in diagnostics
                                 if s.name == 'iso_controller: loop'), 10.0, 'ERROR')
    # within dropout_samples (+ the samples in flight) the applied force is zero
    probe.spin_for(0.5)
    faulted = probe.last_index - 1
    zeros = [i for i in range(cut, faulted + 1) if np.all(probe.command[i] == 0.0)]
    assert zeros, (cut, faulted, probe.command[cut:faulted + 1].tolist()[:30])
    zero_from = zeros[0]
    assert zero_from - cut <= 10 + 2, (cut, zero_from)
    assert np.all(probe.command[zero_from:faulted] == 0.0)
    (result,) = probe.set_parameters('iso_plant_sim', drop_legs=[0])
    assert result.successful
    back = probe.last_index
    probe.spin_until(lambda: probe.status is not None and not probe.status.safe_state, 30.0,
                     'recovery')
    probe.wait_for_sample(back + 3000)
    resumed = probe.command[back:back + 3000]
    assert not np.isnan(resumed).any()
    first = next(i for i in range(len(resumed)) if np.any(resumed[i] != 0.0))
    assert first > 0 and np.all(resumed[first - 1] == 0.0)
    # it rises from zero: no step of more than a few % of what it then commands
    rise = resumed[first - 1:]
    steps = np.abs(np.diff(rise, axis=0)).max()
    assert steps < 0.05 * np.abs(rise).max(), (steps, np.abs(rise).max())
    assert np.abs(resumed[-500:]).max() > 0.3 * np.abs(probe.command[2000:cut]).max()
    assert ctl.poll() is None and sim.poll() is None
    probe.close()


def test_parameter_and_service_abuse_is_refused_and_the_loop_runs_on(
        ros_process, rclpy_context, tmp_path):
    probe = LoopProbe(rclpy_context, 200_000)
    ctl, sim = lockstep_pair(ros_process, probe)
    probe.wait_for_sample(500)
    for name, value in (('eta', -0.5), ('eta', 1e9), ('eta', math.nan),
                        ('corner_frequency_hz', 0.0), ('corner_frequency_hz', 1e9),
                        ('damping_ratio', -1.0), ('damping_ratio', math.inf),
                        ('damping_ratio', 1e9), ('sample_rate_hz', 5000.0),
                        ('mode', 'turbo'), ('lowpass_hz', 6000.0)):
        (result,) = probe.set_parameters('iso_controller', **{name: value})
        assert not result.successful and result.reason, (name, value)
    assert probe.get_parameters('iso_controller', 'eta', 'corner_frequency_hz',
                                'damping_ratio', 'mode') == [0.5, 5.0, 1.0, 'isotropic']

    client = probe.node.create_client(SetPayload, '/iso_controller/set_payload')
    rig = default_rig()
    probe.spin_until(lambda: probe.status is not None, 10.0, 'status')
    before = np.array(probe.status.natural_frequencies_hz)

    def payload(mass=rig.mass, com=rig.center_of_mass, inertia=rig.inertia):
        request = SetPayload.Request()
        request.mass = float(mass)
        request.center_of_mass = Point(x=float(com[0]), y=float(com[1]), z=float(com[2]))
        request.inertia = [float(v) for v in np.asarray(inertia).ravel()]
        return probe.call(client, request)

    for reply, words in ((payload(mass=-1.0), 'mass'), (payload(mass=math.nan), 'mass'),
                         (payload(inertia=np.diag([0.2, 0.2, -0.5])), 'inertia'),
                         (payload(inertia=np.diag([0.1, 0.1, 5.0])), 'inertia'),
                         (payload(com=[5.0, 0.0, 0.078]), 'center')):
        assert not reply.success and 'kept' in reply.message, reply.message
        assert words in reply.message.lower(), reply.message
    # a rig file with a singular geometry: all legs vertical (no stiffness against sideways)
    data = yaml.safe_load(default_rig_path().read_text())
    legs = data['legs']
    legs['payload_joints'] = [[p[0], p[1], legs['payload_joints'][0][2]]
                              for p in legs['base_joints']]
    bad = tmp_path / 'singular_rig.yaml'
    bad.write_text(yaml.safe_dump(data))
    (result,) = probe.set_parameters('iso_controller', rig_file=str(bad))
    assert not result.successful and result.reason
    reload = probe.node.create_client(Trigger, '/iso_controller/reload_rig')
    assert probe.call(reload, Trigger.Request()).success        # the file in use is fine
    # The loop goes on: 100 more samples (waited for, not timed: a reload rebuilds the law,
    # which a loaded machine may take over a second to do while the lockstep loop waits).
    before_index = probe.last_index
    probe.spin_until(lambda: probe.last_index > before_index + 100, 60.0,
                     'the loop to go on after the reload')
    probe.spin_for(0.3)
    np.testing.assert_array_equal(probe.status.natural_frequencies_hz, before)
    assert not probe.status.safe_state
    assert ctl.poll() is None and sim.poll() is None
    probe.close()


def _zero_run(applied) -> int:
    """Samples at the end of `applied` (index, force) with zero force on every leg."""
    run = 0
    for _, force in reversed(applied):
        if np.any(force != 0.0):
            break
        run += 1
    return run


def test_killed_controller_zeroes_the_actuators_and_a_restart_resumes(
        ros_process, private_domain):
    """Free-running at 1 kHz: SIGKILL the controller, the simulator's watchdog holds zero
    force within its time; a new controller takes the loop back, fading in. (On a domain of
    its own: the killed participant haunts discovery for a while.)"""
    _, context, env = private_domain
    probe = LoopProbe(context, 1, sample_rate_hz=1000.0)
    applied = []
    probe.node.create_subscription(
        SensorFrame, topics.SENSOR_FRAME_TOPIC,
        lambda m: applied.append((m.sample_index, np.array(m.applied_force))), QOS)
    # A force limit, as config/sim_realtime.yaml has: free-running over DDS a loaded
    # machine delays and drops commands, the loop then gets more delay than designed and
    # can run past fault_force_n, whose fault latches (zero until reset): bounded instead.
    controller_args = ['--ros-args', '-p', 'sample_rate_hz:=1000.0', '-p', 'lowpass_hz:=300.0',
                       '-p', 'loop_delay_samples:=1', '-p', 'input:=frame',
                       '-p', 'mode:=decentralized', '-p', 'force_limit_n:=50.0']
    exe = installed_executable('iso_controller', 'iso_controller_node')
    ctl = ros_process([exe, *controller_args], env=env)
    probe.wait_for_publisher(topics.ACTUATOR_COMMAND_TOPIC)
    ros_process([installed_executable('iso_plant_sim', 'iso_plant_sim'), '--ros-args',
                 '-p', 'clock_mode:=realtime', '-p', 'sample_rate_hz:=1000.0',
                 '-p', 'command_watchdog_samples:=50', '-p', 'wait_for_subscribers:=2',
                 '-p', 'excitation.z.kind:=sine', '-p', 'excitation.z.amplitude:=0.5',
                 '-p', 'excitation.z.frequency_hz:=20.0'], env=env)
    probe.spin_until(lambda: len(applied) > 1500, 30.0, '1.5 s of samples')
    # The loop is closed: the newest sample carries a command. Free-running on a loaded
    # machine the controller can miss a stretch of ticks and the watchdog holds zero
    # meanwhile, so this waits for a commanded sample, and the kill follows it without a
    # spin in between (so the newest sample the probe has is that commanded one).
    probe.spin_until(lambda: np.abs(applied[-1][1]).max() > 0.0, 60.0,
                     'a sample with a command applied (the loop closed)')
    os.killpg(ctl.pid, signal.SIGKILL)
    killed_at = applied[-1][0]
    probe.spin_until(lambda: applied[-1][0] > killed_at + 1000, 30.0, '1 s more')
    # The probe lags the simulator, so samples after killed_at can predate the kill, and a
    # loaded machine can stall the controller past the watchdog before the kill, zero, then
    # command again (a CI run saw 8.53 N after such an early zero). What the kill must give
    # is: the last command held for the watchdog's 50 samples at most (+ 1: the sample it
    # arrived for), then zero from there on (a command in flight at the kill may land once,
    # and is then that last command). Counted in the simulator's samples.
    probe.spin_until(lambda: _zero_run(applied) >= 500, 30.0,
                     '500 zero samples in a row (the commands stop, the watchdog zeroes)')
    by_index = dict(applied)
    last_command = [i for i, f in applied if np.any(f != 0.0)][-1]     # >= killed_at
    held = 0
    while last_command - held in by_index and \
            np.array_equal(by_index[last_command - held], by_index[last_command]):
        held += 1
    assert 1 <= held <= 50 + 1, (killed_at, last_command, held)
    ros_process([exe, *controller_args], env=env)
    restarted_at = applied[-1][0]
    probe.spin_until(lambda: any(i > restarted_at and np.any(f != 0.0) for i, f in applied),
                     30.0, 'the new controller to take over')
    probe.close()
