"""Little-endian CDR of the suite's messages, read and written directly with struct and numpy.

The one place that knows the byte layout ROS 2 gives a message (XCDR1 as rmw_fastrtps and
rosbags write it), so the array reader, the recorder's loss accounting and the encoders
agree on it:

* a 4-byte encapsulation header, ``CDR_LE`` for little-endian; every offset below is
  aligned relative to the end of it (the start of the body);
* a primitive is aligned to its size (uint64, int64 and float64 to 8);
* a string is a uint32 length (including the terminating NUL) and its bytes;
* a fixed array is its elements; a sequence (``T[]``) is a uint32 length, then its
  elements, aligned to their size only if there are any (an empty float64[] adds no
  padding: what rosidl's Fast CDR and rosbags do, checked in test/test_bags.py).

Every message of the suite starts with std_msgs/Header (stamp sec int32, nanosec uint32,
frame_id string) followed by a uint64, so ``body_offset`` returns the offset of that uint64.
"""

from __future__ import annotations

import struct

import numpy as np

__all__ = ['CDR_LE', 'HEADER', 'U32', 'align', 'body_offset', 'header_bytes',
           'read_sequence', 'sequence_bytes']

#: Encapsulation header of little-endian plain CDR.
CDR_LE = b'\x00\x01\x00\x00'
#: std_msgs/Header up to the frame_id's characters: sec, nanosec, string length.
HEADER = struct.Struct('<iII')
U32 = struct.Struct('<I')


def align(offset: int, size: int) -> int:
    """offset rounded up to a multiple of size, counted from the body's start (offset 4)."""
    return 4 + ((offset - 4 + size - 1) & -size)


def body_offset(raw) -> tuple[int, int, int]:
    """(sec, nanosec, offset of the first field after the header, aligned to 8) of a
    little-endian CDR message that starts with std_msgs/Header and then a 64-bit field.

    Raises:
        struct.error: raw is too short.
    """
    sec, nsec, length = HEADER.unpack_from(raw, 4)
    return sec, nsec, align(16 + length, 8)     # 4 encapsulation + 12 + string incl. NUL


def header_bytes(stamp_ns: int, frame_id: str) -> bytes:
    """Encapsulation and std_msgs/Header, zero-padded so that a 64-bit field can follow."""
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    name = frame_id.encode() + b'\x00'
    head = CDR_LE + HEADER.pack(sec, nsec, len(name)) + name
    return head + b'\x00' * (align(len(head), 8) - len(head))


def read_sequence(raw, offset: int, dtype: np.dtype) -> tuple[np.ndarray, int]:
    """(the sequence at offset as a read-only array view, offset after it).

    Raises:
        ValueError: the sequence runs past the end of raw.
        struct.error: no room for the length.
    """
    offset = align(offset, 4)
    (count,) = U32.unpack_from(raw, offset)
    offset += 4
    if count:
        offset = align(offset, dtype.itemsize)
    end = offset + count * dtype.itemsize
    if end > len(raw):
        raise ValueError(f'a sequence of {count} x {dtype.itemsize} bytes runs past the '
                         f'message end ({len(raw)} bytes)')
    return np.frombuffer(raw, dtype=dtype, count=count, offset=offset), end


def sequence_bytes(offset: int, values, dtype: np.dtype) -> bytes:
    """The bytes of a sequence that starts at offset (its length and any padding first)."""
    data = np.ascontiguousarray(values, dtype=dtype).reshape(-1)
    out = b'\x00' * (align(offset, 4) - offset) + U32.pack(data.size)
    position = align(offset, 4) + 4
    if data.size:
        out += b'\x00' * (align(position, dtype.itemsize) - position)
    return out + data.tobytes()
