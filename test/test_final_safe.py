"""The stop that every target applies (docs/udp_protocol.md, "A final SAFE when the bridge
stops"): iso_rig, and iso_daq_bridge with a controller, stopped with SIGINT while a target
written from the protocol page alone (helpers/doc_target.py, no watchdog of its own) holds
their commands: its outputs go to zero at the bridge's SAFE|FINAL frame, which answers a
sample already answered.
"""
from __future__ import annotations

import time

import numpy as np

from conftest import installed_executable, start_udp_bridge
from doc_target import FINAL, SAFE, DocumentTarget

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
    target = DocumentTarget(port, RATE).start()
    try:
        run_until_commanding_then_stop(target, lambda: rig.stop(timeout=10))
    finally:
        target.stop()
    check_final_safe(target)


def test_the_bridge_stopped_with_sigint_zeroes_a_target_that_follows_the_document(
        ros_process, tmp_path):
    file = params(tmp_path / 'bridge.yaml', {**CONTROLLER, 'input': 'frame'},
                  {'sample_rate_hz': RATE, 'bias_window_samples': 100})
    ros_process([installed_executable('iso_controller', 'iso_controller_node'), '--ros-args',
                 '--params-file', str(file)]).wait_for_output('control of rig', timeout=60)
    bridge, port = start_udp_bridge(ros_process, '--params-file', str(file))
    target = DocumentTarget(port, RATE).start()
    try:
        run_until_commanding_then_stop(target, lambda: bridge.stop(timeout=10))
    finally:
        target.stop()
    check_final_safe(target)
