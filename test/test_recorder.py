"""iso_record over real DDS: a publisher node in this process, the recorder a subprocess.

Topics appear after the recorder has started (it finds them by re-scanning the graph);
SIGINT closes a complete bag that holds every message sent; SIGKILL leaves what was flushed.
An in-process loop's batch topics: every sample in the bag and counted, a lost batch counted
as its samples.
"""
import ast
import re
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
from iso_interfaces.msg import ActuatorCommandBatch, SensorFrame, SensorFrameBatch

from conftest import installed_executable
from iso_bags import open_bag, read_actuator_commands, read_sensor_frames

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
def test_records_every_message_and_closes_on_sigint(tmp_path, ros_process, private_domain,
                                                    storage, options):
    # On a domain of its own: the recorder takes every session topic in the graph, and an
    # earlier test's controller may linger in discovery on the shared domain.
    _, context, env = private_domain
    bag = tmp_path / 'session'
    proc = _start_recorder(ros_process, bag, '--storage', storage, *options, env=env)
    time.sleep(0.5)          # the topics appear after the recorder has started
    node, frames, legs, chatter = _publishers(context)
    _wait_matched(proc, [frames, *legs])
    count = 3000
    _publish(frames, legs, chatter, count)
    # Stop once the recorder has every message (a busy machine delivers the tail late):
    # what it has received it writes before it closes, what is still on its way it cannot.
    from rclpy.duration import Duration
    for publisher in (frames, *legs):
        assert publisher.wait_for_all_acked(Duration(seconds=30.0))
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
        proc.signal_group(signal.SIGKILL)
        proc.popen.wait(timeout=10)
    node.destroy_node()
    for bag in bags.values():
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


def _closing_report(out: str, key: str) -> dict:
    """The dict after '; <key> ' in the recorder's closing line."""
    line = next(line for line in out.splitlines() if 'closed ' in line)
    return ast.literal_eval(re.search(r'; ' + re.escape(key) + r' (\{[^}]*\})', line).group(1))


def test_records_batches_and_counts_a_lost_batch(tmp_path, ros_process, private_domain):
    """An in-process loop at 10 kHz: every sample in SensorFrameBatch / ActuatorCommandBatch
    messages of 100 (100 per second), every 100th sample on sensor_frame. One sensor batch
    is not sent: the recorder counts its 100 samples missing, the rest are all in the bag
    and counted; the thinned sensor_frame's gaps are not losses."""
    batch, batches, lost = 100, 60, 23
    _, context, env = private_domain         # its own domain, as above
    bag = tmp_path / 'in_process'
    proc = _start_recorder(ros_process, bag, env=env)
    node = rclpy.create_node('recorder_batch_source', context=context)
    frame_batches = node.create_publisher(SensorFrameBatch, contract.SENSOR_FRAME_BATCH_TOPIC,
                                          QOS)
    command_batches = node.create_publisher(ActuatorCommandBatch,
                                            contract.ACTUATOR_COMMAND_BATCH_TOPIC, QOS)
    frames = node.create_publisher(SensorFrame, contract.SENSOR_FRAME_TOPIC, QOS)
    publishers = (frame_batches, command_batches, frames)
    for topic in (contract.SENSOR_FRAME_BATCH_TOPIC, contract.ACTUATOR_COMMAND_BATCH_TOPIC,
                  contract.SENSOR_FRAME_TOPIC):
        proc.wait_for_output(f'subscribed /{topic}', timeout=20)
    deadline = time.monotonic() + 20.0
    while any(p.get_subscription_count() < 1 for p in publishers):
        assert time.monotonic() < deadline, 'recorder subscriptions never matched'
        time.sleep(0.05)
    time.sleep(0.3)

    count = batch * batches
    index = np.arange(count)
    stamps = [contract.sample_stamp_ns(n, 10_000.0, 1_700_000_000 * 10**9) for n in index]
    leg_force = np.stack([index + 0.1 * i for i in range(6)], axis=1)
    force = -2.0 * leg_force
    action = (index % 4).astype(np.uint8)
    latency = 1000 + index
    t0 = time.perf_counter()
    for b in range(batches):
        rows = slice(b * batch, (b + 1) * batch)
        header_stamp = divmod(stamps[rows.start], 10**9)
        if b != lost:
            msg = SensorFrameBatch(first_sample_index=rows.start, count=batch,
                                   stamp_ns=stamps[rows], leg_force=leg_force[rows].ravel(),
                                   applied_force=force[rows].ravel(),
                                   base_accel=np.zeros(6 * batch),
                                   payload_accel=-leg_force[rows].ravel())
            msg.header.stamp.sec, msg.header.stamp.nanosec = header_stamp
            msg.header.frame_id = contract.RIG_FRAME
            frame_batches.publish(msg)
        cmd = ActuatorCommandBatch(first_sample_index=rows.start, count=batch,
                                   stamp_ns=stamps[rows], force=force[rows].ravel(),
                                   safe_state=[False] * batch, action=action[rows].tolist(),
                                   within_period=(index[rows] % 7 != 0).tolist(),
                                   latency_ns=latency[rows].tolist())
        cmd.header.stamp.sec, cmd.header.stamp.nanosec = header_stamp
        command_batches.publish(cmd)
        thin = SensorFrame(sample_index=rows.start, leg_force=leg_force[rows.start])
        thin.header.stamp.sec, thin.header.stamp.nanosec = header_stamp
        frames.publish(thin)
        target = t0 + (b + 1) / 100.0
        while time.perf_counter() < target:
            pass
    time.sleep(0.5)
    code = proc.stop(timeout=15)
    node.destroy_node()
    out = proc.log_path.read_text()
    assert code == 0, out
    assert _closing_report(out, 'missing samples') == {
        '/sensor_frame_batch': batch, '/actuator_command_batch': 0}, out
    assert _closing_report(out, 'samples') == {
        '/sensor_frame_batch': count - batch, '/actuator_command_batch': count,
        '/sensor_frame': batches}, out
    assert "thinned (every sample in a batch topic, gaps not counted) " \
           "{'/sensor_frame': '/sensor_frame_batch'}" in out, out

    with open_bag(bag) as b:
        assert b.info.counts == {'/sensor_frame_batch': batches - 1,
                                 '/actuator_command_batch': batches, '/sensor_frame': batches}
        s = read_sensor_frames(b)
        c = read_actuator_commands(b)
    kept = (index < lost * batch) | (index >= (lost + 1) * batch)
    assert s.topic == '/sensor_frame_batch'
    np.testing.assert_array_equal(s.sample_index, index[kept])
    np.testing.assert_array_equal(s.stamps_ns, np.array(stamps)[kept])
    np.testing.assert_array_equal(s.leg_force, leg_force[kept])
    np.testing.assert_array_equal(s.applied_force, force[kept])
    np.testing.assert_array_equal(s.payload_accel, -leg_force[kept])
    np.testing.assert_array_equal(c.sample_index, index)
    np.testing.assert_array_equal(c.force, force)
    np.testing.assert_array_equal(c.action, action)
    np.testing.assert_array_equal(c.within_period, index % 7 != 0)
    np.testing.assert_array_equal(c.latency_ns, latency)
    assert not c.safe_state.any()
