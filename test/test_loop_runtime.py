"""The in-process loop's core (core/loop.py) without ROS: the sampled physics it closes is the
offline loop's, its accounting has no hole, law changes cross at a sample boundary without
a bump, and its record ring counts what a slow reader loses.
"""
from __future__ import annotations

import threading

import numpy as np
import pytest

from iso_controller.core.excitation import AxisExcitation, BaseExcitation
from iso_controller.core.loop import (ACTION_MISSED, ACTION_RUN, LoopRuntime, LoopSample,
                                      SampleRecords)
from iso_controller.core.mechanism import mechanism_model
from iso_controller.core.plant import DiscretePlant
from iso_controller.core.realtime import (RealtimeOptions, apply_realtime_options,
                                          release_realtime_options)
from iso_controller.core.rig import default_rig
from iso_controller.core.settings import ControllerSettings, build_law, start_controller
from iso_controller.core.simulate import simulate
from iso_controller.core.supervisor import Supervisor
from iso_plant_sim.sim_io import SimLoopIO
from iso_controller.core.simulated_rig import SimulatedRig

RATE = 10000.0
SAMPLES = 4000
DISTURBANCE = {'z': AxisExcitation('random', 0.05, start_hz=1.0, end_hz=300.0, seed=3),
               'rx': AxisExcitation('sine', 0.2, frequency_hz=37.0)}


@pytest.fixture(scope='module')
def model():
    return mechanism_model(default_rig())


def run_in_process(model, settings, samples=SAMPLES, **runtime_args):
    rig = SimulatedRig(default_rig(), RATE, BaseExcitation(DISTURBANCE, RATE))
    io = SimLoopIO(rig, 'lockstep', max_samples=samples)
    runtime = LoopRuntime(io, start_controller(model, settings), Supervisor(),
                          records=SampleRecords(1 << 15), **runtime_args)
    runtime.run()
    return runtime, runtime.records.drain()


def test_lockstep_loop_equals_the_offline_core_loop(model):
    settings = ControllerSettings()
    runtime, records = run_in_process(model, settings)
    reference = simulate(DiscretePlant(model, RATE), start_controller(model, settings),
                         BaseExcitation(DISTURBANCE, RATE).samples(0, SAMPLES), lifted=False)
    assert records.count == SAMPLES
    np.testing.assert_array_equal(records.index, np.arange(SAMPLES))
    for measured, expected in ((records.payload_accel, reference.payload_accel),
                               (records.leg_force, reference.sensor_force),
                               (records.command, reference.command)):
        error = np.max(np.abs(measured - expected)) / np.max(np.abs(expected))
        assert error < 1e-9
    assert runtime.counters.answered == SAMPLES and runtime.counters.missed == 0
    assert np.all(records.action == ACTION_RUN)


class BurstIO:
    """A source that delivers its samples in bursts of 1..4 (a loop that fell behind)."""

    sample_rate_hz = RATE

    def __init__(self, total, seed=0):
        self.rng = np.random.default_rng(seed)
        self.total, self.next, self.written = total, 0, []
        self.rig = SimulatedRig(default_rig(), RATE, BaseExcitation(DISTURBANCE, RATE))

    def wait(self, timeout_s):
        burst = []
        for _ in range(int(self.rng.integers(1, 5))):
            if self.next >= self.total:
                break
            reading = self.rig.reading()
            burst.append(LoopSample(self.next, self.next * 100_000, reading.leg_force,
                                    reading.applied_force, reading.base_accel,
                                    reading.payload_accel, 0))
            self.rig.apply(self.rig.applied_force)        # the target holds its output
            self.next += 1
        return burst

    def write(self, sample, force, safe_state):
        self.written.append(sample.index)
        return sample.arrival_ns + 1


@pytest.mark.parametrize('policy', ['step', 'hold'])
def test_every_sample_is_answered_or_counted_as_missed(model, policy):
    io = BurstIO(3000)
    runtime = LoopRuntime(io, start_controller(model, ControllerSettings()), Supervisor(),
                          records=SampleRecords(1 << 13), max_samples=3000,
                          missed_policy=policy)
    runtime.run()
    c = runtime.counters
    records = runtime.records.drain()
    assert c.samples == 3000 == c.answered + c.missed
    assert c.missed > 0 and c.overrun_wakeups > 0
    # the newest sample of each wake-up is answered, the others are recorded as missed
    answered = set(io.written)
    missed = set(records.index[records.action == ACTION_MISSED].tolist())
    assert answered.isdisjoint(missed) and answered | missed == set(range(3000))
    assert len(answered) == c.answered
    assert np.all(np.isfinite(records.command))
    # 'step': the law ran over every sample, the missed ones in one propagation per wake-up
    # (catch_up); 'hold': only over the answered ones
    assert runtime.controller.samples == (3000 if policy == 'step' else c.answered)


def test_a_law_change_prepared_off_the_loop_equals_one_made_in_it(model):
    """prepare_swap (ROS thread) + commit_swap some samples later (loop) gives the commands
    swap_law gives at the same sample; and the change is bumpless."""
    old, new = ControllerSettings(), ControllerSettings(corner_frequency_hz=7.0)
    new_law = build_law(model, new)
    base = BaseExcitation(DISTURBANCE, RATE).samples(0, 3000)
    results = []
    for split in (False, True):
        plant = DiscretePlant(model, RATE)
        controller = start_controller(model, old)
        first = simulate(plant, controller, base[:2000], lifted=False)
        if split:
            prepared = controller.prepare_swap(new_law)
            middle = simulate(plant, controller, base[2000:2050], lifted=False)
            controller.commit_swap(prepared)
        else:
            middle = simulate(plant, controller, base[2000:2050], lifted=False)
            controller.swap_law(new_law)
        last = simulate(plant, controller, base[2050:], lifted=False)
        results.append(np.vstack([first.command, middle.command, last.command]))
    direct, handed = results
    assert np.max(np.abs(direct - handed)) / np.max(np.abs(direct)) < 1e-6
    step = np.abs(np.diff(handed[2045:2056], axis=0)).max()
    typical = np.abs(np.diff(handed[1900:2040], axis=0)).max()
    assert step < 1.5 * typical


def test_submitted_changes_run_in_the_loop_at_a_sample_boundary(model):
    rig = SimulatedRig(default_rig(), RATE, BaseExcitation(DISTURBANCE, RATE))
    io = SimLoopIO(rig, 'lockstep', max_samples=500)
    runtime = LoopRuntime(io, start_controller(model, ControllerSettings()), Supervisor())
    seen = []
    runtime.submit(lambda rt: seen.append(rt.counters.samples))
    runtime.submit(lambda rt: 1 / 0)                # a failing change does not stop the loop
    runtime.run()
    assert seen == [0] or seen == [1]
    assert runtime.counters.changes_applied == 1 and runtime.counters.changes_failed == 1
    assert runtime.counters.samples == 500
    assert any('change not applied' in text for _, text in runtime.events)


def test_the_rates_must_agree(model):
    rig = SimulatedRig(default_rig(), 5000.0, BaseExcitation(DISTURBANCE, 5000.0))
    with pytest.raises(ValueError, match='must agree'):
        LoopRuntime(SimLoopIO(rig), start_controller(model, ControllerSettings()),
                    Supervisor())


def test_the_record_ring_counts_what_a_slow_reader_loses():
    records = SampleRecords(capacity=64)
    sample = LoopSample(0, 0, np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(6), 0)
    for n in range(200):
        sample.index = n
        records.add(sample, np.zeros(6), False, ACTION_RUN, True, 5)
    batch = records.drain()
    assert batch.count == 64 and records.lost == 136
    np.testing.assert_array_equal(batch.index, np.arange(136, 200))
    for n in range(200, 230):
        sample.index = n
        records.add(sample, np.zeros(6), False, ACTION_RUN, True, 5)
    batch = records.drain(limit=20)
    np.testing.assert_array_equal(batch.index, np.arange(200, 220))
    np.testing.assert_array_equal(records.drain().index, np.arange(220, 230))
    assert records.drain() is None and records.lost == 136


def test_realtime_options_report_and_never_fail():
    asked = RealtimeOptions(cpu_affinity=(9999,), switch_interval_s=2e-4, gc_freeze=True)
    lines = apply_realtime_options(asked)
    try:
        assert any('refused' in line and 'cpu_affinity' in line for line in lines)
        assert any('switch interval 200 us' in line for line in lines)
        assert any('garbage collector' in line for line in lines)
    finally:
        release_realtime_options(asked)
    with pytest.raises(ValueError, match='realtime_priority'):
        RealtimeOptions(realtime_priority=120).check()


def _own_slice_ns() -> int | None:
    """The calling thread's scheduler slice, ns, as the kernel reports it (None: not shown)."""
    path = f'/proc/self/task/{threading.get_native_id()}/sched'
    try:
        lines = open(path).read().splitlines()
    except OSError:
        return None
    for line in lines:
        if line.startswith('se.slice'):
            return int(line.split(':')[1])
    return None


def test_slice_request_takes_effect_or_says_why():
    """loop.slice_s: on a kernel with EEVDF slices the thread's slice is the one asked for;
    elsewhere the line says it was refused. Run in a thread of its own, which ends with it."""
    if _own_slice_ns() is None:
        pytest.skip('this kernel does not report a scheduler slice')
    seen = {}

    def ask():
        before = _own_slice_ns()
        seen['lines'] = apply_realtime_options(RealtimeOptions(slice_s=2.5e-4))
        seen['slices'] = (before, _own_slice_ns())

    worker = threading.Thread(target=ask)
    worker.start()
    worker.join()
    (line,) = seen['lines']
    before, after = seen['slices']
    if 'refused' in line:
        assert after == before
    else:
        assert '250 us' in line and after == 250_000 != before
    for bad in (5e-5, 0.2):
        with pytest.raises(ValueError, match='slice_s'):
            RealtimeOptions(slice_s=bad).check()
