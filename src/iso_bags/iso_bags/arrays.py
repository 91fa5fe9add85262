"""The suite's per-sample messages as numpy arrays, and back.

A session's samples are in a bag in one of two forms: one SensorFrame / ActuatorCommand per
sample (the node loop), or SensorFrameBatch / ActuatorCommandBatch messages that each carry
consecutive samples (an in-process loop, whose per-sample topics then carry every N-th
sample only). ``read_sensor_frames`` and ``read_actuator_commands`` return the same
per-sample arrays from either; without a topic named they take the batch topic if the bag
has messages on it, else the per-sample one, so the tools work unchanged on both kinds of
session.

SensorFrame and ActuatorCommand have a fixed layout after their header (uint64 index, then
float64 arrays), so they are packed and unpacked with ``struct`` directly on the CDR bytes
(little-endian CDR as ROS 2 writes it, see cdr.py), ~10x faster than generic
deserialization; the batches' sequences are taken as numpy views of the bytes. A message in
any other encoding goes through the typestore. The test suite checks both against rclpy's
and rosbags' serializers.
"""

from __future__ import annotations

import dataclasses
import struct

import numpy as np

from iso_controller import topics as contract

from .cdr import CDR_LE, body_offset, header_bytes, read_sequence, sequence_bytes
from .errors import BagCorruptError
from .reader import Bag, resolve_topic

__all__ = ['SensorFrames', 'ActuatorCommands', 'read_sensor_frames', 'read_actuator_commands',
           'encode_sensor_frame', 'encode_actuator_command', 'encode_sensor_frame_batch',
           'encode_actuator_command_batch', 'SENSOR_FRAME_TYPE', 'ACTUATOR_COMMAND_TYPE',
           'SENSOR_FRAME_BATCH_TYPE', 'ACTUATOR_COMMAND_BATCH_TYPE']

SENSOR_FRAME_TYPE = contract.MESSAGE_TYPES[contract.SENSOR_FRAME_TOPIC]
ACTUATOR_COMMAND_TYPE = contract.MESSAGE_TYPES[contract.ACTUATOR_COMMAND_TOPIC]
SENSOR_FRAME_BATCH_TYPE = contract.MESSAGE_TYPES[contract.SENSOR_FRAME_BATCH_TOPIC]
ACTUATOR_COMMAND_BATCH_TYPE = contract.MESSAGE_TYPES[contract.ACTUATOR_COMMAND_BATCH_TOPIC]
_SENSOR_BODY = struct.Struct('<Q24d')      # index; leg, applied, base, payload
_COMMAND_BODY = struct.Struct('<Q6d?')
_BATCH_HEAD = struct.Struct('<QI')         # first_sample_index, count
_I64 = np.dtype('<i8')
_F64 = np.dtype('<f8')
_BOOL = np.dtype('?')
_U8 = np.dtype('u1')
_SENSOR_CHANNELS = ('leg_force', 'applied_force', 'base_accel', 'payload_accel')
#: ActuatorCommandBatch's per-sample fields that ActuatorCommand does not have; a batch may
#: leave them empty (not measured).
_COMMAND_EXTRAS = (('action', _U8), ('within_period', _BOOL), ('latency_ns', _I64))


@dataclasses.dataclass
class SensorFrames:
    """The sensor samples of a bag, one row per sample, in bag order.

    Attributes:
        stamps_ns: sample stamps (header stamp, or the batch's stamp_ns), int64 ns.
        bag_time_ns: bag (receive/write) timestamps of the message that carried the sample,
            int64 ns (the same for every sample of a batch).
        sample_index: source sample index, uint64.
        leg_force: (N, 6) axial leg forces, N.
        applied_force: (N, 6) force the actuators held over the interval ending there, N.
        base_accel: (N, 6) base acceleration [m/s^2 x3, rad/s^2 x3].
        payload_accel: (N, 6) payload acceleration, same layout.
        topic: the bag topic read.
    """

    stamps_ns: np.ndarray
    bag_time_ns: np.ndarray
    sample_index: np.ndarray
    leg_force: np.ndarray
    applied_force: np.ndarray
    base_accel: np.ndarray
    payload_accel: np.ndarray
    topic: str = ''

    def __len__(self):
        return self.stamps_ns.size

    def sample_rate_hz(self) -> float:
        """Sample rate from the median stamp interval, Hz (nan for fewer than 2 samples)."""
        if len(self) < 2:
            return float('nan')
        return 1e9 / float(np.median(np.diff(self.stamps_ns)))


@dataclasses.dataclass
class ActuatorCommands:
    """The actuator commands of a bag, one row per sample: stamps_ns, bag_time_ns,
    sample_index, force (N, 6) N, safe_state (N,) bool; topic: the bag topic read.

    From ActuatorCommandBatch messages also, if every batch carries them (else None):
    action (N,) uint8 (ActuatorCommandBatch.ACTION_*), within_period (N,) bool, latency_ns
    (N,) int64.
    """

    stamps_ns: np.ndarray
    bag_time_ns: np.ndarray
    sample_index: np.ndarray
    force: np.ndarray
    safe_state: np.ndarray
    action: np.ndarray | None = None
    within_period: np.ndarray | None = None
    latency_ns: np.ndarray | None = None
    topic: str = ''

    def __len__(self):
        return self.stamps_ns.size


def _source(bag: Bag, topic: str | None, per_sample: str, batch: str) -> tuple[str, bool]:
    """(topic to read, whether it holds batches). None: the batch topic if it has messages,
    else the per-sample topic; a named topic is read as the type it has in the bag."""
    if topic is None:
        name = resolve_topic(bag.info.topics, batch)
        topic = batch if name is not None and bag.info.counts.get(name, 0) > 0 else per_sample
    name = resolve_topic(bag.info.topics, topic)
    holds_batches = name is not None and bag.info.topics[name] in (
        SENSOR_FRAME_BATCH_TYPE, ACTUATOR_COMMAND_BATCH_TYPE)
    return topic, holds_batches


def _malformed(bag: Bag, msgtype: str, name: str, error) -> BagCorruptError:
    return BagCorruptError(f'{bag.path}: a {msgtype} message on {name} is malformed ({error})')


def _collect(bag: Bag, name: str, msgtype: str, body: struct.Struct, generic):
    stamps, bag_times, rows = [], [], []
    for _, _, stamp, raw in bag.raw_messages([name]):
        try:
            if raw[:4] == CDR_LE:
                sec, nsec, offset = body_offset(raw)
                values = body.unpack_from(raw, offset)
            else:
                msg = bag.typestore.deserialize_cdr(raw, msgtype)
                sec, nsec, values = msg.header.stamp.sec, msg.header.stamp.nanosec, generic(msg)
        except (struct.error, ValueError, IndexError) as error:
            raise _malformed(bag, msgtype, name, error) from None
        stamps.append(sec * 1_000_000_000 + nsec)
        bag_times.append(stamp)
        rows.append(values)
    return (np.asarray(stamps, dtype=np.int64), np.asarray(bag_times, dtype=np.int64), rows)


def _decode_batch(raw, fields) -> tuple[int, int, dict]:
    """(first_sample_index, count, {field: array}) of a little-endian CDR batch message;
    fields: (name, dtype) of its sequences in order."""
    _, _, offset = body_offset(raw)
    first, count = _BATCH_HEAD.unpack_from(raw, offset)
    offset += _BATCH_HEAD.size
    values = {}
    for field, dtype in fields:
        values[field], offset = read_sequence(raw, offset, dtype)
    return first, count, values


def _collect_batches(bag: Bag, name: str, msgtype: str, fields, per_sample_width: dict):
    """Every batch on `name` expanded: (stamps, bag_times, sample_index, {field: array}).

    per_sample_width: values per sample of each field (6 for the leg and axis arrays);
    a field in _COMMAND_EXTRAS may also be empty (absent), and is then None in the result
    unless every batch carried it."""
    extras = {f for f, _ in _COMMAND_EXTRAS}
    parts = {field: [] for field, _ in fields}
    stamps, bag_times, index = [], [], []
    for _, _, stamp, raw in bag.raw_messages([name]):
        try:
            if raw[:4] == CDR_LE:
                first, count, values = _decode_batch(raw, fields)
            else:
                msg = bag.typestore.deserialize_cdr(raw, msgtype)
                first, count = msg.first_sample_index, msg.count
                values = {field: np.asarray(getattr(msg, field), dtype=dtype)
                          for field, dtype in fields}
            for field, _ in fields:
                size = values[field].size
                width = per_sample_width.get(field, 1)
                if size != count * width and not (field in extras and size == 0):
                    raise ValueError(f'{field} has {size} values for {count} samples')
        except (struct.error, ValueError, IndexError) as error:
            raise _malformed(bag, msgtype, name, error) from None
        index.append(np.arange(first, first + count, dtype=np.uint64))
        bag_times.append(np.full(count, stamp, dtype=np.int64))
        for field, _ in fields:
            parts[field].append(values[field])
    out = {}
    for field, dtype in fields:
        width = per_sample_width.get(field, 1)
        chunks = parts[field]
        if field in extras and any(c.size == 0 for c, i in zip(chunks, index) if i.size):
            out[field] = None
            continue
        joined = np.concatenate(chunks) if chunks else np.empty(0, dtype)
        out[field] = joined.reshape(-1, width) if width > 1 else joined
    stamps = out.pop('stamp_ns')
    return (stamps.astype(np.int64), _join(bag_times, np.int64), _join(index, np.uint64), out)


def _join(chunks, dtype) -> np.ndarray:
    return np.concatenate(chunks) if chunks else np.empty(0, dtype)


def read_sensor_frames(bag: Bag, topic: str | None = None) -> SensorFrames:
    """Every sensor sample of `topic` as arrays (see SensorFrames for units).

    topic: a SensorFrame or a SensorFrameBatch topic; None: topics.SENSOR_FRAME_BATCH_TOPIC
    if the bag has messages on it, else topics.SENSOR_FRAME_TOPIC.
    """
    topic, batches = _source(bag, topic, contract.SENSOR_FRAME_TOPIC,
                             contract.SENSOR_FRAME_BATCH_TOPIC)
    if batches:
        name = bag.topic(topic, SENSOR_FRAME_BATCH_TYPE)
        fields = [('stamp_ns', _I64)] + [(c, _F64) for c in _SENSOR_CHANNELS]
        stamps, bag_times, index, values = _collect_batches(
            bag, name, SENSOR_FRAME_BATCH_TYPE, fields, {c: 6 for c in _SENSOR_CHANNELS})
        return SensorFrames(stamps, bag_times, index, *(values[c] for c in _SENSOR_CHANNELS),
                            topic=name)
    name = bag.topic(topic, SENSOR_FRAME_TYPE)
    stamps, bag_times, rows = _collect(
        bag, name, SENSOR_FRAME_TYPE, _SENSOR_BODY,
        lambda m: (m.sample_index, *m.leg_force, *m.applied_force, *m.base_accel,
                   *m.payload_accel))
    index = np.array([r[0] for r in rows], dtype=np.uint64)
    values = np.array([r[1:] for r in rows], dtype=float).reshape(-1, 24)
    return SensorFrames(stamps, bag_times, index, *(values[:, k:k + 6].copy()
                                                     for k in range(0, 24, 6)), topic=name)


def read_actuator_commands(bag: Bag, topic: str | None = None) -> ActuatorCommands:
    """Every actuator command of `topic` as arrays (force in N).

    topic: an ActuatorCommand or an ActuatorCommandBatch topic; None:
    topics.ACTUATOR_COMMAND_BATCH_TOPIC if the bag has messages on it, else
    topics.ACTUATOR_COMMAND_TOPIC.
    """
    topic, batches = _source(bag, topic, contract.ACTUATOR_COMMAND_TOPIC,
                             contract.ACTUATOR_COMMAND_BATCH_TOPIC)
    if batches:
        name = bag.topic(topic, ACTUATOR_COMMAND_BATCH_TYPE)
        fields = [('stamp_ns', _I64), ('force', _F64), ('safe_state', _BOOL),
                  *_COMMAND_EXTRAS]
        stamps, bag_times, index, values = _collect_batches(
            bag, name, ACTUATOR_COMMAND_BATCH_TYPE, fields, {'force': 6})
        return ActuatorCommands(stamps, bag_times, index, values['force'],
                                values['safe_state'], action=values['action'],
                                within_period=values['within_period'],
                                latency_ns=values['latency_ns'], topic=name)
    name = bag.topic(topic, ACTUATOR_COMMAND_TYPE)
    stamps, bag_times, rows = _collect(
        bag, name, ACTUATOR_COMMAND_TYPE, _COMMAND_BODY,
        lambda m: (m.sample_index, *m.force, m.safe_state))
    index = np.array([r[0] for r in rows], dtype=np.uint64)
    force = np.array([r[1:7] for r in rows], dtype=float).reshape(-1, 6)
    safe = np.array([r[7] for r in rows], dtype=bool)
    return ActuatorCommands(stamps, bag_times, index, force, safe, topic=name)


def encode_sensor_frame(stamp_ns: int, sample_index: int, leg_force, base_accel,
                        payload_accel, applied_force=(0.0,) * 6,
                        frame_id: str = contract.RIG_FRAME) -> bytes:
    """CDR bytes of an iso_interfaces/msg/SensorFrame (forces N, accelerations SI)."""
    return header_bytes(stamp_ns, frame_id) + _SENSOR_BODY.pack(
        int(sample_index), *map(float, leg_force), *map(float, applied_force),
        *map(float, base_accel), *map(float, payload_accel))


def encode_actuator_command(stamp_ns: int, sample_index: int, force, safe_state: bool = False,
                            frame_id: str = contract.RIG_FRAME) -> bytes:
    """CDR bytes of an iso_interfaces/msg/ActuatorCommand (force N)."""
    return header_bytes(stamp_ns, frame_id) + _COMMAND_BODY.pack(
        int(sample_index), *map(float, force), bool(safe_state))


def _batch_bytes(first_sample_index: int, stamps_ns, sequences, frame_id: str) -> bytes:
    stamps_ns = np.asarray(stamps_ns, dtype=_I64).reshape(-1)
    head = header_bytes(int(stamps_ns[0]) if stamps_ns.size else 0, frame_id)
    out = [head, _BATCH_HEAD.pack(int(first_sample_index), stamps_ns.size)]
    offset = len(head) + _BATCH_HEAD.size
    for values, dtype in [(stamps_ns, _I64), *sequences]:
        out.append(sequence_bytes(offset, values, dtype))
        offset += len(out[-1])
    return b''.join(out)


def encode_sensor_frame_batch(first_sample_index: int, stamps_ns, leg_force, base_accel,
                              payload_accel, applied_force=None,
                              frame_id: str = contract.RIG_FRAME) -> bytes:
    """CDR bytes of an iso_interfaces/msg/SensorFrameBatch of len(stamps_ns) samples.

    leg_force, base_accel, payload_accel, applied_force: (count, 6) arrays in SensorFrame's
    units (applied_force None: zeros); the header stamp is the first sample's.
    """
    count = np.asarray(stamps_ns).size
    if applied_force is None:
        applied_force = np.zeros((count, 6))
    channels = (leg_force, applied_force, base_accel, payload_accel)
    return _batch_bytes(first_sample_index, stamps_ns, [(c, _F64) for c in channels], frame_id)


def encode_actuator_command_batch(first_sample_index: int, stamps_ns, force, safe_state=None,
                                  action=None, within_period=None, latency_ns=None,
                                  frame_id: str = contract.RIG_FRAME) -> bytes:
    """CDR bytes of an iso_interfaces/msg/ActuatorCommandBatch of len(stamps_ns) samples.

    force: (count, 6) N; safe_state None: all False; action, within_period, latency_ns None:
    left empty (not measured).
    """
    count = np.asarray(stamps_ns).size
    if safe_state is None:
        safe_state = np.zeros(count, dtype=bool)
    empty = np.empty(0)
    sequences = [(force, _F64), (safe_state, _BOOL),
                 *((empty if v is None else v, dtype) for v, (_, dtype) in
                   zip((action, within_period, latency_ns), _COMMAND_EXTRAS))]
    return _batch_bytes(first_sample_index, stamps_ns, sequences, frame_id)
