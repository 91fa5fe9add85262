"""Memory shared between the loop process and its host (core/shared_memory.py): the record
ring and the status record work across real processes, a reader never sees a half-written
status, and a writer stopped half-way leaves the reader the last whole one."""
from __future__ import annotations

import os
import threading

import numpy as np

from iso_controller.core.loop import LoopSample, SampleRecords
from iso_controller.core.shared_memory import SeqlockRecord, SharedBlock


def sample(index):
    return LoopSample(index, index * 100, np.full(6, index, float), None, np.zeros(6),
                      np.zeros(6), 0)


def test_records_written_in_a_child_process_are_drained_here():
    capacity = 64
    block = SharedBlock(SampleRecords.layout(capacity).size)
    reader = SampleRecords(capacity, block=block)
    pid = os.fork()
    if pid == 0:                                   # the child writes through its own view
        try:
            writer = SampleRecords(capacity, block=SharedBlock(block.size, fd=block.fd))
            for n in range(40):
                writer.add(sample(n), np.full(6, -n, float), False, 0, True, n)
        finally:
            os._exit(0)
    os.waitpid(pid, 0)
    batch = reader.drain()
    assert batch.count == 40 and reader.lost == 0
    np.testing.assert_array_equal(batch.index, np.arange(40))
    np.testing.assert_array_equal(batch.command[:, 0], -np.arange(40.0))
    np.testing.assert_array_equal(batch.leg_force[:, 5], np.arange(40.0))


def test_a_reader_never_sees_a_half_written_status():
    names = tuple(f'n{k}' for k in range(32))
    block = SharedBlock(SeqlockRecord.layout(names, ('text',)).size)
    writer = SeqlockRecord(block, names, ('text',))
    reader = SeqlockRecord(block, names, ('text',))
    stop = threading.Event()

    def write():
        k = 0
        while not stop.is_set():
            k += 1
            writer.write({name: k for name in names}, {'text': f'value {k}'})

    thread = threading.Thread(target=write)
    thread.start()
    try:
        seen = set()
        for _ in range(20000):
            numbers, texts = reader.read()
            values = set(numbers.values())
            assert len(values) == 1, values            # every field from one write
            value = values.pop()
            assert texts['text'] == ('' if value == 0 else f'value {int(value)}')
            seen.add(value)
    finally:
        stop.set()
        thread.join()
    assert len(seen) > 10                               # it really read while writing


def test_a_writer_stopped_half_way_leaves_the_last_whole_record():
    block = SharedBlock(SeqlockRecord.layout(('a', 'b')).size)
    writer, reader = SeqlockRecord(block, ('a', 'b')), SeqlockRecord(block, ('a', 'b'))
    writer.write({'a': 1, 'b': 2})
    assert reader.read()[0] == {'a': 1.0, 'b': 2.0}
    writer.begin()                                      # as if descheduled mid-write ...
    writer.set({'a': 7})                                # ... after one field
    assert reader.read()[0] == {'a': 1.0, 'b': 2.0}
    writer.set({'b': 8})
    writer.end()
    assert reader.read()[0] == {'a': 7.0, 'b': 8.0}


def test_the_hosts_latencies_taken_a_batch_at_a_time_equal_one_at_a_time():
    """RecentTimes.extend (the host's drain keeps the loop's latencies with it) keeps what
    add() would, value for value, whatever the batch sizes against the ring's."""
    from iso_controller.timing import RecentTimes
    rng = np.random.default_rng(1)
    for size in (5, 7, 100):
        one, batch = RecentTimes(size), RecentTimes(size)
        for count in (3, 0, 9, 1, 250, 4):
            values = rng.normal(size=count)
            for value in values:
                one.add(float(value))
            batch.extend(values)
            assert (one.count, one.maximum) == (batch.count, batch.maximum)
            np.testing.assert_array_equal(np.sort(one.recent()), np.sort(batch.recent()))
