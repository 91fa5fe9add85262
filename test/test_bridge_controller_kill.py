"""Issue 6 on the rig path: emulator (realtime) <-> bridge <-> the real controller process.
SIGKILL the controller mid-run: the bridge's watchdog drives the outputs the emulator applies
to zero within its N samples and holds them there; start a new controller: the loop runs
again. On a domain of its own (a killed participant stays in discovery for a while)."""
import os
import signal
import time

import numpy as np

from conftest import installed_executable, start_udp_bridge

N = 10            # the bridge's watchdog_samples
FS = 500.0


def test_killed_controller_on_the_rig_path(ros_process, private_domain, tmp_path):
    _, _, env = private_domain
    bridge, port = start_udp_bridge(ros_process,
                                    '-p', f'watchdog_samples:={N}', '-p', f'sample_rate_hz:={FS}',
                                    '-p', 'bias_window_samples:=50',
                                    '-p', 'publish_standard_topics:=false', env=env)
    controller_cmd = [installed_executable('iso_controller', 'iso_controller_node'),
                      '--ros-args', '-p', f'sample_rate_hz:={FS}', '-p', 'lowpass_hz:=150.0',
                      '-p', 'loop_delay_samples:=1', '-p', 'input:=frame',
                      # g_I = 10 1/s: at 500 Hz with a sample of delay the paper's 300 (and
                      # 30) make the sampled loop unstable, which the stability gate refuses
                      '-p', 'mode:=decentralized', '-p', 'decentralized_gain_i:=10.0',
                      '-p', 'force_limit_n:=50.0',
                      # r from its own command: the kill and the resume, not the passive
                      # force's source, are what is under test here
                      '-p', 'use_applied_force:=false']
    controller = ros_process(controller_cmd, env=env)
    controller.wait_for_output('decentralized control')
    time.sleep(1.0)                                   # let it match the bridge
    log = tmp_path / 'emulator.npz'
    emulator = ros_process([installed_executable('iso_daq_bridge', 'iso_rig_emulator'),
                            '--mode', 'realtime', '--rate-hz', str(FS), '--excitation', 'sine',
                            '--frequency-hz', '20', '--bridge-port', str(port),
                            '--log', str(log)], env=env)
    emulator.wait_for_output('iso_rig_emulator: realtime')
    time.sleep(3.0)                                   # bias window, then closed loop
    os.killpg(controller.pid, signal.SIGKILL)
    controller.stop()
    time.sleep(2.0)
    restarted = ros_process(controller_cmd, env=env)
    # its start (rclpy import, the law, discovery) takes seconds on a loaded machine: time
    # the resumed run from its ready line, not from the spawn
    restarted.wait_for_output('decentralized control', timeout=60)
    time.sleep(4.0)
    assert emulator.stop() == 0
    rec = np.load(log)
    volts, stamp = rec['applied_v'], rec['sequence']
    live = np.any(volts != 0.0, axis=1)
    # closed loop before the kill: the controller's (varying) forces reached the outputs
    first_live = np.flatnonzero(live)
    assert first_live.size > 200, 'the loop never closed'
    # after the kill: a last live sample, then zero held for the 2 s until the new one
    gaps = np.flatnonzero(live[:-1] & ~live[1:])          # live -> zero transitions
    long_zero = [g for g in gaps if not live[g + 1:g + 1 + int(1.5 * FS)].any()]
    assert long_zero, 'the outputs never stayed at zero after the kill'
    last_live = long_zero[0]
    # the zeros are the bridge's watchdog answers (its bound, N samples after the last
    # commanded one: test_protocol_rules.py, test_bridge_watchdog.py)
    assert np.all(rec['flags'][last_live + 5:last_live + int(FS)] != 0)
    # and the new controller takes the loop back
    assert live[last_live + 1 + int(1.5 * FS):].sum() > 200, 'the loop did not resume'
    assert stamp.size > 4 * FS
