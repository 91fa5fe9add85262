"""Loss accounting for a recording (no ROS): gaps in a per-sample index, rates.

SensorFrame and ActuatorCommand carry sample_index, which counts up by one per sample at the
source, so a gap in the received sequence is a sample that was lost between the source and
the recorder (or never produced), and a step back is a source restart. SensorFrameBatch and
ActuatorCommandBatch carry the samples first_sample_index .. first_sample_index + count - 1,
and are counted the same way sample by sample: a lost batch is `count` missing samples.
"""

from __future__ import annotations

import struct

from iso_controller import topics as contract

from .cdr import CDR_LE, body_offset

__all__ = ['IndexGapCounter', 'raw_sample_index', 'raw_sample_span', 'SAMPLE_SPAN_READERS',
           'BATCH_OF']

_U64 = struct.Struct('<Q')
_SPAN = struct.Struct('<QI')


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


def _single_span(raw) -> tuple[int, int] | None:
    index = raw_sample_index(raw)
    return None if index is None else (index, 1)


def raw_sample_span(raw) -> tuple[int, int] | None:
    """(first_sample_index, count) of a little-endian CDR batch message (Header, uint64,
    uint32: SensorFrameBatch, ActuatorCommandBatch); None if it cannot be read."""
    try:
        if bytes(raw[:4]) != CDR_LE:
            return None
        _, _, offset = body_offset(raw)
        return _SPAN.unpack_from(raw, offset)
    except (struct.error, ValueError):
        return None


_TYPES = contract.MESSAGE_TYPES
#: Message type -> function raw CDR -> (first sample index, sample count) or None: the types
#: whose samples are counted.
SAMPLE_SPAN_READERS = {
    _TYPES[contract.SENSOR_FRAME_TOPIC]: _single_span,
    _TYPES[contract.ACTUATOR_COMMAND_TOPIC]: _single_span,
    _TYPES[contract.SENSOR_FRAME_BATCH_TOPIC]: raw_sample_span,
    _TYPES[contract.ACTUATOR_COMMAND_BATCH_TOPIC]: raw_sample_span,
}
#: Per-sample type -> the batch type that carries every sample when both are published (an
#: in-process loop; the per-sample topic then carries every N-th sample only).
BATCH_OF = {
    _TYPES[contract.SENSOR_FRAME_TOPIC]: _TYPES[contract.SENSOR_FRAME_BATCH_TOPIC],
    _TYPES[contract.ACTUATOR_COMMAND_TOPIC]: _TYPES[contract.ACTUATOR_COMMAND_BATCH_TOPIC],
}


class IndexGapCounter:
    """Counts received and missing samples (gaps) and restarts (steps back) of one topic's
    sample indices.

    Args:
        span_reader: raw CDR -> (first index, count) or None (default: a per-sample message's
            sample_index, count 1); see SAMPLE_SPAN_READERS.
    """

    def __init__(self, span_reader=_single_span):
        self.span_reader = span_reader
        self.last: int | None = None
        self.received = 0
        self.missing = 0
        self.restarts = 0

    def add(self, index: int | None, count: int = 1) -> None:
        """Samples index .. index + count - 1 were received (None: unreadable, ignored)."""
        if index is None or count <= 0:
            return
        self.received += count
        if self.last is not None:
            if index > self.last + 1:
                self.missing += index - self.last - 1
            elif index <= self.last:
                self.restarts += 1
        self.last = index + count - 1

    def add_raw(self, raw) -> None:
        """Count the samples of one serialized message."""
        span = self.span_reader(raw)
        if span is not None:
            self.add(*span)
