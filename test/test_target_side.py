"""What a target sees, with a target written from docs/udp_protocol.md alone
(helpers/doc_target.py, no watchdog of its own):

  * the stop every target applies ("A final SAFE when the bridge stops"): iso_rig, and
    iso_daq_bridge with a controller, stopped with SIGINT: the target's outputs go to zero
    at the bridge's SAFE|FINAL frame, which answers a sample already answered;
  * records that are the truth on the wire: what iso_rig's batch topics say was sent for
    each sample is what the target received, across a sequence jump, and the samples of a
    stall's backlog that got no answer recorded as missed;
  * a target that goes silent is reported on /diagnostics.
"""
from __future__ import annotations

import signal
import time

import numpy as np

from batch_probe import BatchProbe
from conftest import installed_executable, start_udp_bridge
from doc_target import BIAS, FINAL, SAFE, WATCHDOG, DocumentTarget

from iso_daq_bridge.bridge_node import default_calibration_path
from iso_daq_bridge.calibration import load_calibration

RATE = 1000.0
CONTROLLER = {'sample_rate_hz': RATE, 'loop_delay_samples': 1, 'lowpass_hz': 300.0,
              'force_limit_n': 50.0}


def params(path, controller: dict, bridge: dict):
    import yaml
    path.write_text(yaml.safe_dump({'iso_controller': {'ros__parameters': controller},
                                    'iso_daq_bridge': {'ros__parameters': bridge}}))
    return path


def run_until_commanding_then_stop(target: DocumentTarget, stop) -> None:
    """Wait until the target holds a non-zero command, stop the bridge's side, let the
    target tick on for 0.5 s."""
    deadline = time.monotonic() + 30.0
    while not (target.held and np.any(np.asarray(target.held[-1]) != 0.0)):
        assert time.monotonic() < deadline, 'the target never held a command'
        time.sleep(0.05)
    time.sleep(0.3)
    assert stop() == 0
    time.sleep(0.5)
    target.stop()


def stop_beside_a_document_target(port: int, stop) -> None:
    """A document target on `port` until it holds a command, then stop() (the SIGINT), then
    the check that the final SAFE zeroed it."""
    target = DocumentTarget(port, RATE).start()
    try:
        run_until_commanding_then_stop(target, stop)
    finally:
        target.stop()
    check_final_safe(target)


def check_final_safe(target: DocumentTarget) -> None:
    held = np.asarray(target.held)
    assert target.finals, 'no SAFE|FINAL frame reached the target'
    stopped = target.finals[-1]
    assert np.any(held[:stopped] != 0.0), 'nothing was commanded before the stop'
    # zero from the final frame on, and SAFE|FINAL the last thing applied
    assert np.all(held[stopped:] == 0.0), held[stopped:][np.any(held[stopped:] != 0, 1)][:3]
    assert target.flags[-1] & SAFE and target.flags[-1] & FINAL


def test_iso_rig_stopped_with_sigint_zeroes_a_target_that_follows_the_document(
        ros_process, tmp_path):
    file = params(tmp_path / 'rig.yaml', CONTROLLER,
                  {'sample_rate_hz': RATE, 'bias_window_samples': 100})
    rig, port = start_udp_bridge(ros_process, '--params-file', str(file),
                                 executable=('iso_daq_bridge', 'iso_rig'))
    stop_beside_a_document_target(port, lambda: rig.stop(timeout=10))


def test_the_bridge_stopped_with_sigint_zeroes_a_target_that_follows_the_document(
        ros_process, tmp_path):
    file = params(tmp_path / 'bridge.yaml', {**CONTROLLER, 'input': 'frame'},
                  {'sample_rate_hz': RATE, 'bias_window_samples': 100})
    ros_process([installed_executable('iso_controller', 'iso_controller_node'), '--ros-args',
                 '--params-file', str(file)]).wait_for_output('control of rig', timeout=60)
    bridge, port = start_udp_bridge(ros_process, '--params-file', str(file))
    stop_beside_a_document_target(port, lambda: bridge.stop(timeout=10))


def test_a_target_that_goes_silent_is_reported_at_warn_then_error_and_ok_again(
        ros_process, rclpy_context, tmp_path):
    """The bridge's `target` status on /diagnostics: OK while frames come, WARN once none came
    for the watchdog's bound (20 samples, 20 ms at 1 kHz), ERROR after 1 s, OK again when a
    target sends again (here one restarted: a new session)."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from rclpy.executors import SingleThreadedExecutor

    file = params(tmp_path / 'bridge.yaml', {},
                  {'sample_rate_hz': RATE, 'bias_window_samples': 100,
                   'status_rate_hz': 20.0})
    _, port = start_udp_bridge(ros_process, '--params-file', str(file))
    node = rclpy.create_node('silence_probe', context=rclpy_context)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    seen = []
    node.create_subscription(
        DiagnosticArray, '/diagnostics',
        lambda m: seen.extend((s.level, s.message) for s in m.status
                              if s.name == 'iso_daq_bridge: target'), 50)

    read = [0]

    def wait_for(level, words, timeout=30.0):
        """The first report at `level` saying `words` after those already read."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
            for k in range(read[0], len(seen)):
                if seen[k][0] == level and words in seen[k][1]:
                    read[0] = k + 1
                    return seen[k][1]
        raise AssertionError(f'no {level!r} {words!r} on /diagnostics; last: {seen[-3:]}')

    try:
        target = DocumentTarget(port, RATE).start()
        wait_for(DiagnosticStatus.OK, 'sending')
        target.stop()
        wait_for(DiagnosticStatus.WARN, 'the target is silent')
        message = wait_for(DiagnosticStatus.ERROR, 'the target is silent')
        # ERROR once silent beyond SILENT_ERROR_S (1 s); the message rounds to 10 ms, so a
        # silence of 1.004 s reads "1.00 s"
        assert float(message.split('for ')[1].split(' s')[0]) >= 1.0, message
        target = DocumentTarget(port, RATE, session=8).start()
        wait_for(DiagnosticStatus.OK, 'sending')
        target.stop()
    finally:
        executor.shutdown()
        node.destroy_node()


def test_iso_rig_records_what_the_wire_carried_watchdog_and_unanswered_samples_included(
        ros_process, rclpy_context, tmp_path):
    """A target whose sequence jumps by 20 000 (a corrupt-looking jump, then resynchronised,
    docs/udp_protocol.md: in iso_rig the loop commands the first new sample at once). For
    every sample of the batch topics: the recorded command is the
    volts the target got, converted by the calibration, and safe_state is set exactly where
    the answer zeroed; a sample the target got no answer for is recorded as missed."""
    file = params(tmp_path / 'rig.yaml', CONTROLLER,
                  {'sample_rate_hz': RATE, 'bias_window_samples': 100})
    probe = BatchProbe(rclpy_context)
    try:
        rig, port = start_udp_bridge(ros_process, '--params-file', str(file),
                                     executable=('iso_daq_bridge', 'iso_rig'))
        probe.wait_for_publisher()
        target = DocumentTarget(port, RATE, jump_at=1500, jump_by=20000).start()
        try:
            # A stall of the loop longer than the watchdog: the newest frame of the backlog
            # it finds is answered by its command, the older ones get no answer at all.
            probe.spin_until(lambda: len(target.held) > 2200, 60.0, '2.2 s of samples')
            assert rig.signal_group(signal.SIGSTOP)
            time.sleep(0.2)
            assert rig.signal_group(signal.SIGCONT)
            probe.spin_until(lambda: len(target.held) > 3200, 60.0, '3.2 s of samples')
        finally:
            target.stop()
        assert rig.stop(timeout=10) == 0
        probe.spin(0.5)
        got = probe.arrays()
    finally:
        probe.close()
    calibration = load_calibration(default_calibration_path())
    answers = target.answers
    compared = zeroed = unanswered = 0
    # The answers to the target's last ticks may have arrived after it stopped listening.
    listened = target.sequence(len(target.held) - 50)
    for k, index in enumerate(got['index']):
        if index >= listened:
            continue
        action = int(got['action'][k])
        answer = answers.get(int(index))
        if answer is None:
            assert action == 3, (index, action)            # ACTION_MISSED: no answer left
            unanswered += 1
            continue
        flags, volts = answer
        wire = calibration.volts_to_newtons(np.asarray(volts, dtype=float))
        np.testing.assert_allclose(got['command'][k], wire, rtol=1e-5, atol=1e-4,
                                   err_msg=f'sample {index}')
        zeroing = bool(flags & (SAFE | WATCHDOG | BIAS))
        assert bool(got['safe_state'][k]) == zeroing, (index, flags, got['safe_state'][k])
        compared += 1
        zeroed += zeroing
    jumped = got['index'] >= 20000
    assert compared > 1000 and jumped.sum() > 500, (compared, jumped.sum())
    # the scenario happened: the loop commands the new samples after the jump, and after its
    # stall it answered the newest frame of the backlog with a command and sent nothing for
    # the older ones, not even the watchdog's zeros, which that command supersedes
    # (BridgeEngine.on_sensor's answer_follows): they are recorded as missed
    after = sorted(i for i in answers if i >= 20000)
    assert any(not answers[i][0] & (SAFE | WATCHDOG) for i in after[:20]), 'no command'
    assert not any(flags & WATCHDOG for flags, _ in answers.values()), 'a WATCHDOG answer'
    assert unanswered >= 0.1 * RATE, unanswered          # the 200 ms stall's backlog
    print(f'{compared} samples compared with the wire, {zeroed} zeroed on it, '
          f'{unanswered} without an answer')
