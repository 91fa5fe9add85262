"""Bag library: round trips (mcap, sqlite3, split), interoperability with rclpy and mcap's
ros2 decoder, the batch messages of an in-process loop expanded to per-sample arrays, and the
tools' errors on bad bags (subprocess: message, no traceback, exit 2).
"""
import os
import subprocess

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Imu

from iso_interfaces.msg import (ActuatorCommand, ActuatorCommandBatch, ControllerStatus,
                                SensorFrame, SensorFrameBatch)

from conftest import installed_executable
from iso_bags import (BagCorruptError, BagWriteError, BagWriter, SuiteTypesError,
                      TopicNotFoundError,
                      encode_actuator_command, encode_actuator_command_batch,
                      encode_sensor_frame, encode_sensor_frame_batch, open_bag,
                      read_actuator_commands, read_sensor_frames, suite_typestore,
                      write_session)

START_NS = 1_700_000_000_123_456_789


def _messages(count=300):
    """(topic, type, class, bag time ns, rclpy message): every kind the suite records."""
    rng = np.random.default_rng(1)
    out = []
    for n in range(count):
        stamp = START_NS + n * 1_000_000 + int(rng.integers(0, 1000))
        sec, nsec = divmod(stamp, 1_000_000_000)
        frame = SensorFrame(sample_index=n, leg_force=rng.standard_normal(6),
                            base_accel=rng.standard_normal(6),
                            payload_accel=rng.standard_normal(6))
        frame.header.stamp.sec, frame.header.stamp.nanosec = sec, nsec
        frame.header.frame_id = 'rig'
        out.append(('/sensor_frame', 'iso_interfaces/msg/SensorFrame', SensorFrame, stamp, frame))
        cmd = ActuatorCommand(sample_index=n, force=rng.standard_normal(6),
                              safe_state=bool(n % 2))
        cmd.header = frame.header
        out.append(('/actuator_command', 'iso_interfaces/msg/ActuatorCommand', ActuatorCommand,
                    stamp + 1, cmd))
        wrench = WrenchStamped()
        wrench.header.stamp = frame.header.stamp
        wrench.header.frame_id = 'leg_1'
        wrench.wrench.force.z = float(frame.leg_force[0])
        out.append(('/legs/leg_1/force', 'geometry_msgs/msg/WrenchStamped', WrenchStamped,
                    stamp + 2, wrench))
        if n % 10 == 0:
            imu = Imu()
            imu.header.frame_id = 'payload_plate'
            imu.linear_acceleration.z = float(n)
            imu.orientation_covariance[0] = -1.0
            out.append(('/payload/imu', 'sensor_msgs/msg/Imu', Imu, stamp + 3, imu))
            status = ControllerStatus(mode=f'isotropic-{n}', eta=0.5, samples=n,
                                      g_p=rng.standard_normal(6))
            out.append(('/controller/status', 'iso_interfaces/msg/ControllerStatus',
                        ControllerStatus, stamp + 4, status))
            diag = DiagnosticArray(status=[DiagnosticStatus(
                level=b'\x01', name='loop', message='late',
                values=[KeyValue(key='late', value=str(n))])])
            out.append(('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', DiagnosticArray,
                        stamp + 5, diag))
    return out


def _write(path, messages, storage, **options):
    """Write the messages serialized by rclpy; returns the bytes written, in order.

    (rclpy leaves CDR padding bytes uninitialised, so one message serialized twice can
    differ in its padding: the bytes are compared with what was written.)"""
    written = []
    with BagWriter(path, storage=storage, **options) as writer:
        for topic, msgtype, *_ in messages:
            writer.add_topic(topic, msgtype)
        for topic, _, _, stamp, msg in messages:
            written.append(serialize_message(msg))
            writer.write(topic, stamp, written[-1])
    return written


@pytest.mark.parametrize('options', [{}, {'split_size_bytes': 20_000},
                                     {'split_duration_s': 0.07}], ids=['single', 'size', 'time'])
@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_round_trip_identical_messages(tmp_path, storage, options):
    messages = _messages()
    path = tmp_path / 'bag'
    written = _write(path, messages, storage, **options)
    files = sorted(p.name for p in path.iterdir() if p.name != 'metadata.yaml')
    if options:
        assert len(files) > 2, files          # really split
    with open_bag(path) as bag:
        assert bag.info.storage == storage
        assert bag.info.message_count == len(messages)
        assert bag.info.start_ns == messages[0][3]
        back = list(bag.raw_messages())
        types = dict(bag.info.topics)
    assert len(back) == len(messages)
    order = sorted(range(len(messages)), key=lambda k: messages[k][3])
    for k, (btopic, btype, bstamp, raw) in zip(order, back):
        topic, msgtype, cls, stamp, msg = messages[k]
        assert (btopic, btype, bstamp) == (topic, msgtype, stamp)
        assert types[btopic] == msgtype
        assert bytes(raw) == written[k]
        assert deserialize_message(bytes(raw), cls) == msg


def test_metadata_lists_every_split_file(tmp_path):
    from ruamel.yaml import YAML

    messages = _messages()
    _write(tmp_path / 'bag', messages, 'mcap', split_size_bytes=20_000)
    info = YAML(typ='safe').load((tmp_path / 'bag' / 'metadata.yaml').read_text())[
        'rosbag2_bagfile_information']
    assert info['version'] == 9
    assert info['storage_identifier'] == 'mcap'
    on_disk = sorted(p.name for p in (tmp_path / 'bag').glob('*.mcap'))
    assert sorted(info['relative_file_paths']) == on_disk
    assert sum(f['message_count'] for f in info['files']) == len(messages)
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in info['topics_with_message_count']}
    assert counts['/sensor_frame'] == sum(1 for m in messages if m[0] == '/sensor_frame')
    hashes = {t['topic_metadata']['name']: t['topic_metadata']['type_description_hash']
              for t in info['topics_with_message_count']}
    assert hashes['/sensor_frame'] == suite_typestore().hash_rihs01(
        'iso_interfaces/msg/SensorFrame')


def test_mcap_readable_by_rclpy_and_mcap_ros2(tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    store = suite_typestore()
    cls = store.types['iso_interfaces/msg/SensorFrame']
    header = store.types['std_msgs/msg/Header']
    time_cls = store.types['builtin_interfaces/msg/Time']
    rng = np.random.default_rng(2)
    rows = rng.standard_normal((50, 24))
    with BagWriter(tmp_path / 'bag') as writer:
        writer.add_topic('/sensor_frame', 'iso_interfaces/msg/SensorFrame')
        for n, row in enumerate(rows):
            msg = cls(header=header(stamp=time_cls(sec=n, nanosec=7), frame_id='rig'),
                      sample_index=n, leg_force=row[:6], base_accel=row[6:12],
                      payload_accel=row[12:18], applied_force=row[18:])
            writer.write_message('/sensor_frame', START_NS + n, msg)
    mcap_file = next((tmp_path / 'bag').glob('*.mcap'))
    with open(mcap_file, 'rb') as stream:
        decoded = list(make_reader(stream, decoder_factories=[DecoderFactory()])
                       .iter_decoded_messages())
    assert len(decoded) == len(rows)
    for n, (schema, channel, message, ros_msg) in enumerate(decoded):
        assert channel.topic == '/sensor_frame'
        assert schema.name == 'iso_interfaces/msg/SensorFrame'
        assert message.log_time == START_NS + n
        assert ros_msg.sample_index == n
        assert ros_msg.header.stamp.sec == n
        np.testing.assert_array_equal(ros_msg.payload_accel, rows[n, 12:18])
        np.testing.assert_array_equal(ros_msg.applied_force, rows[n, 18:])
    with open_bag(tmp_path / 'bag') as bag:
        for n, (_, _, _, raw) in enumerate(bag.raw_messages()):
            msg = deserialize_message(bytes(raw), SensorFrame)
            assert msg.sample_index == n and msg.header.frame_id == 'rig'
            np.testing.assert_array_equal(msg.leg_force, rows[n, :6])


def test_fast_codec_matches_rclpy(tmp_path):
    rng = np.random.default_rng(3)
    for frame_id in ('', 'rig', 'payload_plate', 'x' * 13):
        values = rng.standard_normal(24)
        raw = encode_sensor_frame(START_NS, 42, values[:6], values[6:12], values[12:18],
                                  applied_force=values[18:], frame_id=frame_id)
        ref = SensorFrame(sample_index=42, leg_force=values[:6], base_accel=values[6:12],
                          payload_accel=values[12:18], applied_force=values[18:])
        ref.header.stamp.sec, ref.header.stamp.nanosec = divmod(START_NS, 1_000_000_000)
        ref.header.frame_id = frame_id
        # rclpy leaves padding bytes uninitialised: compare decoded, and with rosbags' bytes
        assert deserialize_message(raw, SensorFrame) == ref
        store = suite_typestore()
        assert bytes(store.serialize_cdr(
            store.deserialize_cdr(raw, 'iso_interfaces/msg/SensorFrame'),
            'iso_interfaces/msg/SensorFrame')) == raw
        cmd = ActuatorCommand(sample_index=7, force=values[:6], safe_state=True)
        cmd.header = ref.header
        assert deserialize_message(encode_actuator_command(START_NS, 7, values[:6], True,
                                                           frame_id), ActuatorCommand) == cmd
    messages = _messages(40)
    _write(tmp_path / 'bag', messages, 'sqlite3')
    with open_bag(tmp_path / 'bag') as bag:
        frames = read_sensor_frames(bag)
        commands = read_actuator_commands(bag)
    sent = [m[4] for m in messages if m[0] == '/sensor_frame']
    np.testing.assert_array_equal(frames.leg_force, [m.leg_force for m in sent])
    np.testing.assert_array_equal(frames.payload_accel, [m.payload_accel for m in sent])
    assert list(frames.stamps_ns) == [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
                                      for m in sent]
    sent_cmd = [m[4] for m in messages if m[0] == '/actuator_command']
    np.testing.assert_array_equal(commands.force, [m.force for m in sent_cmd])
    assert list(commands.safe_state) == [m.safe_state for m in sent_cmd]


# -- batches (in-process loop) ---------------------------------------------------------------

SENSOR_BATCH = 'iso_interfaces/msg/SensorFrameBatch'
COMMAND_BATCH = 'iso_interfaces/msg/ActuatorCommandBatch'


def _batch_pair(first, count, rng, frame_id='rig', extras=True):
    """(sensor channels (4, count, 6), command fields, rclpy SensorFrameBatch,
    rclpy ActuatorCommandBatch) of `count` samples from index `first`."""
    stamps = START_NS + first * 100_000 + np.arange(count, dtype=np.int64) * 100_000
    ch = rng.standard_normal((4, count, 6))
    cmd = {'force': rng.standard_normal((count, 6)), 'safe_state': rng.random(count) < 0.5,
           'action': rng.integers(0, 4, count).astype(np.uint8) if extras else None,
           'within_period': rng.random(count) < 0.5 if extras else None,
           'latency_ns': rng.integers(0, 10**6, count) if extras else None}
    frame = SensorFrameBatch(first_sample_index=first, count=count, stamp_ns=stamps.tolist(),
                             leg_force=ch[0].ravel().tolist(),
                             applied_force=ch[1].ravel().tolist(),
                             base_accel=ch[2].ravel().tolist(),
                             payload_accel=ch[3].ravel().tolist())
    frame.header.stamp.sec, frame.header.stamp.nanosec = divmod(
        int(stamps[0]) if count else 0, 1_000_000_000)
    frame.header.frame_id = frame_id
    command = ActuatorCommandBatch(first_sample_index=first, count=count,
                                   stamp_ns=stamps.tolist(), force=cmd['force'].ravel().tolist(),
                                   safe_state=cmd['safe_state'].tolist())
    if extras:
        command.action = cmd['action'].tolist()
        command.within_period = cmd['within_period'].tolist()
        command.latency_ns = cmd['latency_ns'].tolist()
    command.header = frame.header
    return stamps, ch, cmd, frame, command


def _rosbags_batch(store, msg, typename):
    """The rosbags message of an rclpy batch message, field by field."""
    types = store.types
    header = types['std_msgs/msg/Header'](
        stamp=types['builtin_interfaces/msg/Time'](sec=msg.header.stamp.sec,
                                                   nanosec=msg.header.stamp.nanosec),
        frame_id=msg.header.frame_id)
    sequences = {name: np.asarray(getattr(msg, name)) for name in msg.get_fields_and_field_types()
                 if name not in ('header', 'first_sample_index', 'count')}
    return types[typename](header=header, first_sample_index=msg.first_sample_index,
                           count=msg.count, **sequences)


@pytest.mark.parametrize('count', [0, 1, 3, 50])
def test_batch_codec_matches_rclpy_and_rosbags(count):
    """The fast batch encoders against rclpy's deserializer and rosbags' serializer, for
    frame_ids of every length mod 8 (they move the 8-byte alignment) and empty batches (an
    empty float64[] adds no alignment padding)."""
    rng = np.random.default_rng(count)
    store = suite_typestore()
    for frame_id in ('', 'rig', 'payload_plate', 'x' * 13, 'ab'):
        for extras in (True, False):
            stamps, ch, cmd, frame, command = _batch_pair(42, count, rng, frame_id, extras)
            raw = encode_sensor_frame_batch(42, stamps, ch[0], ch[2], ch[3],
                                            applied_force=ch[1], frame_id=frame_id)
            assert deserialize_message(raw, SensorFrameBatch) == frame
            assert bytes(store.serialize_cdr(_rosbags_batch(store, frame, SENSOR_BATCH),
                                             SENSOR_BATCH)) == raw
            raw = encode_actuator_command_batch(42, stamps, cmd['force'], cmd['safe_state'],
                                                cmd['action'], cmd['within_period'],
                                                cmd['latency_ns'], frame_id=frame_id)
            assert deserialize_message(raw, ActuatorCommandBatch) == command
            assert bytes(store.serialize_cdr(_rosbags_batch(store, command, COMMAND_BATCH),
                                             COMMAND_BATCH)) == raw


def test_batches_read_as_samples_from_rclpy_and_rosbags_bytes(tmp_path):
    """Batches serialized by rclpy (which may append unused bytes) and by rosbags, in one bag,
    come out as the per-sample arrays SensorFrame messages would give, row by row."""
    rng = np.random.default_rng(4)
    store = suite_typestore()
    spans = [(0, 7), (7, 0), (7, 1), (8, 30), (38, 5)]
    expected = []
    with BagWriter(tmp_path / 'bag', storage='sqlite3') as writer:
        writer.add_topic('/sensor_frame_batch', SENSOR_BATCH)
        writer.add_topic('/actuator_command_batch', COMMAND_BATCH)
        for k, (first, count) in enumerate(spans):
            stamps, ch, cmd, frame, command = _batch_pair(first, count, rng,
                                                          frame_id='rig' * (k + 1))
            expected.append((stamps, ch, cmd))
            if k % 2:     # rosbags' bytes
                frame_raw = store.serialize_cdr(_rosbags_batch(store, frame, SENSOR_BATCH),
                                                SENSOR_BATCH)
                command_raw = store.serialize_cdr(_rosbags_batch(store, command, COMMAND_BATCH),
                                                  COMMAND_BATCH)
            else:
                frame_raw, command_raw = serialize_message(frame), serialize_message(command)
            writer.write('/sensor_frame_batch', START_NS + k, frame_raw)
            writer.write('/actuator_command_batch', START_NS + k, command_raw)
    with open_bag(tmp_path / 'bag') as bag:
        frames = read_sensor_frames(bag)
        commands = read_actuator_commands(bag)
    total = sum(c for _, c in spans)
    assert frames.topic == '/sensor_frame_batch' and len(frames) == total
    np.testing.assert_array_equal(frames.sample_index, np.arange(total))
    np.testing.assert_array_equal(frames.stamps_ns, np.concatenate([e[0] for e in expected]))
    np.testing.assert_array_equal(frames.bag_time_ns, np.repeat(
        START_NS + np.arange(len(spans)), [c for _, c in spans]))
    for k, name in enumerate(('leg_force', 'applied_force', 'base_accel', 'payload_accel')):
        np.testing.assert_array_equal(getattr(frames, name),
                                      np.concatenate([e[1][k] for e in expected]))
    assert commands.topic == '/actuator_command_batch' and len(commands) == total
    np.testing.assert_array_equal(commands.sample_index, np.arange(total))
    for name in ('force', 'safe_state', 'action', 'within_period', 'latency_ns'):
        np.testing.assert_array_equal(getattr(commands, name),
                                      np.concatenate([e[2][name] for e in expected]))
    assert commands.action.dtype == np.uint8 and commands.latency_ns.dtype == np.int64


def test_batches_are_preferred_and_optional_fields_may_be_absent(tmp_path):
    rng = np.random.default_rng(6)
    count = 95
    leg, base, payload, command = rng.standard_normal((4, count, 6))
    plain = write_session(tmp_path / 'plain', 1000.0, leg, base, payload, command)
    batched = write_session(tmp_path / 'batched', 1000.0, leg, base, payload, command,
                            batch=10)
    with open_bag(plain) as a, open_bag(batched) as b:
        assert b.info.counts['/sensor_frame'] == 10 and b.info.counts['/sensor_frame_batch'] == 10
        want, got = read_sensor_frames(a), read_sensor_frames(b)
        want_cmd, got_cmd = read_actuator_commands(a), read_actuator_commands(b)
        thinned = read_sensor_frames(b, 'sensor_frame')       # a topic named: that one
        thinned_cmd = read_actuator_commands(b, '/actuator_command')
    for name in ('stamps_ns', 'sample_index', 'leg_force', 'applied_force', 'base_accel',
                 'payload_accel'):
        np.testing.assert_array_equal(getattr(got, name), getattr(want, name))
    for name in ('stamps_ns', 'sample_index', 'force', 'safe_state'):
        np.testing.assert_array_equal(getattr(got_cmd, name), getattr(want_cmd, name))
    assert got_cmd.action is None and got_cmd.latency_ns is None    # encoded without them
    np.testing.assert_array_equal(thinned.sample_index, np.arange(0, count, 10))
    np.testing.assert_array_equal(thinned_cmd.sample_index, np.arange(0, count, 10))
    # a batch topic without messages: the per-sample topic is read
    with BagWriter(tmp_path / 'empty_batch') as writer:
        writer.add_topic('/sensor_frame_batch', SENSOR_BATCH)
        writer.add_topic('/sensor_frame', 'iso_interfaces/msg/SensorFrame')
        writer.write('/sensor_frame', START_NS, encode_sensor_frame(START_NS, 3, *leg[:3]))
    with open_bag(tmp_path / 'empty_batch') as bag:
        frames = read_sensor_frames(bag)
    assert frames.topic == '/sensor_frame' and list(frames.sample_index) == [3]


def test_malformed_batch_is_reported(tmp_path):
    store = suite_typestore()
    msg = store.deserialize_cdr(encode_sensor_frame_batch(
        0, [1, 2, 3], *np.zeros((3, 3, 6))), SENSOR_BATCH)
    msg.leg_force = np.zeros(12)                  # 3 samples need 18 values
    with BagWriter(tmp_path / 'bag') as writer:
        writer.add_topic('/sensor_frame_batch', SENSOR_BATCH)
        writer.write('/sensor_frame_batch', START_NS, store.serialize_cdr(msg, SENSOR_BATCH))
        writer.add_topic('/actuator_command_batch', COMMAND_BATCH)
        writer.write('/actuator_command_batch', START_NS,
                     encode_actuator_command_batch(0, [1, 2], np.zeros((2, 6)))[:60])
    with open_bag(tmp_path / 'bag') as bag:
        with pytest.raises(BagCorruptError, match='leg_force has 12 values for 3 samples'):
            read_sensor_frames(bag)
        with pytest.raises(BagCorruptError, match='ActuatorCommandBatch message on '
                                                  '/actuator_command_batch is malformed'):
            read_actuator_commands(bag)


def test_reader_errors_are_typed(tmp_path):
    messages = [m for m in _messages(5) if m[0] == '/legs/leg_1/force']
    _write(tmp_path / 'wrench', messages, 'mcap')
    with open_bag(tmp_path / 'wrench') as bag:
        with pytest.raises(SuiteTypesError, match='none of the suite'):
            read_sensor_frames(bag)
        with pytest.raises(TopicNotFoundError, match="no topic 'base/imu'"):
            bag.topic('base/imu', 'sensor_msgs/msg/Imu')


# -- the tools on bad bags -----------------------------------------------------------------

def _good_bag(path, storage='mcap'):
    _write(path, _messages(200), storage)
    return path


def _truncate(bag, storage):
    f = next(p for p in bag.iterdir() if p.suffix in ('.mcap', '.db3'))
    size = f.stat().st_size
    with open(f, 'r+b') as stream:
        stream.truncate(size // 2)


def _garble(bag, storage):
    f = next(p for p in bag.iterdir() if p.suffix in ('.mcap', '.db3'))
    f.write_bytes(os.urandom(f.stat().st_size))


def _bad_metadata(bag, storage):
    (bag / 'metadata.yaml').write_text('rosbag2_bagfile_information: [1, 2\n')


def _no_suite_types(path, storage):
    from std_msgs.msg import String

    with BagWriter(path, storage=storage) as writer:
        writer.add_topic('/chatter', 'std_msgs/msg/String')
        writer.write('/chatter', START_NS, serialize_message(String(data='hello')))


def _only_commands(path, storage):
    _write(path, [m for m in _messages(20) if m[0] == '/actuator_command'], storage)


CASES = {
    'missing': (None, ['no such bag']),
    'truncated': (_truncate, ['truncated or corrupt']),
    'garbage': (_garble, ['truncated or corrupt']),
    'bad-metadata': (_bad_metadata, ['metadata']),
    'no-suite-types': ('new', ["none of the suite's types", '/chatter [std_msgs/msg/String]']),
    'missing-topic': ('new-commands', ["no topic 'sensor_frame'", '/actuator_command']),
}


@pytest.mark.parametrize('tool, storage', [('iso_analyze', 'mcap'), ('iso_analyze', 'sqlite3'),
                                           ('iso_rerun', 'mcap')])
@pytest.mark.parametrize('case', list(CASES))
def test_tools_report_bad_bags_without_traceback(tmp_path, ros_env, tool, case, storage):
    damage, expected = CASES[case]
    bag = tmp_path / 'bag'
    if damage == 'new':
        _no_suite_types(bag, storage)
    elif damage == 'new-commands':
        _only_commands(bag, storage)
    elif damage is not None:
        _good_bag(bag, storage)
        damage(bag, storage)
    args = [installed_executable('iso_bags', tool), str(bag)]
    if tool == 'iso_analyze':
        args += ['--out', str(tmp_path / 'out'), '--no-plots']
    proc = subprocess.run(args, env=ros_env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    assert 'Traceback' not in proc.stderr
    assert proc.stderr.startswith(f'{tool}: error: {bag}'), proc.stderr
    assert any(text in proc.stderr for text in expected), proc.stderr


@pytest.mark.parametrize('split', [False, True])
def test_custom_data_reaches_the_metadata_and_iso_analyze_reports_a_loss(tmp_path, split):
    """The recorder's notes (custom_data) survive close, split or not, and a bag recorded
    with losses makes iso_analyze say so."""
    from iso_bags.cli.analyze import recording_note

    path = tmp_path / 'noted'
    with BagWriter(path, split_size_bytes=200 if split else None) as writer:
        writer.add_topic('/sensor_frame', 'iso_interfaces/msg/SensorFrame')
        for n in range(5):
            writer.write('/sensor_frame', START_NS + n, encode_sensor_frame(
                START_NS + n, n, [0.0] * 6, [0.0] * 6, [0.0] * 6))
        writer.set_custom_data('iso_record.complete', 'false')
        writer.set_custom_data('iso_record.missing_samples', '{"/sensor_frame": 3}')
    with pytest.raises(BagWriteError):
        writer.set_custom_data('late', 'x')                # closed: nothing to add to
    with open_bag(path) as bag:
        custom = bag.info.custom_data
    assert custom == {'iso_record.complete': 'false',
                      'iso_record.missing_samples': '{"/sensor_frame": 3}'}
    note = recording_note(custom)
    assert 'incomplete' in note and '/sensor_frame 3' in note
    assert recording_note({'iso_record.complete': 'true'}) is None
    assert recording_note({}) is None


def test_the_recorders_check_of_its_bag_names_a_topic_whose_count_differs(tmp_path):
    from types import SimpleNamespace

    from iso_bags.cli.record import verify_bag
    from iso_bags.monitor import IndexGapCounter

    path = tmp_path / 'checked'
    with BagWriter(path) as writer:
        writer.add_topic('/sensor_frame', 'iso_interfaces/msg/SensorFrame')
        for n in range(5):
            writer.write('/sensor_frame', START_NS + n, encode_sensor_frame(
                START_NS + n, n, [0.0] * 6, [0.0] * 6, [0.0] * 6))
    counted = IndexGapCounter()
    counted.add(0, 5)
    assert verify_bag(path, SimpleNamespace(gaps={'/sensor_frame': counted})) == ''
    counted.add(5, 2)                                   # the recorder counted 7
    text = verify_bag(path, SimpleNamespace(gaps={'/sensor_frame': counted}))
    assert '/sensor_frame: 5 samples in the bag, 7 recorded' == text
