"""iso_rig: the bridge and the controller in one ROS process, the loop in a process of its own,
against iso_rig_emulator over real UDP on 127.0.0.1, DDS on loopback around it.

  * lockstep: the loop's commands equal an offline run of the same engine and controller
    on the frames the emulator sent (1e-9), and every sample reaches the batch topics;
  * free-running: the emulator on its own schedule, the paper's design; what holds at any
    load: every sample is answered or counted as missed, none unaccounted, the loop stays
    bounded, and the bag iso_record wrote holds every sample the loop saw;
  * live changes: a parameter and a payload reach the loop without a bump, a refused value
    keeps the old law;
  * process death: SIGKILL the loop process and the emulator's own watchdog zeroes its
    outputs while the host says so at ERROR; SIGKILL the host and the loop process stops,
    its final SAFE zeroing the outputs.
"""
from __future__ import annotations

import json
import os
import re
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from batch_probe import BatchProbe
from conftest import assert_process_ends, installed_executable, start_udp_bridge

from iso_bags import open_bag, read_actuator_commands, read_sensor_frames
from iso_controller.core.mechanism import mechanism_model
from iso_controller.core.rig import default_rig
from iso_controller.core.settings import ControllerSettings, start_controller
from iso_daq_bridge import protocol
from iso_daq_bridge.bridge_core import BridgeConfig, BridgeEngine
from iso_daq_bridge.bridge_node import default_calibration_path
from iso_daq_bridge.calibration import load_calibration
from iso_interfaces.srv import SetPayload

EMULATOR = ('iso_daq_bridge', 'iso_rig_emulator')
RIG = ('iso_daq_bridge', 'iso_rig')


def write_params(path, controller: dict, bridge: dict):
    import yaml
    path.write_text(yaml.safe_dump({'iso_controller': {'ros__parameters': controller},
                                    'iso_daq_bridge': {'ros__parameters': bridge}}))
    return path


def start_rig(ros_process, tmp_path, rate, controller=None, bridge=None, env=None):
    params = write_params(tmp_path / 'rig.yaml',
                          {'sample_rate_hz': rate, **(controller or {})},
                          {'sample_rate_hz': rate, **(bridge or {})})
    return start_udp_bridge(ros_process, '--params-file', str(params), executable=RIG,
                            env=env)


def start_emulator(ros_process, port, *args, env=None):
    proc = ros_process([installed_executable(*EMULATOR), '--bridge-port', str(port), *args],
                       env=env)
    proc.wait_for_output('iso_rig_emulator:', timeout=20)
    return proc


# -- lockstep --------------------------------------------------------------------------------
LOCK_RATE = 10000.0
LOCK_SAMPLES = 3000


@pytest.mark.parametrize('loop_process', [True, False], ids=['loop_process', 'thread'])
def test_lockstep_in_process_equals_the_offline_engine_and_controller(
        ros_process, rclpy_context, tmp_path, loop_process):
    """In the loop process (the default) and in a thread of the ROS process alike."""
    bridge_config = {'stamp_source': 'sequence', 'bias_window_samples': 0,
                     'command_timeout_s': 0.0, 'loop.process': loop_process}
    rig, port = start_rig(ros_process, tmp_path, LOCK_RATE,
                          controller={'loop_delay_samples': 0}, bridge=bridge_config)
    probe = BatchProbe(rclpy_context)
    try:
        probe.wait_for_publisher()
        log = tmp_path / 'emulator.npz'
        emulator = start_emulator(ros_process, port, '--mode', 'lockstep', '--rate-hz',
                                  str(LOCK_RATE), '--samples', str(LOCK_SAMPLES),
                                  '--excitation', 'random', '--amplitude', '0.05',
                                  '--start-hz', '1', '--end-hz', '300', '--log', str(log))
        # keep taking the batches while the emulator runs (a probe that does not spin
        # drops the oldest once its history is full)
        probe.spin_until(lambda: emulator.poll() is not None, 120.0, 'the emulator')
        assert emulator.poll() == 0, emulator.tail()
        probe.spin_until(lambda: probe.samples() >= LOCK_SAMPLES, 20.0, 'every sample')
        got = probe.arrays()
    finally:
        probe.close()
    assert rig.poll() is None, rig.tail()
    np.testing.assert_array_equal(got['index'], np.arange(LOCK_SAMPLES))
    np.testing.assert_array_equal(got['frame_index'], np.arange(LOCK_SAMPLES))

    record = np.load(log)
    assert record['answered'].all() and not record['flags'].any()
    # Offline: the same engine and controller on the very frames the emulator sent.
    calibration = load_calibration(default_calibration_path())
    engine = BridgeEngine(calibration, BridgeConfig(sample_rate_hz=LOCK_RATE, bias_window=0,
                                                    stamp_source='sequence',
                                                    command_timeout_s=0.0))
    controller = start_controller(mechanism_model(default_rig()),
                                  ControllerSettings(sample_rate_hz=LOCK_RATE))
    volts = np.empty((LOCK_SAMPLES, calibration.output_count))
    commands = np.empty((LOCK_SAMPLES, 6))
    held = np.zeros(calibration.output_count)       # the target's read-back (protocol v2)
    for n in range(LOCK_SAMPLES):
        frame = protocol.SensorFrame(n, n * 100_000, record['raw'][n].astype(float), 1,
                                     protocol.FLAG_LOCKSTEP, held, 2)
        held = record['applied_v'][n].astype(np.float32).astype(float)
        sample, _ = engine.on_sensor(frame, 0, 0.0)
        commands[n] = controller.step(sample.leg_force, sample.applied_force)
        out, = engine.answer(1, n, commands[n], False)
        volts[n] = out.volts.astype(np.float32)
    scale = np.max(np.abs(volts))
    assert np.max(np.abs(record['applied_v'] - volts)) / scale < 1e-9
    assert np.max(np.abs(got['command'] - commands)) / np.max(np.abs(commands)) < 1e-9


@pytest.mark.parametrize('version', [1, 2])
def test_both_protocol_versions_close_the_loop_and_v2_reads_the_outputs_back(
        ros_process, tmp_path, version):
    summary_file = tmp_path / 'rig_summary.json'
    rig, port = start_rig(ros_process, tmp_path, 2000.0,
                          controller={'loop_delay_samples': 0},
                          bridge={'bias_window_samples': 10, 'command_timeout_s': 0.0,
                                  'loop.summary_file': str(summary_file)})
    emulator = start_emulator(ros_process, port, '--mode', 'lockstep', '--rate-hz', '2000',
                              '--samples', '500', '--excitation', 'sine', '--amplitude',
                              '0.1', '--protocol-version', str(version))
    assert emulator.popen.wait(timeout=60) == 0, emulator.tail()
    assert rig.stop() == 0, rig.tail()
    bridge = json.loads(summary_file.read_text())['bridge']
    assert bridge['protocol_version'] == version
    assert bridge['samples_published'] == 490 and bridge['commands_applied'] == 490
    # v2: every published sample's applied force is the target's read-back; v1: inferred
    assert bridge['readback_samples'] == (500 if version == 2 else 0)


# -- free-running ----------------------------------------------------------------------------
FREE_RATE = 2000.0
FREE_SAMPLES = 8000          # 4 s
FORCE_LIMIT = 50.0


def start_free_running_rig(ros_process, tmp_path):
    """iso_rig at FREE_RATE, the paper's design with one sample of delay and FORCE_LIMIT,
    a 200-sample bias window; (process, port, its loop summary file)."""
    summary_file = tmp_path / 'rig_summary.json'
    rig, port = start_rig(
        ros_process, tmp_path, FREE_RATE,
        controller={'loop_delay_samples': 1, 'force_limit_n': FORCE_LIMIT},
        bridge={'bias_window_samples': 200, 'loop.summary_file': str(summary_file)})
    return rig, port, summary_file


def test_free_running_in_process_accounts_for_every_sample(ros_process, tmp_path):
    rig, port, summary_file = start_free_running_rig(ros_process, tmp_path)
    bag = tmp_path / 'session'
    recorder = ros_process([installed_executable('iso_bags', 'iso_record'), str(bag),
                            '--rescan-s', '0.2'])
    for topic in ('sensor_frame_batch', 'actuator_command_batch'):
        recorder.wait_for_output(f'subscribed /{topic}', timeout=30)
    time.sleep(1.5)                                   # matching completes after discovery
    stats = tmp_path / 'emulator.json'
    emulator = start_emulator(ros_process, port, '--mode', 'realtime', '--rate-hz',
                              str(FREE_RATE), '--samples', str(FREE_SAMPLES),
                              '--excitation', 'sweep', '--amplitude', '0.1', '--end-hz',
                              '400', '--stats-json', str(stats))
    assert emulator.popen.wait(timeout=60) == 0, emulator.tail()
    time.sleep(0.5)
    assert rig.stop() == 0, rig.tail()
    assert recorder.stop() == 0, recorder.tail()

    summary = json.loads(summary_file.read_text())
    target = json.loads(stats.read_text())
    # The loop: every sample it saw answered, or counted as missed, or already answered by
    # the bridge (its watchdog zeroes a sample more than watchdog_samples after the last
    # commanded one, and one answer per sample: the loop's then goes unsent, counted stale);
    # nothing lost to ROS.
    assert summary['samples'] == (summary['answered'] + summary['missed']
                                  + summary['write_failures'])
    assert summary['write_failures'] <= summary['bridge']['commands_stale']
    assert summary['samples'] >= FREE_SAMPLES - 200 - summary['bridge']['missing_samples'] - 5
    assert summary['records_lost'] == 0
    # The target: every sample it took answered within its period or counted missing.
    assert target['samples'] == FREE_SAMPLES
    assert target['answered_within_period'] + target['missing'] == target['samples']
    # The bag holds every sample the loop saw, in order, and the loop stayed bounded.
    with open_bag(bag) as session:
        frames, commands = read_sensor_frames(session), read_actuator_commands(session)
    assert len(commands.force) == summary['samples'] == len(frames.leg_force)
    index = np.asarray(commands.sample_index, dtype=np.int64)
    np.testing.assert_array_equal(np.diff(index), 1)
    assert np.all(np.isfinite(commands.force))
    assert np.max(np.abs(commands.force)) <= FORCE_LIMIT + 1e-9
    assert np.all(np.isfinite(frames.payload_accel))
    assert np.max(np.abs(frames.payload_accel[:, :3])) < 100.0      # m/s^2: no divergence


#: Samples from SIGCONT after a 100 ms stop of iso_rig (200 frames waiting at 2 kHz) to the
#: first answer within the period again. Quiet: a few; the bound leaves room for two CPU hogs
#: (the loop drains the socket, runs the law over the backlog in one propagation and
#: answers the newest: it must not stay behind).
RECOVERY_BOUND_SAMPLES = 200


def test_a_stopped_loop_catches_up_within_a_bound_in_samples(ros_process, tmp_path):
    rig, port, summary_file = start_free_running_rig(ros_process, tmp_path)
    log = tmp_path / 'emulator.npz'
    emulator = start_emulator(ros_process, port, '--mode', 'realtime', '--rate-hz',
                              str(FREE_RATE), '--samples', str(FREE_SAMPLES),
                              '--excitation', 'sine', '--frequency-hz', '10', '--log', str(log))
    time.sleep(2.0)                                   # half-way through the 4 s run
    assert rig.signal_group(signal.SIGSTOP)
    time.sleep(0.1)
    assert rig.signal_group(signal.SIGCONT)
    continued_ns = time.perf_counter_ns()             # the emulator's send_ns clock
    assert emulator.popen.wait(timeout=60) == 0, emulator.tail()
    time.sleep(0.5)
    assert rig.stop() == 0, rig.tail()
    summary = json.loads(summary_file.read_text())
    assert summary['samples'] == (summary['answered'] + summary['missed']
                                  + summary['write_failures'])
    record = np.load(log)
    sent, answered = record['send_ns'], record['answered']
    first_after = int(np.flatnonzero(sent >= continued_ns)[0])
    assert not answered[first_after - 150:first_after - 10].any(), 'the loop was not stopped'
    again = np.flatnonzero(answered[first_after:])
    assert again.size, 'the loop never answered within the period again'
    recovery = int(again[0])
    print(f'recovery: {recovery} samples after SIGCONT; the last 1000 samples '
          f'{answered[-1000:].mean():.3f} within the period')
    assert recovery <= RECOVERY_BOUND_SAMPLES


# -- live changes ----------------------------------------------------------------------------
def test_live_changes_reach_the_loop_without_a_bump(ros_process, rclpy_context, tmp_path):
    rate, samples = 5000.0, 25000
    summary_file = tmp_path / 'rig_summary.json'
    rig, port = start_rig(ros_process, tmp_path, rate, controller={'loop_delay_samples': 0},
                          bridge={'stamp_source': 'sequence', 'bias_window_samples': 0,
                                  'command_timeout_s': 0.0,
                                  'loop.summary_file': str(summary_file)})
    probe = BatchProbe(rclpy_context)
    try:
        probe.wait_for_publisher()
        emulator = start_emulator(ros_process, port, '--mode', 'lockstep', '--rate-hz',
                                  str(rate), '--samples', str(samples), '--excitation',
                                  'sine', '--frequency-hz', '8', '--amplitude', '0.2')
        probe.spin_until(lambda: probe.samples() > 3000, 60.0, 'the loop running')
        refused = probe.set_parameters('iso_controller', eta=1.5)
        assert not refused[0].successful and 'eta' in refused[0].reason
        before_change = probe.samples()
        accepted = probe.set_parameters('iso_controller', corner_frequency_hz=7.0)
        assert accepted[0].successful, accepted[0].reason
        probe.spin_until(lambda: probe.samples() > before_change + 3000, 60.0, 'more samples')
        rig_now = default_rig()
        request = SetPayload.Request(mass=rig_now.mass * 1.2)
        request.center_of_mass.x, request.center_of_mass.y, request.center_of_mass.z = \
            (float(v) for v in rig_now.center_of_mass)
        request.inertia = [float(v) for v in (np.asarray(rig_now.inertia) * 1.2).ravel()]
        before_payload = probe.samples()
        reply = probe.call(SetPayload, '/iso_controller/set_payload', request)
        assert reply.success, reply.message
        probe.spin_until(lambda: probe.samples() > before_payload + 3000, 60.0,
                         'more samples')
        probe.spin_until(lambda: emulator.poll() is not None, 120.0, 'the emulator')
        assert emulator.poll() == 0, emulator.tail()
        probe.spin(0.5)
        got = probe.arrays()
    finally:
        probe.close()
    assert rig.poll() is None, rig.tail()
    assert rig.stop() == 0, rig.tail()
    # the loop published every sample: what the probe lacks, DDS lost on its way to it
    summary = json.loads(summary_file.read_text())
    assert summary['records_lost'] == 0 and summary['answered'] == samples, summary
    force, index = got['command'], got['index']
    # In order, never twice; a probe on a busy machine may lose batches on DDS (it is no
    # recorder: nothing waits for it), so the steps are taken between consecutive samples
    # it got, and it must have got nearly all of them.
    assert np.all(np.diff(index) > 0)
    assert len(index) > 0.8 * samples, f'the probe got {len(index)} of {samples} samples'
    consecutive = np.flatnonzero(np.diff(index) == 1)
    steps = np.abs(force[consecutive + 1] - force[consecutive]).max(axis=1)
    late = index[consecutive] >= 1000
    typical = np.percentile(steps[late], 99.9)
    # no step of the command anywhere (changes included) beyond 1.5x the largest ordinary
    assert steps[late].max() < 1.5 * typical + 1e-6, (steps.argmax(), steps.max(), typical)


# -- process death ----------------------------------------------------------------------------
LOOP_PID = re.compile(r'the loop runs in process (\d+)')


def assert_loop_asked_for_its_slice(rig, loop_pid):
    """loop.slice_s (1e-4 by default) reached the loop process's loop thread (its main
    thread): the kernel shows the slice, or the log says why not."""
    rig.wait_for_output('scheduler slice', timeout=30)
    try:
        sched = Path(f'/proc/{loop_pid}/sched').read_text()
    except OSError:
        return
    shown = [line for line in sched.splitlines() if line.startswith('se.slice')]
    if 'asks for a 100 us scheduler slice' in rig.output():
        assert shown and int(shown[0].split(':')[1]) == 100_000, shown
    else:
        assert 'slice_s 100 us refused by the OS' in rig.output(), rig.tail()


def start_closed_loop(ros_process, tmp_path, env, watchdog):
    """iso_rig at 1 kHz against the emulator (its own watchdog of `watchdog` samples) for
    5 s, the loop closed after 2.5 s: (rig, emulator, the loop process's pid, log file)."""
    rig, port = start_rig(ros_process, tmp_path, 1000.0,
                          controller={'loop_delay_samples': 1, 'lowpass_hz': 300.0,
                                      'force_limit_n': FORCE_LIMIT},
                          bridge={'bias_window_samples': 100}, env=env)
    rig.wait_for_output('the loop runs in process', timeout=30)
    loop_pid = int(LOOP_PID.search(rig.output()).group(1))
    assert_loop_asked_for_its_slice(rig, loop_pid)
    log = tmp_path / 'emulator.npz'
    emulator = start_emulator(ros_process, port, '--mode', 'realtime', '--rate-hz', '1000',
                              '--samples', '5000', '--excitation', 'sine', '--frequency-hz',
                              '20', '--watchdog-samples', str(watchdog), '--log', str(log),
                              env=env)
    time.sleep(2.5)                                   # bias window, then the loop closed
    return rig, emulator, loop_pid, log


def test_killing_the_loop_process_zeroes_the_target_by_its_watchdog_and_the_host_says_so(
        ros_process, private_domain, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from rclpy.executors import SingleThreadedExecutor

    _, context, env = private_domain
    node = __import__('rclpy').create_node('death_probe', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    seen = []
    node.create_subscription(DiagnosticArray, '/diagnostics', lambda m: seen.extend(
        (s.level, s.message) for s in m.status if s.name == 'iso_controller: loop'), 50)
    watchdog = 20
    try:
        rig, emulator, loop_pid, log = start_closed_loop(ros_process, tmp_path, env, watchdog)
        os.kill(loop_pid, signal.SIGKILL)             # the loop process alone
        deadline = time.monotonic() + 20.0
        while rig.poll() is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        executor.spin_once(timeout_sec=0.2)
    finally:
        node.destroy_node()
    assert rig.popen.wait(timeout=10) == 3, rig.tail()
    assert 'the loop process ended unexpectedly (exit code -9)' in rig.output(), rig.tail()
    errors = [text for level, text in seen if level == DiagnosticStatus.ERROR]
    assert any('the loop is not running: the loop process ended unexpectedly' in text
               for text in errors), seen[-3:]
    assert emulator.popen.wait(timeout=30) == 0, emulator.tail()
    record = np.load(log)
    volts, received = record['applied_v'], record['command_sequence']
    live = np.any(volts != 0.0, axis=1)
    assert live.sum() > 500, 'the loop never closed'
    # the tick at which the last command (the newest sequence ever held) came in
    last_command = int(np.flatnonzero(received == received[-1])[0])
    assert last_command < len(live) - 1000, 'the kill came too late in the run'
    # zero from `watchdog` ticks without a fresh command on, and held to the end
    assert not live[last_command + watchdog:].any()
    assert record['watchdog'][last_command + watchdog:].all()


def test_killing_the_host_stops_the_loop_process_and_its_commands(
        ros_process, private_domain, tmp_path):
    """The host SIGKILLed: the loop process sees its end of the pipe close, stops, and
    sends the final SAFE; the target zeroes on it, long before its own watchdog (set here
    to 2 s) would."""
    _, _, env = private_domain
    rig, emulator, loop_pid, log = start_closed_loop(ros_process, tmp_path, env, 2000)
    os.kill(rig.pid, signal.SIGKILL)                  # the host alone
    killed_ns = time.perf_counter_ns()                # the emulator's send_ns clock
    assert_process_ends(loop_pid, 5.0, 'the loop process')
    assert emulator.popen.wait(timeout=30) == 0, emulator.tail()
    record = np.load(log)
    after = np.flatnonzero(record['send_ns'] >= killed_ns)
    assert after.size > 1000, 'the kill came too late in the run'
    volts, flags = record['applied_v'][after], record['flags'][after]
    zero = np.flatnonzero(~np.any(volts != 0.0, axis=1))
    assert zero.size and zero[0] < 500, 'the outputs were not zeroed within 0.5 s'
    assert np.all(volts[zero[0]:] == 0.0)
    assert flags[zero[0]] & protocol.FLAG_SAFE, 'zeroed, but not by the final SAFE'
    assert not record['watchdog'][after[:zero[0] + 1]].any()     # (it trips 2 s later)
    print(f'outputs zero {zero[0]} ms after the host was killed')


# -- start-up refusals --------------------------------------------------------------------------
def test_rates_that_disagree_and_a_missing_driver_are_refused_in_one_line(ros_process,
                                                                          tmp_path):
    params = write_params(tmp_path / 'bad.yaml', {'sample_rate_hz': 10000.0},
                          {'sample_rate_hz': 5000.0, 'udp_port': 0})
    rig = ros_process([installed_executable(*RIG), '--ros-args', '--params-file', str(params)])
    assert rig.popen.wait(timeout=30) == 2
    assert 'cannot start' in rig.output() and \
        'samples at 5000 Hz but the controller runs at 10000 Hz' in rig.output()
    assert 'Traceback' not in rig.output()
    ni = ros_process([installed_executable(*RIG), '--ros-args', '-p', 'backend:=nidaqmx'])
    assert ni.popen.wait(timeout=30) == 2
    assert 'cannot start' in ni.output() and 'nidaqmx' in ni.output().lower()
    assert 'Traceback' not in ni.output()


def test_a_live_rig_file_of_another_rig_is_refused_as_at_start(ros_process, rclpy_context,
                                                              tmp_path):
    """iso_rig's bridge says which rig it drives (rig_name); a live rig_file change to a file
    of another rig is refused with the reason start-up gives, and the law's rig stays."""
    import yaml

    from iso_controller.core.rig import default_rig_path

    data = yaml.safe_load(default_rig_path().read_text())
    data['name'] = 'heavier_6ups'
    other = tmp_path / 'heavier.yaml'
    other.write_text(yaml.safe_dump(data))
    rig, _ = start_rig(ros_process, tmp_path, 1000.0,
                       controller={'loop_delay_samples': 1, 'lowpass_hz': 300.0},
                       bridge={'rig_name': 'default_6ups'})
    probe = BatchProbe(rclpy_context)
    try:
        (result,) = probe.set_parameters('iso_controller', rig_file=str(other))
        assert not result.successful
        assert "runs rig 'default_6ups'" in result.reason and 'heavier_6ups' in result.reason
        (result,) = probe.set_parameters('iso_controller', rig_file=str(default_rig_path()))
        assert result.successful, result.reason
    finally:
        probe.close()
    assert rig.poll() is None, rig.tail()
    params = write_params(tmp_path / 'start.yaml',
                          {'sample_rate_hz': 1000.0, 'loop_delay_samples': 1,
                           'lowpass_hz': 300.0, 'rig_file': str(other)},
                          {'sample_rate_hz': 1000.0, 'udp_port': 0, 'rig_name': 'default_6ups'})
    refused = ros_process([installed_executable(*RIG), '--ros-args', '--params-file',
                           str(params)])
    assert refused.popen.wait(timeout=30) == 2
    assert "runs rig 'default_6ups'" in refused.output() and 'Traceback' not in refused.output()
