"""The suite's per-sample messages as numpy arrays, and back.

SensorFrame and ActuatorCommand have a fixed layout after their header (uint64 index, then
float64 arrays), so they are packed and unpacked with ``struct`` directly on the CDR bytes
(little-endian CDR as ROS 2 writes it), ~10x faster than generic deserialization; a message
in any other encoding goes through the typestore. The test suite checks both against
rclpy's and rosbags' serializers.
"""

from __future__ import annotations

import dataclasses
import struct

import numpy as np

from iso_controller import topics as contract

from .cdr import CDR_LE, body_offset, header_bytes
from .errors import BagCorruptError
from .reader import Bag

__all__ = ['SensorFrames', 'ActuatorCommands', 'read_sensor_frames', 'read_actuator_commands',
           'encode_sensor_frame', 'encode_actuator_command', 'SENSOR_FRAME_TYPE',
           'ACTUATOR_COMMAND_TYPE']

SENSOR_FRAME_TYPE = contract.MESSAGE_TYPES[contract.SENSOR_FRAME_TOPIC]
ACTUATOR_COMMAND_TYPE = contract.MESSAGE_TYPES[contract.ACTUATOR_COMMAND_TOPIC]
_SENSOR_BODY = struct.Struct('<Q24d')      # index; leg, applied, base, payload
_COMMAND_BODY = struct.Struct('<Q6d?')


@dataclasses.dataclass
class SensorFrames:
    """SensorFrame messages of a bag, one row per message, in bag order.

    Attributes:
        stamps_ns: header stamps, int64 ns.
        bag_time_ns: bag (receive/write) timestamps, int64 ns.
        sample_index: source sample index, uint64.
        leg_force: (N, 6) axial leg forces, N.
        applied_force: (N, 6) force the actuators held over the interval ending there, N.
        base_accel: (N, 6) base acceleration [m/s^2 x3, rad/s^2 x3].
        payload_accel: (N, 6) payload acceleration, same layout.
    """

    stamps_ns: np.ndarray
    bag_time_ns: np.ndarray
    sample_index: np.ndarray
    leg_force: np.ndarray
    applied_force: np.ndarray
    base_accel: np.ndarray
    payload_accel: np.ndarray

    def __len__(self):
        return self.stamps_ns.size

    def sample_rate_hz(self) -> float:
        """Sample rate from the median stamp interval, Hz (nan for fewer than 2 samples)."""
        if len(self) < 2:
            return float('nan')
        return 1e9 / float(np.median(np.diff(self.stamps_ns)))


@dataclasses.dataclass
class ActuatorCommands:
    """ActuatorCommand messages: stamps_ns, bag_time_ns, sample_index, force (N, 6) N,
    safe_state (N,) bool."""

    stamps_ns: np.ndarray
    bag_time_ns: np.ndarray
    sample_index: np.ndarray
    force: np.ndarray
    safe_state: np.ndarray

    def __len__(self):
        return self.stamps_ns.size


def _collect(bag: Bag, topic: str, msgtype: str, body: struct.Struct, generic):
    name = bag.topic(topic, msgtype)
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
            raise BagCorruptError(f'{bag.path}: a {msgtype} message on {name} is malformed '
                                  f'({error})') from None
        stamps.append(sec * 1_000_000_000 + nsec)
        bag_times.append(stamp)
        rows.append(values)
    return (np.asarray(stamps, dtype=np.int64), np.asarray(bag_times, dtype=np.int64), rows)


def read_sensor_frames(bag: Bag, topic: str = contract.SENSOR_FRAME_TOPIC) -> SensorFrames:
    """All SensorFrame messages of `topic` as arrays (see SensorFrames for units)."""
    stamps, bag_times, rows = _collect(
        bag, topic, SENSOR_FRAME_TYPE, _SENSOR_BODY,
        lambda m: (m.sample_index, *m.leg_force, *m.applied_force, *m.base_accel,
                   *m.payload_accel))
    index = np.array([r[0] for r in rows], dtype=np.uint64)
    values = np.array([r[1:] for r in rows], dtype=float).reshape(-1, 24)
    return SensorFrames(stamps, bag_times, index, *(values[:, k:k + 6].copy()
                                                     for k in range(0, 24, 6)))


def read_actuator_commands(bag: Bag, topic: str = contract.ACTUATOR_COMMAND_TOPIC) \
        -> ActuatorCommands:
    """All ActuatorCommand messages of `topic` as arrays (force in N)."""
    stamps, bag_times, rows = _collect(
        bag, topic, ACTUATOR_COMMAND_TYPE, _COMMAND_BODY,
        lambda m: (m.sample_index, *m.force, m.safe_state))
    index = np.array([r[0] for r in rows], dtype=np.uint64)
    force = np.array([r[1:7] for r in rows], dtype=float).reshape(-1, 6)
    safe = np.array([r[7] for r in rows], dtype=bool)
    return ActuatorCommands(stamps, bag_times, index, force, safe)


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
