"""The bridge's UDP protocol with a real-time target, versions 1 and 2
(docs/udp_protocol.md). The bridge speaks both and answers each frame in its version.

Two datagrams, both little-endian, fixed 32-byte header then float32 values:

  sensor frame (target -> bridge), magic b'ISOS':
    off size type    field
      0    4 char[4] magic 'ISOS'
      4    2 uint16  version (1 or 2)
      6    2 uint16  flags (bit 0 LOCKSTEP: not paced in real time)
      8    4 uint32  session: chosen by the target at start; a new value = target restart
     12    2 uint16  channel_count c
     14    2 uint16  v1: reserved, 0; v2: output_count m (0: no read-back)
     16    8 uint64  sequence: sample index at the target, from 0, +1 per sample
     24    8 uint64  timestamp_ns: sample time on the target's clock, ns
     32  4*c float32 raw channel values, V, in the calibration's channel order
   v2 only:
   32+4c 4*m float32 read-back: the output voltages the target held over the interval
                     that ends at this sample, V, in the calibration's output order

  command frame (bridge -> target), magic b'ISOC', the same in both versions:
      0    4 char[4] magic 'ISOC'
      4    2 uint16  version (that of the frame answered)
      6    2 uint16  flags (bit 0 SAFE: outputs zero; bit 1 WATCHDOG: no fresh command;
                     bit 2 BIAS: bias window, outputs zero; bit 3 HOLD: no command arrived
                     in time, the previous output repeated)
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
import math
import struct

import numpy as np

__all__ = [
    'COMMAND_MAGIC', 'FLAG_BIAS', 'FLAG_FINAL', 'FLAG_HOLD', 'FLAG_LOCKSTEP', 'FLAG_SAFE',
    'FLAG_WATCHDOG',
    'HEADER', 'HEADER_SIZE', 'MAX_CHANNELS', 'REJECT_REASONS', 'SENSOR_MAGIC', 'VERSION',
    'VERSIONS',
    'CommandFrame', 'ProtocolError', 'SensorFrame', 'decode_command', 'decode_sensor',
    'encode_command', 'encode_sensor',
]

VERSION = 2                  # the newest; what encode_* write unless told otherwise
VERSIONS = (1, 2)            # what a receiver accepts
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
FLAG_FINAL = 0x0010      # command frame: the bridge's last frame (it is stopping); with SAFE

#: Why a datagram was dropped, in the order a receiver checks.
REJECT_REASONS = ('truncated', 'bad_magic', 'wrong_version', 'wrong_length',
                  'wrong_channel_count', 'non_finite')


class ProtocolError(ValueError):
    """A datagram that is not a valid frame; `reason` is one of REJECT_REASONS."""

    def __init__(self, reason: str, message: str):
        super().__init__(f'{reason}: {message}')
        self.reason = reason


# Not frozen: a frozen dataclass costs five times as much to build (2.4 against 0.4 us),
# and one is built per datagram on the loop's path. Treat it as read-only all the same.
@dataclasses.dataclass(slots=True)
class SensorFrame:
    """One sample from the target. values: raw channel values, V (float64 copy of float32).
    applied_v: (v2) the output voltages the target held over the interval ending at this
    sample, V, or None (v1, or a v2 target without read-back)."""

    sequence: int
    timestamp_ns: int
    values: np.ndarray
    session: int = 0
    flags: int = 0
    applied_v: np.ndarray | None = None
    version: int = 1


@dataclasses.dataclass(frozen=True)
class CommandFrame:
    """Output voltages answering one sample. values: V at the DAQ outputs."""

    answered_sequence: int
    values: np.ndarray
    session: int = 0
    flags: int = 0
    command_counter: int = 0
    version: int = 1


def _encode(magic, version, flags, session, sequence, second, values, extra=None) -> bytes:
    if version not in VERSIONS:
        raise ValueError(f'protocol version {version}: this end speaks {VERSIONS}')
    values = np.asarray(values, dtype='<f4').ravel()
    if extra is None:                       # a command frame: the loop's path, kept short
        extra_size, extra_bytes = 0, b''
    else:
        extra = np.asarray(extra, dtype='<f4').ravel()
        extra_size, extra_bytes = extra.size, extra.tobytes()
    if values.size + extra_size > MAX_CHANNELS:
        raise ValueError(f'{values.size + extra_size} values: at most {MAX_CHANNELS} fit in '
                         'one frame')
    return HEADER.pack(magic, version, flags, session, values.size, extra_size, sequence,
                       second) + values.tobytes() + extra_bytes


def encode_sensor(sequence: int, timestamp_ns: int, values, session: int = 0,
                  flags: int = 0, version: int = VERSION, applied_v=None) -> bytes:
    """Sensor frame bytes. values in V; stored as float32. applied_v (version 2 only): the
    read-back of the outputs held over the interval ending at this sample, V."""
    if applied_v is not None and version < 2:
        raise ValueError('a version 1 sensor frame has no read-back (applied_v)')
    return _encode(SENSOR_MAGIC, version, flags, session, sequence, timestamp_ns, values,
                   applied_v)


def encode_command(answered_sequence: int, values, session: int = 0, flags: int = 0,
                   command_counter: int = 0, version: int = VERSION) -> bytes:
    """Command frame bytes. values in V; stored as float32."""
    return _encode(COMMAND_MAGIC, version, flags, session, answered_sequence,
                   command_counter, values)


_FLOATS: dict[int, struct.Struct] = {}     # '<Nf' by N


def _finite_values(data, count, offset, what):
    # The check on Python floats (struct) first: a float32 sum cannot overflow a double, so
    # it is finite exactly when every value is; numpy would warn on a signalling NaN in any
    # arithmetic, and its check costs three times as much on the loop's path.
    floats = _FLOATS.get(count)
    if floats is None:
        floats = _FLOATS[count] = struct.Struct(f'<{count}f')
    if not math.isfinite(sum(floats.unpack_from(data, offset))):
        bad = [k for k, v in enumerate(floats.unpack_from(data, offset))
               if not math.isfinite(v)]
        raise ProtocolError('non_finite', f'{what} {bad} are not finite')
    return np.frombuffer(data, dtype='<f4', count=count, offset=offset).astype(float)


def _decode(data: bytes, magic: bytes, expected_channels: int | None, sensor: bool):
    if len(data) < HEADER_SIZE:
        raise ProtocolError('truncated', f'{len(data)} bytes, shorter than the '
                            f'{HEADER_SIZE}-byte header')
    got_magic, version, flags, session, count, second_count, first, second = \
        HEADER.unpack_from(data)
    if got_magic != magic:
        raise ProtocolError('bad_magic', f'magic {got_magic!r}, expected {magic!r}')
    if version not in VERSIONS:
        raise ProtocolError('wrong_version', f'version {version}, this end speaks '
                            f'{", ".join(map(str, VERSIONS))}')
    # Version 2 sensor frames carry the read-back after the inputs; elsewhere the field is
    # reserved and ignored.
    readback = second_count if sensor and version >= 2 else 0
    expected_size = HEADER_SIZE + VALUE_SIZE * (count + readback)
    if len(data) != expected_size:
        raise ProtocolError('wrong_length', f'{len(data)} bytes, a frame of {count} '
                            f'channels{f" and {readback} read-back values" if readback else ""}'
                            f' has {expected_size}')
    if expected_channels is not None and count != expected_channels:
        raise ProtocolError('wrong_channel_count', f'{count} channels, the calibration '
                            f'has {expected_channels}')
    values = _finite_values(data, count, HEADER_SIZE, 'channels')
    applied = _finite_values(data, readback, HEADER_SIZE + VALUE_SIZE * count,
                             'read-back outputs') if readback else None
    return version, flags, session, first, second, values, applied


def decode_sensor(data: bytes, expected_channels: int | None = None) -> SensorFrame:
    """Parse a sensor frame; ProtocolError (with .reason) if it is not a valid one."""
    version, flags, session, sequence, stamp, values, applied = _decode(
        data, SENSOR_MAGIC, expected_channels, sensor=True)
    return SensorFrame(sequence, stamp, values, session, flags, applied, version)


def decode_command(data: bytes, expected_channels: int | None = None) -> CommandFrame:
    """Parse a command frame; ProtocolError (with .reason) if it is not a valid one."""
    version, flags, session, answered, counter, values, _ = _decode(
        data, COMMAND_MAGIC, expected_channels, sensor=False)
    return CommandFrame(answered, values, session, flags, counter, version)
