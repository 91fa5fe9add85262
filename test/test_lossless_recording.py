"""A lockstep session is recorded whole whatever the load (docs/bags.md, backpressure).

iso_sim_rig (10 kHz lockstep, the demo's path) and iso_record, beside two CPU hogs this test
starts itself; the recorder is also frozen (SIGSTOP) for 8 s mid-session, far longer than
the transport can buffer at full lockstep speed. The simulator waits for it
(recorder/progress, recorder_lead_samples) instead of outrunning it: the bag holds every
sample, in order, the recorder's own check of the bag passes, and its metadata says the
recording is complete.
"""
from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import installed_executable

from iso_bags import open_bag, read_actuator_commands, read_sensor_frames

RATE = 10000.0
SECONDS = 6.0                  # about one demo run
SAMPLES = int(RATE * SECONDS)


@pytest.fixture
def two_cpu_hogs():
    """Two busy-looping processes at normal priority, for the length of the test."""
    hogs = [subprocess.Popen([sys.executable, '-c', 'while True: pass']) for _ in range(2)]
    yield hogs
    for hog in hogs:
        hog.kill()
        hog.wait()


def freeze_then_finish(recorder, sim, seconds: float) -> None:
    """Freeze the recorder (SIGSTOP) for `seconds`, during which the simulator must not
    finish (it waits for the recorder), then let both finish: the simulator exits once the
    last sample is written, the recorder's own check of its bag passes (exit 0)."""
    recorder.popen.send_signal(signal.SIGSTOP)
    try:
        time.sleep(seconds)
        assert sim.poll() is None, 'the simulator finished while its recorder was frozen'
    finally:
        recorder.popen.send_signal(signal.SIGCONT)
    deadline = time.monotonic() + 240.0
    while sim.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)
    assert sim.poll() == 0, sim.tail()
    assert recorder.stop(timeout=30) == 0, recorder.tail()


def test_a_lockstep_session_beside_two_hogs_and_a_frozen_recorder_is_recorded_whole(
        ros_process, tmp_path, two_cpu_hogs):
    bag = tmp_path / 'session'
    recorder = ros_process([installed_executable('iso_bags', 'iso_record'), str(bag),
                            '--rescan-s', '0.2'])
    recorder.wait_for_output('iso_record: recording to', timeout=30)
    summary = tmp_path / 'summary.json'
    sim = ros_process([installed_executable('iso_plant_sim', 'iso_sim_rig'), '--ros-args',
                       '-p', f'sample_rate_hz:={RATE}', '-p', f'duration_s:={SECONDS}',
                       '-p', 'wait_for_subscribers:=1', '-p', 'recorder_lead_samples:=20000',
                       '-p', 'excitation.z.kind:=sweep', '-p', 'excitation.z.amplitude:=0.1',
                       '-p', f'loop.summary_file:={summary}'])
    sim.wait_for_output('in-process loop', timeout=60)
    recorder.wait_for_output('subscribed /sensor_frame_batch', timeout=60)
    time.sleep(2.0)                                   # the session is under way
    freeze_then_finish(recorder, sim, 8.0)

    done = json.loads(summary.read_text())
    assert done['simulated_samples'] == SAMPLES
    assert done['recorder_backpressure'] and done['recorder_waits'] > 0
    with open_bag(bag) as session:
        frames, commands = read_sensor_frames(session), read_actuator_commands(session)
        custom = session.info.custom_data
    for got in (frames, commands):
        index = np.asarray(got.sample_index, dtype=np.int64)
        np.testing.assert_array_equal(index, np.arange(SAMPLES))
    assert custom['iso_record.complete'] == 'true'
    recorded = json.loads(custom['iso_record.samples'])
    assert recorded['/sensor_frame_batch'] == recorded['/actuator_command_batch'] == SAMPLES


def test_the_two_process_lockstep_path_waits_for_a_frozen_recorder_too(ros_process, tmp_path):
    """iso_plant_sim with iso_controller_node over the per-sample topics (iso_demo --loop
    topics): one message per sample, so the lead is capped at half a queue; a recorder
    frozen for 4 s (some 10 000 samples at this path's pace, ten queues' worth) still
    gets every sample."""
    samples = 8000                                    # 0.8 s at 10 kHz
    bag = tmp_path / 'session'
    recorder = ros_process([installed_executable('iso_bags', 'iso_record'), str(bag),
                            '--rescan-s', '0.2', '--topics', '/sensor_frame',
                            '/actuator_command'])
    recorder.wait_for_output('iso_record: recording to', timeout=30)
    ros_process([installed_executable('iso_controller', 'iso_controller_node'), '--ros-args',
                 '-p', 'input:=frame']).wait_for_output('control of rig', timeout=60)
    summary = tmp_path / 'summary.json'
    sim = ros_process([installed_executable('iso_plant_sim', 'iso_plant_sim'), '--ros-args',
                       '-p', f'duration_s:={samples / RATE}', '-p', 'wait_for_subscribers:=2',
                       '-p', 'publish_legs:=false', '-p', 'publish_imu:=false',
                       '-p', 'excitation.z.kind:=sweep', '-p', 'excitation.z.amplitude:=0.1',
                       '-p', f'summary_file:={summary}'])
    sim.wait_for_output('recorder(s) report progress', timeout=60)
    time.sleep(0.5)
    freeze_then_finish(recorder, sim, 4.0)
    done = json.loads(summary.read_text())
    assert done['samples'] == samples and done['recorder_waits'] > 0
    with open_bag(bag) as session:
        frames, commands = read_sensor_frames(session), read_actuator_commands(session)
        custom = session.info.custom_data
    # Every sample, in order. A lockstep frame the controller did not answer in time is
    # resent (docs/nodes.md) and answered again if it was answered before: the bag holds
    # what went over the topics, so each resend is one repeated frame index (as many as the
    # simulator counted) and at most one repeated command.
    for got, extra in ((frames, (done['resent'],)), (commands, range(done['resent'] + 1))):
        index = np.asarray(got.sample_index, dtype=np.int64)
        assert np.all(np.diff(index) >= 0), 'samples out of order'
        np.testing.assert_array_equal(np.unique(index), np.arange(samples))
        assert index.size - samples in extra, (index.size, done['resent'])
    assert custom['iso_record.complete'] == 'true'
