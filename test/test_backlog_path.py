"""A backlog through the loop in arrays (BridgeEngine.on_backlog, SampleBlock) is the same
backlog frame by frame: the engine's decisions and counts, the samples, the records and the
law's state. No ROS, no sockets.

After a stall the in-process loop finds hundreds of frames waiting; it answers the newest
and takes the others as missed. Frame by frame that cost 17 us each (a 100 ms stall at
10 kHz: 17 ms more behind); in arrays a few. These tests pin down that nothing else changes.
"""
from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest

from iso_controller.core.loop import LoopRuntime, SampleBlock
from iso_controller.core.mechanism import mechanism_model
from iso_controller.core.rig import default_rig
from iso_controller.core.settings import ControllerSettings, start_controller
from iso_controller.core.supervisor import Supervisor
from iso_daq_bridge import protocol
from iso_daq_bridge.bridge_core import BridgeConfig, BridgeEngine
from iso_daq_bridge.calibration import load_calibration
from iso_daq_bridge.loop_io import BridgeLoopIO

from conftest import REPO_ROOT

CALIBRATION = load_calibration(REPO_ROOT / 'config' / 'calibration_default.yaml')
CHANNELS = CALIBRATION.channel_count
RATE = 2000.0
PERIOD_NS = 500_000


def frame(seq, rng, session=1, flags=0, applied_v=None, scale=0.5):
    raw = rng.normal(scale=scale, size=CHANNELS)
    return protocol.SensorFrame(seq, seq * PERIOD_NS, raw, session, flags, applied_v, 1)


def engine(**config):
    config.setdefault('bias_window', 0)
    config.setdefault('sample_rate_hz', RATE)
    config.setdefault('watchdog_samples', 5)
    return BridgeEngine(CALIBRATION, BridgeConfig(**config), by_stamp=False)


def warm(eng, rng):
    """A few frames and a command, so held force, watchdog and stream are all in play."""
    for seq in range(4):
        eng.on_sensor(frame(seq, rng), seq * PERIOD_NS, 0.0)
    eng.answer(1, 3, [12.0, -3.0, 7.5, 0.0, 1.0, -9.0], False)
    eng.on_sensor(frame(4, rng), 4 * PERIOD_NS, 0.0)
    # another command after the newest frame: the next frame's held force (free-running:
    # what was newest when frame 4 came) differs from the one after it (this one)
    eng.answer(1, 4, [-2.0, 5.0, 0.5, 3.0, -1.0, 4.0], False)


def state(eng):
    m = eng.monitor
    return (eng.status(0.0), m.last_sequence, m.gaps, m.gap_events, eng.watchdog.tripped,
            eng.watchdog.trips, eng.watchdog.since_command, eng.newest, eng.version)


def test_on_backlog_equals_on_sensor_frame_by_frame():
    """Gaps, saturated channels, the watchdog tripping inside the backlog: the same counts,
    state and samples, and the next frame afterwards sees the same held force."""
    seqs = [5, 6, 7, 9, 10, 14, 15, 16, 17, 18, 19, 25, 26]          # gaps of 1, 3 and 5
    runs = []
    for path in ('frames', 'arrays'):
        rng = np.random.default_rng(7)
        eng = engine()
        warm(eng, rng)
        frames = [frame(s, rng, scale=6.0 if s in (9, 17) else 0.5) for s in seqs]
        arrivals = [s * PERIOD_NS + 40_000 for s in seqs]
        if path == 'frames':
            got = []
            for f, arrival in zip(frames, arrivals):
                sample, outputs = eng.on_sensor(f, arrival, 0.0, answer_follows=True)
                assert outputs == []
                got.append(sample)
            rows = {'sequence': [g.sequence for g in got],
                    'stamp_ns': [g.stamp_ns for g in got],
                    **{name: np.array([getattr(g, name) for g in got])
                       for name in ('leg_force', 'base_accel', 'payload_accel',
                                    'applied_force')}}
        else:
            block = eng.on_backlog(frames, arrivals, 0.0)
            assert block is not None
            np.testing.assert_array_equal(block.arrival_ns, arrivals)
            rows = {name: getattr(block, name) for name in
                    ('sequence', 'stamp_ns', 'leg_force', 'base_accel', 'payload_accel',
                     'applied_force')}
        right_after = state(eng)
        after, _ = eng.on_sensor(frame(27, rng), 27 * PERIOD_NS, 0.0, answer_follows=True)
        runs.append(((right_after, state(eng)), rows, after))
    (state_f, rows_f, after_f), (state_a, rows_a, after_a) = runs
    assert state_f == state_a
    state_f = state_f[0]
    assert state_f[0]['saturated_samples'] >= 2 and state_f[4]      # saturation, a trip
    for name in rows_f:
        np.testing.assert_allclose(rows_a[name], rows_f[name], rtol=1e-12, atol=1e-12,
                                   err_msg=name)
    np.testing.assert_allclose(after_a.applied_force, after_f.applied_force, rtol=1e-12)
    np.testing.assert_allclose(after_a.leg_force, after_f.leg_force, rtol=1e-12)


@pytest.mark.parametrize('case', ['duplicate', 'out_of_order', 'session', 'lockstep',
                                  'readback', 'late_check', 'bias_window', 'jump'])
def test_on_backlog_leaves_what_needs_care_to_on_sensor_and_changes_nothing(case):
    rng = np.random.default_rng(1)
    eng = engine(late_threshold_s=0.001 if case == 'late_check' else 0.0,
                 bias_window=100 if case == 'bias_window' else 0)
    warm(eng, rng)
    frames = [frame(s, rng) for s in range(5, 15)]
    if case == 'duplicate':
        frames[3] = frame(7, rng)
    elif case == 'out_of_order':
        frames[0] = frame(2, rng)
    elif case == 'session':
        frames[5] = frame(10, rng, session=2)
    elif case == 'lockstep':
        frames[2] = frame(7, rng, flags=protocol.FLAG_LOCKSTEP)
    elif case == 'readback':
        frames[4] = frame(9, rng, applied_v=np.zeros(6))
    elif case == 'jump':
        frames[6] = frame(11 + 20000, rng)
    before = state(eng)
    assert eng.on_backlog(frames, [0] * len(frames), 0.0) is None
    assert state(eng) == before


class _Backend:
    """No socket: poll hands out the (frame, arrival) pairs put in `waiting`."""

    def __init__(self):
        self.waiting, self.sent = [], []

    def poll(self, _timeout_s):
        items, self.waiting = self.waiting, []
        return items

    def write(self, output, _counter):
        self.sent.append(output)
        return True


def run_loop(block_from):
    """A loop over wake-ups of 1, 3 and 40 frames (with gaps), block_from as given."""
    rng = np.random.default_rng(11)
    eng = engine(watchdog_samples=20)
    backend = _Backend()
    io = BridgeLoopIO(eng, backend, block_from=block_from)
    controller = start_controller(mechanism_model(default_rig()),
                                  ControllerSettings(sample_rate_hz=RATE,
                                                     loop_delay_samples=1))
    runtime = LoopRuntime(io, controller, Supervisor(), max_catch_up=30)
    seq = 0
    for sizes in [1] * 30 + [3, 1, 40, 1, 1, 200, 1, 2, 1] + [1] * 20:
        batch = []
        for _ in range(sizes):
            seq += 2 if rng.random() < 0.05 else 1
            batch.append((frame(seq, rng), seq * PERIOD_NS + 30_000))
        backend.waiting = batch
        runtime.handle(io.wait(0.0))
    return runtime, backend


def test_the_loop_over_a_backlog_in_arrays_equals_it_frame_by_frame():
    """Records, counters, the answers sent and the law's state are the same whether the
    older frames of a wake-up cross as a SampleBlock or one LoopSample each (the law's
    catch-up over at most max_catch_up of them included)."""
    blocks, blocks_backend = run_loop(block_from=8)
    frames, frames_backend = run_loop(block_from=1 << 30)
    assert blocks_backend.sent and len(blocks_backend.sent) == len(frames_backend.sent)
    for a, b in zip(blocks_backend.sent, frames_backend.sent):
        assert (a.answered_sequence, a.flags) == (b.answered_sequence, b.flags)
        np.testing.assert_allclose(a.volts, b.volts, rtol=1e-9, atol=1e-12)
    counted = [dataclasses.replace(r.counters, within_period=0) for r in (blocks, frames)]
    assert counted[0] == counted[1] and counted[0].missed > 200
    got = [r.records.drain() for r in (blocks, frames)]
    assert got[0].count == got[1].count == blocks.counters.samples
    for name in ('index', 'stamp_ns', 'action', 'safe_state'):
        np.testing.assert_array_equal(getattr(got[0], name), getattr(got[1], name), name)
    for name in ('leg_force', 'applied_force', 'base_accel', 'payload_accel', 'command'):
        np.testing.assert_allclose(getattr(got[0], name), getattr(got[1], name),
                                   rtol=1e-9, atol=1e-12, err_msg=name)
    np.testing.assert_allclose(blocks.controller.state().law_state,
                               frames.controller.state().law_state, rtol=1e-9, atol=1e-12)
    assert blocks.controller.samples == frames.controller.samples


def test_a_block_longer_than_the_ring_keeps_its_newest_rows_and_counts_the_rest_lost():
    from iso_controller.core.loop import SampleRecords
    records = SampleRecords(capacity=16)
    n = 40
    rows6 = np.arange(n * 6, dtype=float).reshape(n, 6)
    block = SampleBlock(np.arange(n), np.arange(n) * 10, rows6, rows6 + 1, rows6 + 2,
                        rows6 + 3, np.zeros(n, np.int64))
    records.add_block(block, np.ones(6), True, 3)
    batch = records.drain()
    assert records.written == n and batch.count == 16 and records.lost == n - 16
    np.testing.assert_array_equal(batch.index, np.arange(n - 16, n))
    np.testing.assert_array_equal(batch.applied_force, rows6[n - 16:] + 1)
    assert batch.safe_state.all() and (batch.action == 3).all()


def test_a_backlog_crosses_as_one_block_and_its_newest_frame_alone():
    """500 frames waiting: the 499 older ones cross as one SampleBlock, the newest as a
    LoopSample (the one the loop answers); with the block path off, 500 LoopSamples."""
    for block_from, shape in ((8, [499, 'sample']), (1 << 30, ['sample'] * 500)):
        rng = np.random.default_rng(2)
        eng = engine()
        warm(eng, rng)
        io = BridgeLoopIO(eng, _Backend(), block_from=block_from)
        io.backend.waiting = [(frame(s, rng), time.time_ns()) for s in range(5, 505)]
        got = io.wait(0.0)
        assert [g.count if isinstance(g, SampleBlock) else 'sample' for g in got] == shape
        assert got[-1].index == 504
