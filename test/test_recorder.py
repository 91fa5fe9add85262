"""iso_record over real DDS: a publisher node in this process, the recorder a subprocess.

Topics appear after the recorder has started (it finds them by re-scanning the graph);
SIGINT closes a complete bag that holds every message sent; SIGKILL leaves what was flushed.
"""
import signal
import sqlite3
import time

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import WrenchStamped
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from iso_controller import topics as contract
from iso_interfaces.msg import SensorFrame

from conftest import installed_executable
from iso_bags import open_bag, read_sensor_frames

RATE_HZ = 1000.0
QOS = QoSProfile(depth=contract.SAMPLE_QUEUE_DEPTH, history=HistoryPolicy.KEEP_LAST,
                 reliability=ReliabilityPolicy.RELIABLE)
LEGS = contract.LEG_FORCE_TOPICS[:2]


def _start_recorder(ros_process, bag, *options, env=None):
    proc = ros_process([installed_executable('iso_bags', 'iso_record'), str(bag),
                        '--rescan-s', '0.2', *options], env=env)
    proc.wait_for_output('recording to', timeout=20)
    return proc


def _publishers(context):
    node = rclpy.create_node('recorder_test_source', context=context)
    frames = node.create_publisher(SensorFrame, contract.SENSOR_FRAME_TOPIC, QOS)
    legs = [node.create_publisher(WrenchStamped, t, QOS) for t in LEGS]
    chatter = node.create_publisher(String, 'chatter', QOS)   # not a session topic
    return node, frames, legs, chatter


def _wait_matched(proc, publishers, timeout=20.0, subscribers=1):
    """Wait until proc has subscribed the topics and every publisher sees `subscribers`
    subscriptions (all the recorders running, not just the first to match)."""
    for topic in (contract.SENSOR_FRAME_TOPIC, *LEGS):
        proc.wait_for_output(f'subscribed /{topic}', timeout=timeout)
    deadline = time.monotonic() + timeout
    while any(p.get_subscription_count() < subscribers for p in publishers):
        assert time.monotonic() < deadline, 'recorder subscriptions never matched'
        time.sleep(0.05)
    time.sleep(0.3)


def _publish(frames, legs, chatter, count, start_index=0):
    """count samples at RATE_HZ: a SensorFrame and one WrenchStamped per leg topic each."""
    t0 = time.perf_counter()
    for k in range(count):
        n = start_index + k
        stamp = contract.sample_stamp_ns(n, RATE_HZ, 1_700_000_000 * 10**9)
        msg = SensorFrame(sample_index=n)
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 10**9)
        msg.header.frame_id = contract.RIG_FRAME
        msg.leg_force = [n + 0.1 * i for i in range(6)]
        msg.payload_accel[2] = -float(n)
        frames.publish(msg)
        for i, pub in enumerate(legs):
            w = WrenchStamped()
            w.header.stamp = msg.header.stamp
            w.header.frame_id = contract.LEG_FRAMES[i]
            w.wrench.force.z = msg.leg_force[i]
            pub.publish(w)
        if k % 100 == 0:
            chatter.publish(String(data=str(n)))
        target = t0 + (k + 1) / RATE_HZ
        while time.perf_counter() < target:
            pass


@pytest.mark.parametrize('storage, options', [('mcap', []),
                                              ('sqlite3', ['--split-duration', '1.0'])],
                         ids=['mcap', 'sqlite3-split'])
def test_records_every_message_and_closes_on_sigint(tmp_path, ros_process, rclpy_context,
                                                    storage, options):
    bag = tmp_path / 'session'
    proc = _start_recorder(ros_process, bag, '--storage', storage, *options)
    time.sleep(0.5)          # the topics appear after the recorder has started
    node, frames, legs, chatter = _publishers(rclpy_context)
    _wait_matched(proc, [frames, *legs])
    count = 3000
    _publish(frames, legs, chatter, count)
    time.sleep(0.5)
    code = proc.stop(timeout=15)
    node.destroy_node()
    out = proc.log_path.read_text()
    assert code == 0, out
    assert f'closed {bag}' in out
    assert "missing samples {'/sensor_frame': 0}" in out, out

    with open_bag(bag) as b:
        assert b.info.storage == storage
        assert b.info.counts == {'/sensor_frame': count, **{'/' + t: count for t in LEGS}}
        assert '/chatter' not in b.info.topics
        s = read_sensor_frames(b)
        wrench = {t: [m.wrench.force.z for _, _, m in b.messages(['/' + t])] for t in LEGS}
        bag_times = [stamp for _, _, stamp, _ in b.raw_messages()]
    if options:
        assert len(list(bag.glob('*.db3'))) >= 2      # split by duration
    np.testing.assert_array_equal(s.sample_index, np.arange(count))
    expected_stamps = [contract.sample_stamp_ns(n, RATE_HZ, 1_700_000_000 * 10**9)
                       for n in range(count)]
    np.testing.assert_array_equal(s.stamps_ns, expected_stamps)
    np.testing.assert_array_equal(s.leg_force[:, 3], [n + 0.1 * 3 for n in range(count)])
    np.testing.assert_array_equal(s.payload_accel[:, 2], -np.arange(count))
    for i, t in enumerate(LEGS):
        np.testing.assert_array_equal(wrench[t], [n + 0.1 * i for n in range(count)])
    # bag time is the receive time: ~3 s of it, in order
    assert bag_times == sorted(bag_times)
    assert 2.5e9 < bag_times[-1] - bag_times[0] < 6e9


def test_sigkill_leaves_what_was_flushed(tmp_path, ros_process, private_domain):
    """What docs/bags.md states: after SIGKILL there is no metadata.yaml; mcap: the file
    holds every chunk flushed (each --flush-s) but no summary; sqlite3: every committed
    (flushed) message is in the .db3. (On a domain of its own: a killed participant stays
    in the others' discovery for a while.)"""
    _, context, env = private_domain
    bags = {s: tmp_path / s for s in ('mcap', 'sqlite3')}
    procs = {s: _start_recorder(ros_process, bags[s], '--storage', s, '--flush-s', '0.5',
                                env=env) for s in bags}
    node, frames, legs, chatter = _publishers(context)
    for proc in procs.values():
        _wait_matched(proc, [frames, *legs], subscribers=len(procs))
    _publish(frames, legs, chatter, 1000)
    # let each recorder take in all 3000 (a loaded machine delays it), then > 2 flushes
    deadline = time.monotonic() + 20.0
    for proc in procs.values():
        while time.monotonic() < deadline and not any(
                line.startswith('recording: 3000 messages')
                for line in proc.output().splitlines()):
            time.sleep(0.1)
    time.sleep(1.5)
    for proc in procs.values():
        proc._signal_group(signal.SIGKILL)
        proc.popen.wait(timeout=10)
    node.destroy_node()
    for s, bag in bags.items():
        assert not (bag / 'metadata.yaml').exists()
    # mcap: a stream reader gets every flushed message, then hits the missing summary
    from mcap.exceptions import McapError
    from mcap.stream_reader import StreamReader
    from mcap.records import Message

    mcap_file = next(bags['mcap'].glob('*.mcap'))
    got = 0
    try:
        with open(mcap_file, 'rb') as stream:
            for record in StreamReader(stream, skip_magic=False).records:
                got += isinstance(record, Message)
    except (McapError, EOFError, ValueError):
        pass
    assert got == 3000
    db = next(bags['sqlite3'].glob('*.db3'))
    with sqlite3.connect(db) as con:
        assert con.execute('SELECT COUNT(*) FROM messages').fetchone()[0] == 3000
