"""The bridge's UDP protocol with a real-time target, version 1 (docs/udp_protocol.md).

Two datagrams, both little-endian, fixed 32-byte header then float32 values:

  sensor frame (target -> bridge), magic b'ISOS':
    off size type    field
      0    4 char[4] magic 'ISOS'
      4    2 uint16  version (1)
      6    2 uint16  flags (bit 0 LOCKSTEP: not paced in real time)
      8    4 uint32  session: chosen by the target at start; a new value = target restart
     12    2 uint16  channel_count
     14    2 uint16  reserved, 0
     16    8 uint64  sequence: sample index at the target, from 0, +1 per sample
     24    8 uint64  timestamp_ns: sample time on the target's clock, ns
     32  4*c float32 raw channel values, V, in the calibration's channel order

  command frame (bridge -> target), magic b'ISOC':
      0    4 char[4] magic 'ISOC'
      4    2 uint16  version (1)
      6    2 uint16  flags (bit 0 SAFE: outputs forced to zero; bit 1 WATCHDOG: no fresh
                     command; bit 2 BIAS: start-up bias window; bit 3 HOLD: no command
                     arrived in time, the previous output repeated)
      8    4 uint32  session: echo of the sensor frame's session
     12    2 uint16  channel_count
     14    2 uint16  reserved, 0
     16    8 uint64  answered_sequence: the sensor frame's sequence this answers
     24    8 uint64  command_counter: frames sent by the bridge since start, from 0
     32  4*c float32 output voltages, V, in the calibration's output order

Pure Python (struct and numpy), no ROS import. Malformed input raises ProtocolError with a
`reason` from REJECT_REASONS, so a receiver can count and drop it.
"""

from __future__ import annotations

import dataclasses
import struct

import numpy as np

__all__ = [
    'COMMAND_MAGIC', 'FLAG_BIAS', 'FLAG_HOLD', 'FLAG_LOCKSTEP', 'FLAG_SAFE', 'FLAG_WATCHDOG',
    'HEADER', 'HEADER_SIZE', 'MAX_CHANNELS', 'REJECT_REASONS', 'SENSOR_MAGIC', 'VERSION',
    'CommandFrame', 'ProtocolError', 'SensorFrame', 'decode_command', 'decode_sensor',
    'encode_command', 'encode_sensor',
]

VERSION = 1
SENSOR_MAGIC = b'ISOS'
COMMAND_MAGIC = b'ISOC'
HEADER = struct.Struct('<4sHHIHHQQ')
HEADER_SIZE = HEADER.size            # 32 bytes
VALUE_SIZE = 4                       # float32
#: Largest channel count a frame may carry (keeps a datagram under 1472 bytes, one
#: Ethernet MTU without fragmentation: 32 + 4 * 360 = 1472).
MAX_CHANNELS = 360

FLAG_LOCKSTEP = 0x0001   # sensor frame: the target waits for each answer (no real-time pacing)
FLAG_SAFE = 0x0001       # command frame: outputs are zero because of a fault
FLAG_WATCHDOG = 0x0002   # command frame: no fresh command within the watchdog window
FLAG_BIAS = 0x0004       # command frame: start-up bias window, outputs held at zero
FLAG_HOLD = 0x0008       # command frame: no command in time, previous output repeated

#: Why a datagram was dropped, in the order a receiver checks.
REJECT_REASONS = ('truncated', 'bad_magic', 'wrong_version', 'wrong_length',
                  'wrong_channel_count', 'non_finite')


class ProtocolError(ValueError):
    """A datagram that is not a valid frame; `reason` is one of REJECT_REASONS."""

    def __init__(self, reason: str, message: str):
        super().__init__(f'{reason}: {message}')
        self.reason = reason


@dataclasses.dataclass(frozen=True)
class SensorFrame:
    """One sample from the target. values: raw channel values, V (float64 copy of float32)."""

    sequence: int
    timestamp_ns: int
    values: np.ndarray
    session: int = 0
    flags: int = 0


@dataclasses.dataclass(frozen=True)
class CommandFrame:
    """Output voltages answering one sample. values: V at the DAQ outputs."""

    answered_sequence: int
    values: np.ndarray
    session: int = 0
    flags: int = 0
    command_counter: int = 0


def _encode(magic, version, flags, session, sequence, second, values) -> bytes:
    values = np.asarray(values, dtype='<f4').ravel()
    if values.size > MAX_CHANNELS:
        raise ValueError(f'{values.size} channels: at most {MAX_CHANNELS} fit in one frame')
    return HEADER.pack(magic, version, flags, session, values.size, 0, sequence,
                       second) + values.tobytes()


def encode_sensor(sequence: int, timestamp_ns: int, values, session: int = 0,
                  flags: int = 0, version: int = VERSION) -> bytes:
    """Sensor frame bytes. values in V; stored as float32."""
    return _encode(SENSOR_MAGIC, version, flags, session, sequence, timestamp_ns, values)


def encode_command(answered_sequence: int, values, session: int = 0, flags: int = 0,
                   command_counter: int = 0, version: int = VERSION) -> bytes:
    """Command frame bytes. values in V; stored as float32."""
    return _encode(COMMAND_MAGIC, version, flags, session, answered_sequence,
                   command_counter, values)


def _decode(data: bytes, magic: bytes, expected_channels: int | None):
    if len(data) < HEADER_SIZE:
        raise ProtocolError('truncated', f'{len(data)} bytes, shorter than the '
                            f'{HEADER_SIZE}-byte header')
    got_magic, version, flags, session, count, _reserved, first, second = \
        HEADER.unpack_from(data)
    if got_magic != magic:
        raise ProtocolError('bad_magic', f'magic {got_magic!r}, expected {magic!r}')
    if version != VERSION:
        raise ProtocolError('wrong_version', f'version {version}, this end speaks {VERSION}')
    expected_size = HEADER_SIZE + VALUE_SIZE * count
    if len(data) != expected_size:
        raise ProtocolError('wrong_length', f'{len(data)} bytes, a frame of {count} '
                            f'channels has {expected_size}')
    if expected_channels is not None and count != expected_channels:
        raise ProtocolError('wrong_channel_count', f'{count} channels, the calibration '
                            f'has {expected_channels}')
    values = np.frombuffer(data, dtype='<f4', count=count, offset=HEADER_SIZE).astype(float)
    if not np.isfinite(values).all():
        bad = [int(i) for i in np.flatnonzero(~np.isfinite(values))]
        raise ProtocolError('non_finite', f'channels {bad} are not finite')
    return flags, session, first, second, values


def decode_sensor(data: bytes, expected_channels: int | None = None) -> SensorFrame:
    """Parse a sensor frame; ProtocolError (with .reason) if it is not a valid one."""
    flags, session, sequence, stamp, values = _decode(data, SENSOR_MAGIC, expected_channels)
    return SensorFrame(sequence, stamp, values, session, flags)


def decode_command(data: bytes, expected_channels: int | None = None) -> CommandFrame:
    """Parse a command frame; ProtocolError (with .reason) if it is not a valid one."""
    flags, session, answered, counter, values = _decode(data, COMMAND_MAGIC,
                                                        expected_channels)
    return CommandFrame(answered, values, session, flags, counter)
