"""Bag library: round trips (mcap, sqlite3, split), interoperability with rclpy and mcap's
ros2 decoder, and the tools' errors on bad bags (subprocess: message, no traceback, exit 2).
"""
import os
import subprocess

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Imu

from iso_interfaces.msg import ActuatorCommand, ControllerStatus, SensorFrame

from conftest import installed_executable
from iso_bags import (BagWriter, SuiteTypesError, TopicNotFoundError, encode_actuator_command,
                      encode_sensor_frame, open_bag, read_actuator_commands, read_sensor_frames,
                      suite_typestore)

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
        assert bytes(store.serialize_cdr(store.deserialize_cdr(raw, 'iso_interfaces/msg/SensorFrame'),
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
