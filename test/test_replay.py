"""iso_replay over real DDS: original timing at --rate 1 and 2, --topics, --start-offset.

The subscriber runs in this process (SingleThreadedExecutor, spin_once loop) and takes the receive
time of each message; the replay is an installed executable in a subprocess.
"""
import re
import time

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import WrenchStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from iso_controller import topics as contract
from iso_controller.timing import schedule_pace
from iso_interfaces.msg import SensorFrame

from conftest import installed_executable
from iso_bags import (BagWriter, SENSOR_FRAME_TYPE, encode_sensor_frame)
from iso_bags.monitor import raw_sample_index

RATE_HZ = 1000.0
COUNT = 2000
# Transient-local: the replay's side can match before ours (or count a subscriber of an
# earlier test still in discovery) and start; a volatile reader then lost the first 134
# messages in a CI run. A late transient-local reader gets them from the replay's history.
QOS = QoSProfile(depth=contract.SAMPLE_QUEUE_DEPTH, history=HistoryPolicy.KEEP_LAST,
                 reliability=ReliabilityPolicy.RELIABLE,
                 durability=DurabilityPolicy.TRANSIENT_LOCAL)


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('replay') / 'bag'
    start = 1_765_000_000 * 10**9
    with BagWriter(path) as writer:
        writer.add_topic('/sensor_frame', SENSOR_FRAME_TYPE)
        writer.add_topic('/legs/leg_1/force', 'geometry_msgs/msg/WrenchStamped')
        store = writer.typestore
        for n in range(COUNT):
            stamp = contract.sample_stamp_ns(n, RATE_HZ, start)
            writer.write('/sensor_frame', stamp, encode_sensor_frame(stamp, n, [n] * 6,
                                                                      [0] * 6, [0] * 6))
            if n % 10 == 0:
                writer.write('/legs/leg_1/force', stamp + 1, _wrench(store))
    return path


def _wrench(store):
    """A WrenchStamped serialized by rosbags."""
    from rosbags.typesys.stores.ros2_jazzy import (builtin_interfaces__msg__Time as Time,
                                                   geometry_msgs__msg__Vector3 as V,
                                                   geometry_msgs__msg__Wrench as W,
                                                   geometry_msgs__msg__WrenchStamped as WS,
                                                   std_msgs__msg__Header as H)
    msg = WS(header=H(stamp=Time(sec=1, nanosec=2), frame_id='leg_1'),
             wrench=W(force=V(x=0.0, y=0.0, z=5.0), torque=V(x=0.0, y=0.0, z=0.0)))
    return store.serialize_cdr(msg, 'geometry_msgs/msg/WrenchStamped')


def _replay_and_receive(ros_process, context, bag, expected, *options, timeout=30.0,
                        expected_wrench=0):
    node = rclpy.create_node('replay_test_sink', context=context)
    received = {'frames': [], 'wrench': 0}

    def on_frame(data):
        received['frames'].append((time.perf_counter_ns(), raw_sample_index(data)))

    def on_wrench(data):
        received['wrench'] += 1

    node.create_subscription(SensorFrame, contract.SENSOR_FRAME_TOPIC, on_frame, QOS, raw=True)
    node.create_subscription(WrenchStamped, contract.LEG_FORCE_TOPICS[0], on_wrench, QOS,
                             raw=True)
    # The single-threaded executor takes every message waiting (on a loaded machine the
    # EventsExecutor left most of one topic's messages untaken: 15 of 100 in two runs).
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    proc = ros_process([installed_executable('iso_bags', 'iso_replay'), str(bag),
                        '--wait-s', '0.5', '--wait-for-subscribers', *options])
    deadline = time.monotonic() + timeout
    while (len(received['frames']) < expected or received['wrench'] < expected_wrench) \
            and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    end = time.monotonic() + 0.3
    while time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    proc.popen.wait(timeout=20)
    out = proc.output()
    executor.shutdown()
    node.destroy_node()
    assert proc.returncode == 0, out
    return received, out


def _pace_ms(times_ms, nominal_ms):
    """The replay's pace, ms per message (timing.schedule_pace over the message order)."""
    return schedule_pace(times_ms, np.arange(times_ms.size), nominal_ms)[0]


@pytest.mark.parametrize('rate', [1.0, 2.0])
def test_replay_keeps_the_original_timing(ros_process, rclpy_context, bag, rate):
    """Every frame, in order, never ahead of the bag's schedule. How close to it the replay
    stays depends on the load (1 and 2 kHz in Python beside two CPU hogs fell to 0.66 of the
    pace in one run): bench/bench_replay.py prints that figure; this test prints it too."""
    received, out = _replay_and_receive(ros_process, rclpy_context, bag, COUNT,
                                        '--rate', str(rate), '--topics', 'sensor_frame')
    frames = received['frames']
    assert [i for _, i in frames] == list(range(COUNT)), out
    assert received['wrench'] == 0                    # --topics: only sensor_frame
    assert f'done: {COUNT} messages' in out
    times = np.array([t for t, _ in frames], dtype=float) / 1e6       # ms
    nominal = 1e3 / RATE_HZ / rate                                   # ms between messages
    pace = _pace_ms(times, nominal)
    print(out.strip().splitlines()[-1])
    print(f'rate {rate}: pace {pace:.4f} ms for {nominal:.4f}')
    # Never ahead: each publish waits for its deadline, so no frame arrives before its
    # place in the schedule (the replay names the schedule's origin on the monotonic clock
    # the sink stamps arrivals with). A loaded sink that takes frames late and in bursts
    # can make the measured pace look faster; the schedule cannot be.
    origin = int(re.search(r'schedule from CLOCK_MONOTONIC (\d+) ns', out).group(1))
    received_ns = np.array([t for t, _ in frames], dtype=np.int64)
    due_ns = origin + np.arange(COUNT) * int(round(1e6 * nominal))
    early = received_ns - due_ns
    assert early.min() >= -1000, f'frame {early.argmin()} arrived {-early.min()} ns early'


def test_replay_rate_scales_the_pace(ros_process, rclpy_context, bag):
    """--rate 4 on the bag's 100 Hz topic (400 messages a second, light enough to keep on a
    loaded machine): the pace is a quarter of the bag's 10 ms."""
    count = COUNT // 10
    node = rclpy.create_node('replay_rate_sink', context=rclpy_context)
    arrivals = []
    node.create_subscription(WrenchStamped, contract.LEG_FORCE_TOPICS[0],
                             lambda data: arrivals.append(time.perf_counter_ns()), QOS,
                             raw=True)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    proc = ros_process([installed_executable('iso_bags', 'iso_replay'), str(bag),
                        '--wait-s', '0.5', '--wait-for-subscribers', '--rate', '4',
                        '--topics', contract.LEG_FORCE_TOPICS[0]])
    deadline = time.monotonic() + 30.0
    while len(arrivals) < count and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    proc.popen.wait(timeout=20)
    executor.shutdown()
    node.destroy_node()
    assert len(arrivals) == count, proc.output()
    pace = _pace_ms(np.array(arrivals, dtype=float) / 1e6, 2.5)
    print(f'rate 4, 100 Hz topic: pace {pace:.4f} ms for 2.5')
    assert pace == pytest.approx(2.5, rel=0.02)


def test_replay_start_offset_and_all_topics(ros_process, rclpy_context, bag):
    received, out = _replay_and_receive(ros_process, rclpy_context, bag, COUNT // 2,
                                        '--rate', '4', '--start-offset', '1.0',
                                        expected_wrench=COUNT // 2 // 10)
    indices = [i for _, i in received['frames']]
    assert indices == list(range(COUNT // 2, COUNT))
    assert received['wrench'] == COUNT // 2 // 10


def test_replay_unknown_topic_is_an_error(ros_env, bag):
    import subprocess

    proc = subprocess.run([installed_executable('iso_bags', 'iso_replay'), str(bag),
                           '--topics', 'base/imu'], env=ros_env, capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2 and "no topic 'base/imu'" in proc.stderr
    assert 'Traceback' not in proc.stderr
