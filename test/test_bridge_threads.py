"""iso_daq_bridge's two threads and their instrumentation, as a process: the sensor path
(acquisition thread) and the command path (executor callback) both run, the latency log
written at shutdown holds one consistent row per sample and per command, and a bad
realtime_priority stops the bridge at start."""
import time

import numpy as np


from conftest import installed_executable, start_udp_bridge
from test_bridge import Harness

COUNT = 50


def test_latency_log_has_a_consistent_row_per_sample_and_command(ros_process, rclpy_context,
                                                                   tmp_path):
    log = tmp_path / 'latency.npz'
    proc, port = start_udp_bridge(ros_process, '-p', 'bias_window_samples:=0',
                                  '-p', 'command_timeout_s:=0.0', '-p', f'latency_log_file:={log}')
    h = Harness(rclpy_context, port)
    try:
        w = h.warm_up()
        h.commands(0.2)
        first = w + 1
        sent_at = time.time_ns()
        for k in range(COUNT):                      # a burst, then every answer
            h.send(h.frame(first + k))
        assert h.spin_until(lambda: len(h.frames) >= COUNT)
        for f in h.frames:
            h.command(f.header.stamp.sec * 10**9 + f.header.stamp.nanosec, [24.0] * 6)
        got = []
        deadline = time.monotonic() + 10.0
        while len(got) < COUNT and time.monotonic() < deadline:
            got += h.commands(0.1)
        # all answered, in order: the last command of the burst is applied (the earlier ones
        # count as late, a newer sample being in), none stale or lost
        assert [c.answered_sequence for c in got] == list(range(first, first + COUNT))
    finally:
        h.close()
    assert proc.stop() == 0
    rec = np.load(log)
    seq = rec['sensor_sequence']
    assert seq.tolist() == list(range(first + COUNT))   # warm-up frames 0..w, then the burst
    mine = seq >= first
    arrival, start, frame, done = (rec[k][mine] for k in (
        'sensor_arrival_ns', 'sensor_start_ns', 'sensor_frame_ns', 'sensor_done_ns'))
    assert np.all(arrival >= sent_at - 10**6)         # kernel stamps, the same clock
    assert np.all((arrival <= start) & (start <= frame) & (frame <= done))
    cseq = rec['command_sequence']
    assert cseq[cseq >= first].tolist() == list(range(first, first + COUNT))
    cb, out = rec['command_callback_ns'][cseq >= first], rec['command_sent_ns'][cseq >= first]
    assert np.all(cb <= out) and np.all(cb >= frame.min())


def test_bad_realtime_priority_stops_the_bridge_at_start(ros_process):
    proc = ros_process([installed_executable('iso_daq_bridge', 'iso_daq_bridge'),
                        '--ros-args', '-p', 'udp_port:=0',
                        '-p', 'realtime_priority:=150'])
    assert proc.popen.wait(timeout=30) == 2, proc.output()
    assert 'realtime_priority' in proc.output() and 'Traceback' not in proc.output()


def test_standard_topics_every_nth_sample_sensor_frame_every_sample(ros_process,
                                                                     rclpy_context):
    proc, port = start_udp_bridge(ros_process, '-p', 'bias_window_samples:=0',
                                  '-p', 'standard_topics_every:=3')
    h = Harness(rclpy_context, port)
    try:
        w = h.warm_up()
        # warm_up waits for sensor_frame only; make sure the standard topics are matched too
        start = (w // 3 + 1) * 3
        seq = start
        deadline = time.monotonic() + 20.0
        while not h.legs and time.monotonic() < deadline:
            h.send(h.frame(seq))
            seq += 3                                           # only multiples of 3
            h.spin_until(lambda: bool(h.legs), 0.1)
        assert h.legs, 'no leg force message'
        h.spin_until(lambda: False, 0.3)
        h.frames.clear(), h.legs.clear(), h.imus.clear()
        first = seq
        for k in range(9):
            h.send(h.frame(first + k))
        assert h.spin_until(lambda: len(h.frames) >= 9 and len(h.legs) >= 3
                            and len(h.imus) >= 3)
        h.spin_until(lambda: False, 0.3)
        assert [f.sample_index for f in h.frames] == list(range(first, first + 9))
        stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in h.legs]
        assert stamps == [n * 1_000_000 for n in range(first, first + 9) if n % 3 == 0]
        assert len(h.imus) == 3
    finally:
        h.close()
    assert proc.poll() is None


def test_bad_standard_topics_every_stops_the_bridge_at_start(ros_process):
    proc = ros_process([installed_executable('iso_daq_bridge', 'iso_daq_bridge'),
                        '--ros-args', '-p', 'udp_port:=0',
                        '-p', 'standard_topics_every:=0'])
    assert proc.popen.wait(timeout=30) == 2, proc.output()
    assert 'standard_topics_every' in proc.output()
