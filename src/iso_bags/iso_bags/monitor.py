"""Loss accounting for a recording (no ROS): gaps in a per-sample index, rates.

SensorFrame and ActuatorCommand carry sample_index, which counts up by one per sample at the
source, so a gap in the received sequence is a sample that was lost between the source and
the recorder (or never produced), and a step back is a source restart.
"""

from __future__ import annotations

import struct

from .cdr import CDR_LE, body_offset

__all__ = ['IndexGapCounter', 'raw_sample_index']

_U64 = struct.Struct('<Q')


def raw_sample_index(raw) -> int | None:
    """sample_index of a little-endian CDR message whose layout is Header then uint64
    (SensorFrame, ActuatorCommand); None if it cannot be read."""
    try:
        if bytes(raw[:4]) != CDR_LE:
            return None
        _, _, offset = body_offset(raw)
        return _U64.unpack_from(raw, offset)[0]
    except (struct.error, ValueError):
        return None


class IndexGapCounter:
    """Counts missing samples (gaps) and restarts (steps back) of one topic's sample_index."""

    def __init__(self):
        self.last: int | None = None
        self.received = 0
        self.missing = 0
        self.restarts = 0

    def add(self, index: int | None) -> None:
        if index is None:
            return
        self.received += 1
        if self.last is not None:
            if index > self.last + 1:
                self.missing += index - self.last - 1
            elif index <= self.last:
                self.restarts += 1
        self.last = index
