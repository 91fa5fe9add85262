"""The real-time loop: read -> supervise -> law step -> write, one sample at a time. No ROS.

This is the ros2_control pattern in Python: one loop owns the hardware interface (a LoopIO:
the DAQ bridge's UDP or NI backend, or the simulated rig) and the controller, and runs in a
thread of its own. ROS (parameters, services, publishers) stays around it, never in it:

  * law changes are prepared by the ROS thread and handed in with submit(); the loop applies
    them at the next sample boundary (a deque, so neither side waits on the other);
  * every sample is written into a preallocated record ring (SampleRecords) that the ROS
    thread drains and publishes in batches;
  * events (faults, recoveries, refused changes) go out through a deque the ROS side logs.

Deadlines. A sample must be answered before the next one arrives (one period). The loop
never queues: when it finds several samples waiting (it fell behind), every one but the
newest has missed its deadline. Policy for those: no command is written for them (the
target holds its previous output, a zero-order hold), and each is recorded as MISSED. The
newest is handled as usual. What the law does with a missed sample is `missed_policy`:
  'step' (default)  the law runs over them (no command is sent), so its filters stay in
                    time with the rig: all of them in one propagation
                    (DiscreteController.catch_up: two matrix products per 64 samples, not
                    a step each, so the law's share of a backlog stays small); at most
                    max_catch_up, older ones are held;
  'hold'            the law does not step on them, as on a bad sample.
Their records are written after the newest sample is answered: off the answer's path.
A command written later than one period after its sample's arrival is counted as late (not
within_period).

Sample identity. A LoopSample carries the source's own index (the target's sequence); the
loop answers that object, so the IO answers exactly the sequence it read. Stamps are only
for the records.
"""

from __future__ import annotations

import collections
import dataclasses
import time
from typing import Callable, NamedTuple, Protocol

import numpy as np

from ..timing import RecentTimes
from .controller import DiscreteController
from .shared_memory import BlockLayout
from .supervisor import HOLD, RESUME, RUN, ZERO, Supervisor

__all__ = ['MISSED_POLICIES', 'LoopIO', 'LoopRuntime', 'LoopSample', 'RecordBatch', 'Written',
           'SampleBlock', 'SampleRecords',
           'ACTION_RUN', 'ACTION_HOLD', 'ACTION_ZERO', 'ACTION_MISSED']

#: Per-sample actions, as in iso_interfaces/ActuatorCommandBatch.
ACTION_RUN, ACTION_HOLD, ACTION_ZERO, ACTION_MISSED = 0, 1, 2, 3
_ACTION_OF = {RUN: ACTION_RUN, RESUME: ACTION_RUN, HOLD: ACTION_HOLD, ZERO: ACTION_ZERO}

_ALL_VALID = np.ones(6, dtype=bool)
_ALL_VALID.setflags(write=False)     # shared by every complete sample
MISSED_POLICIES = ('step', 'hold')


class LoopSample:
    """One sensor sample as the loop sees it (SI units, legs and axes in rig order).

    index: the source's sample index (the target's sequence); stamp_ns: the sample time,
    ns; leg_force: f_s per leg, N; applied_force: the force the actuators held over the
    interval ending at this sample, N (None: the IO cannot tell, the controller then uses
    its own delayed command); base_accel, payload_accel: (6,) m/s^2 and rad/s^2; valid:
    (6,) bool per leg; arrival_ns: when the sample reached this process (CLOCK_REALTIME,
    the kernel's receive stamp where there is one); key: whatever the IO needs to answer it.

    A plain class with slots: one is built per sample on the loop's path.
    """

    __slots__ = ('index', 'stamp_ns', 'leg_force', 'applied_force', 'base_accel',
                 'payload_accel', 'arrival_ns', 'valid', 'key')

    def __init__(self, index, stamp_ns, leg_force, applied_force, base_accel, payload_accel,
                 arrival_ns, valid=None, key=None):
        self.index, self.stamp_ns = index, stamp_ns
        self.leg_force, self.applied_force = leg_force, applied_force
        self.base_accel, self.payload_accel = base_accel, payload_accel
        self.arrival_ns = arrival_ns
        self.valid = _ALL_VALID if valid is None else valid
        self.key = key


class SampleBlock:
    """Consecutive complete samples an IO read behind the newest of a wake-up, as arrays
    (`count` rows, oldest first): what a LoopSample carries per sample, so a backlog costs
    the loop a few array operations instead of a LoopSample each (BridgeLoopIO after a
    stall: a thousand frames at 10 kHz). All missed by definition; all valid.

    index, stamp_ns, arrival_ns: (N,) int; leg_force, applied_force, base_accel,
    payload_accel: (N, 6); key: the IO's key of the first sample (what on_wire asks)."""

    __slots__ = ('index', 'stamp_ns', 'leg_force', 'applied_force', 'base_accel',
                 'payload_accel', 'arrival_ns', 'key')

    def __init__(self, index, stamp_ns, leg_force, applied_force, base_accel, payload_accel,
                 arrival_ns, key=None):
        self.index, self.stamp_ns = index, stamp_ns
        self.leg_force, self.applied_force = leg_force, applied_force
        self.base_accel, self.payload_accel = base_accel, payload_accel
        self.arrival_ns = arrival_ns
        self.key = key

    @property
    def count(self) -> int:
        return int(self.index.shape[0])


class Written(NamedTuple):
    """What an IO's write put on the wire for a sample, where that differs from what it was
    given (the bridge's own WATCHDOG, BIAS or SAFE answer, its output limits).

    sent_ns: when this write's answer left, CLOCK_REALTIME ns (0: it sent none);
    force: what the answer on the wire for this sample commands, N (None: as given);
    safe_state: whether that answer drives zero (SAFE, WATCHDOG, BIAS);
    answered: False when no answer for this sample left at all (the target holds its
    previous output: recorded as missed)."""

    sent_ns: int
    force: np.ndarray | None = None
    safe_state: bool = False
    answered: bool = True


class LoopIO(Protocol):
    """The hardware side of the loop."""

    sample_rate_hz: float

    def wait(self, timeout_s: float) -> list[LoopSample]:
        """The samples that arrived (oldest first), waiting at most timeout_s for one. Runs
        of older complete samples may come as a SampleBlock; the newest is a LoopSample."""

    def write(self, sample: LoopSample, force: np.ndarray, safe_state: bool) -> int | Written:
        """Send the command answering `sample`; returns the time it left, CLOCK_REALTIME ns
        (0 if it could not be sent), or a Written where what went on the wire is not what
        was given: the records then say what went on the wire."""

    # Optional: `done`, true once a source with an end (a timed simulation) has no more;
    # `on_wire(sample) -> Written`, what the wire carries for a sample the loop skipped
    # (an IO that answers some samples itself: the bridge's watchdog), for the records.


@dataclasses.dataclass(frozen=True)
class RecordBatch:
    """Consecutive records drained from a SampleRecords ring (arrays of `count` rows)."""

    index: np.ndarray
    stamp_ns: np.ndarray
    leg_force: np.ndarray
    applied_force: np.ndarray
    base_accel: np.ndarray
    payload_accel: np.ndarray
    command: np.ndarray
    safe_state: np.ndarray
    action: np.ndarray
    within_period: np.ndarray
    latency_ns: np.ndarray

    @property
    def count(self) -> int:
        return int(self.index.size)


class SampleRecords:
    """A single-producer, single-consumer ring of per-sample records.

    The loop writes a row, then advances `written`; the draining side copies the rows up to
    the `written` it read and checks afterwards that the producer did not lap it. Rows lost
    that way (a consumer more than `capacity` rows behind) are counted in `lost`, never
    silently dropped.

    block: build the ring in shared memory (core/shared_memory.py), at byte `base` of the
    block, so that a loop in another process writes it and this one drains it (both build
    it over the same block; `layout(capacity)` is the bytes it needs). `written` lives in
    the ring's memory; `read` and `lost` belong to the draining side.
    """

    _FIELDS6 = ('leg_force', 'applied_force', 'base_accel', 'payload_accel', 'command')

    def __init__(self, capacity: int = 1 << 16, block=None, base: int = 0):
        self.capacity = n = int(capacity)
        layout = self.layout(n)
        if block is None:
            arrays = {name: np.zeros(shape, dtype) for name, (_, shape, dtype)
                      in layout.fields.items()}
        else:
            arrays = layout.arrays(block, base)
        for name, array in arrays.items():
            setattr(self, name, array)
        self.read = 0
        self.lost = 0

    @staticmethod
    def layout(capacity: int):
        """The ring's arrays (shared_memory.BlockLayout)."""
        n = int(capacity)
        layout = BlockLayout()
        layout.add('index', n, np.int64)
        layout.add('stamp_ns', n, np.int64)
        for name in SampleRecords._FIELDS6:
            layout.add(name, (n, 6), np.float64)
        layout.add('safe_state', n, bool)
        layout.add('action', n, np.uint8)
        layout.add('within_period', n, bool)
        layout.add('latency_ns', n, np.int64)
        layout.add('_written', 1, np.int64)
        return layout

    @property
    def written(self) -> int:
        """Rows written since the ring was made."""
        return int(self._written[0])

    def add(self, sample: LoopSample, command, safe: bool, action: int, within: bool,
            latency_ns: int) -> None:
        count = self._written
        i = int(count[0]) % self.capacity
        self.index[i] = sample.index
        self.stamp_ns[i] = sample.stamp_ns
        self.leg_force[i] = sample.leg_force
        self.applied_force[i] = sample.applied_force if sample.applied_force is not None \
            else np.nan
        self.base_accel[i] = sample.base_accel
        self.payload_accel[i] = sample.payload_accel
        self.command[i] = command
        self.safe_state[i] = safe
        self.action[i] = action
        self.within_period[i] = within
        self.latency_ns[i] = latency_ns
        count[0] += 1                     # after the row: the reader may take it now

    def add_block(self, block: SampleBlock, command, safe: bool, action: int) -> None:
        """add() for every sample of a block, with one command, safe state and action (a
        backlog's missed samples: what the target held), in a few array operations."""
        count = self._written
        n = block.count
        keep = min(n, self.capacity)       # a block longer than the ring: its newest rows
        rows = (int(count[0]) + n - keep + np.arange(keep)) % self.capacity
        tail = slice(n - keep, n)
        self.index[rows] = block.index[tail]
        self.stamp_ns[rows] = block.stamp_ns[tail]
        self.leg_force[rows] = block.leg_force[tail]
        self.applied_force[rows] = block.applied_force[tail]
        self.base_accel[rows] = block.base_accel[tail]
        self.payload_accel[rows] = block.payload_accel[tail]
        self.command[rows] = command
        self.safe_state[rows] = safe
        self.action[rows] = action
        self.within_period[rows] = False
        self.latency_ns[rows] = 0
        count[0] += n                     # after the rows: the reader may take them now

    def drain(self, limit: int | None = None) -> RecordBatch | None:
        """Copies of the rows written since the last drain (at most `limit`), or None."""
        end = self.written
        start = max(self.read, end - self.capacity)
        if limit is not None:
            end = min(end, start + int(limit))
        if end <= start:
            return None
        idx = np.arange(start, end) % self.capacity
        batch = RecordBatch(**{f.name: getattr(self, f.name)[idx]
                               for f in dataclasses.fields(RecordBatch)})
        # Rows the producer overwrote while we copied (it was a whole ring ahead) are lost.
        overwritten = max(0, self.written - self.capacity - start)
        self.lost += (start - self.read) + min(overwritten, end - start)
        if overwritten:
            keep = slice(min(overwritten, end - start), None)
            batch = RecordBatch(**{f.name: getattr(batch, f.name)[keep]
                                   for f in dataclasses.fields(RecordBatch)})
        self.read = end
        return batch if batch.count else None


@dataclasses.dataclass
class LoopCounters:
    """What the loop did, since it started (samples of the source)."""

    samples: int = 0          # samples seen (answered + missed)
    answered: int = 0         # samples a command was written for
    within_period: int = 0    # ... of which the command left within one period of arrival
    missed: int = 0           # samples skipped because a newer one was already waiting
    held: int = 0             # answered by repeating the previous command (bad sample)
    zeroed: int = 0           # answered with zero force (fault)
    write_failures: int = 0   # the IO could not send
    changes_applied: int = 0  # submitted changes applied at a sample boundary
    changes_failed: int = 0
    overrun_wakeups: int = 0  # wake-ups that found more than one sample waiting


class LoopRuntime:
    """Runs a DiscreteController and a Supervisor against a LoopIO until stop().

    Args:
        io: the hardware side.
        controller: the sampled law; its sample rate must be the IO's.
        supervisor: decides per sample (run, hold, zero, resume).
        records: the ring the ROS side drains (a fresh one by default).
        latency_window: recent latencies kept for percentiles.
        max_samples: stop after this many samples (0: run until stop()).
        missed_policy: 'step' or 'hold' (module docstring).
        max_catch_up: missed samples per wake-up the law runs over at most ('step').
    """

    def __init__(self, io: LoopIO, controller: DiscreteController, supervisor: Supervisor,
                 records: SampleRecords | None = None, latency_window: int = 20000,
                 max_samples: int = 0, missed_policy: str = 'step', max_catch_up: int = 1000):
        if missed_policy not in MISSED_POLICIES:
            raise ValueError(f'missed_policy must be one of {list(MISSED_POLICIES)}, got '
                             f'{missed_policy!r}')
        self.missed_policy = missed_policy
        self.max_catch_up = int(max_catch_up)
        self.io = io
        self._on_wire = getattr(io, 'on_wire', None)     # LoopIO's optional on_wire
        self._check_rate(controller)
        self.controller = controller
        self.supervisor = supervisor
        self.records = records or SampleRecords()
        self.counters = LoopCounters()
        self.period_ns = int(round(1e9 / io.sample_rate_hz))
        self.max_samples = int(max_samples)
        self.events: collections.deque[tuple[str, str]] = collections.deque(maxlen=1000)
        self._pending: collections.deque[Callable[['LoopRuntime'], object]] = \
            collections.deque()
        self.latency = RecentTimes(latency_window)   # arrival to command sent, ns
        self._last_command = np.zeros(6)
        self._last_safe = False
        self._stop = False
        self.running = False
        self.first_sample_s = None          # perf_counter of the first and last sample seen
        self.last_sample_s = None

    # -- the ROS side's hand-off -----------------------------------------------------------
    def submit(self, change: Callable[['LoopRuntime'], object]) -> None:
        """Run change(runtime) in the loop thread before the next sample is handled."""
        self._pending.append(change)

    def replace_controller(self, controller: DiscreteController) -> None:
        """(In the loop thread, from a submitted change.) Continue with another controller."""
        self._check_rate(controller)
        self.controller = controller

    # The law changes a host asks for (from its own thread; RemoteLoop takes the same ones
    # to a loop in another process): each takes effect at the next sample boundary.
    def swap_law(self, law, delay_compensation: bool, force_limit: float | None,
                 replay_s: float) -> None:
        """Change the law bumplessly: its state is replayed here, in the caller's thread,
        over the input history while the loop keeps stepping (prepare_swap); the loop
        commits it, replaying only the samples run since."""
        prepared = self.controller.prepare_swap(law, delay_compensation=delay_compensation,
                                                replay_s=replay_s)

        def commit(runtime):
            controller = runtime.controller
            controller.force_limit = force_limit
            try:
                controller.commit_swap(prepared)
            except ValueError:           # the controller was replaced meanwhile: in full
                controller.swap_law(law, delay_compensation=delay_compensation,
                                    replay_s=replay_s)

        self.submit(commit)

    def restart_with(self, controller: DiscreteController) -> None:
        """Continue with `controller` (a new command pipeline: a restart, fading in)."""
        self.submit(lambda runtime: runtime.replace_controller(controller))

    def set_supervisor_config(self, config) -> None:
        self.submit(lambda runtime: setattr(runtime.supervisor, 'config', config))

    def clear_fault(self, because: str) -> None:
        self.submit(lambda runtime: runtime.supervisor.clear(because))

    def inject(self, force) -> None:
        """Add force (K, 6) N to the next K commands (DiscreteController.inject)."""
        self.submit(lambda runtime: runtime.controller.inject(force))

    @property
    def sample_rate_hz(self) -> float:
        return self.io.sample_rate_hz

    def _check_rate(self, controller: DiscreteController) -> None:
        rate = self.io.sample_rate_hz
        if abs(controller.sample_rate_hz - rate) > 1e-9 * rate:
            raise ValueError(f'the controller runs at {controller.sample_rate_hz:g} Hz but the '
                             f'rig samples at {rate:g} Hz: they must agree')

    def stop(self) -> None:
        self._stop = True

    @property
    def elapsed_s(self) -> float:
        """Wall time from the first to the last sample seen, s."""
        if self.first_sample_s is None:
            return 0.0
        return self.last_sample_s - self.first_sample_s

    def latency_percentiles(self, *q: float) -> list[float]:
        """Percentiles of the recent arrival-to-command-sent latencies, ns (0 before any)."""
        return self.latency.percentiles(*q)

    # -- the loop ----------------------------------------------------------------------------
    def run(self, wait_timeout_s: float = 0.05) -> None:
        """Serve samples until stop() (or max_samples). Call from the loop's own thread."""
        io, pending = self.io, self._pending
        self.running = True
        try:
            while not self._stop:
                samples = io.wait(wait_timeout_s)
                while pending:
                    self._apply(pending.popleft())
                if not samples:
                    if getattr(io, 'done', False):
                        break                  # a source with an end (a timed simulation)
                    continue
                self.handle(samples)
                if self.max_samples and self.counters.samples >= self.max_samples:
                    break
        finally:
            self.running = False

    def handle(self, samples: list) -> None:
        """One wake-up's samples (oldest first, at least one; the older ones LoopSamples or
        SampleBlocks, the newest a LoopSample): all but the newest counted as missed (the
        law runs over them: missed_policy), the newest answered."""
        self.last_sample_s = time.perf_counter()
        if self.first_sample_s is None:
            self.first_sample_s = self.last_sample_s
        missed = ()
        if len(samples) > 1:
            self.counters.overrun_wakeups += 1
            missed = [self._miss(sample) for sample in samples[:-1]]
            if self.missed_policy == 'step':
                self._catch_up(samples[:-1])
        self._handle(samples[-1], missed)

    def _apply(self, change) -> None:
        try:
            change(self)
        except Exception as error:  # noqa: BLE001 - a bad change must not stop the loop
            self.counters.changes_failed += 1
            self.events.append(('error', f'change not applied: {error}'))
        else:
            self.counters.changes_applied += 1

    def _miss(self, sample: LoopSample | SampleBlock) -> tuple:
        """Count a missed sample (or a block of them); its record (what the target held for
        it, asked of the IO before the newest is answered), written once the newest is."""
        c = self.counters
        count = sample.count if isinstance(sample, SampleBlock) else 1
        c.samples += count
        c.missed += count
        force, safe = self._last_command, self._last_safe
        if self._on_wire is not None:    # record what the target got, not what we last sent
            written = self._on_wire(sample)
            if written.force is not None:
                force, safe = written.force, written.safe_state
        return sample, force, safe

    def _catch_up(self, missed: list) -> None:
        """Run the law over the last max_catch_up missed samples since the last bad one (a
        bad sample is held, as when answered), in one propagation; not while faulted or
        zeroed. `missed`: LoopSamples and SampleBlocks, oldest first."""
        if self._last_safe or self.supervisor.state != 'running':
            return
        run, total = [], 0
        for item in reversed(missed):
            if isinstance(item, SampleBlock):
                take = min(item.count, self.max_catch_up - total)
                run.append((item.leg_force[-take:], item.applied_force[-take:],
                            item.base_accel[-take:]))
            elif item.valid is _ALL_VALID or item.valid.all():
                take = 1
                run.append((item.leg_force[None], None if item.applied_force is None
                            else item.applied_force[None],
                            None if item.base_accel is None else item.base_accel[None]))
            else:
                break
            total += take
            if total >= self.max_catch_up:
                break
        if not run:
            return
        run.reverse()
        first = run[0]
        try:
            if len(run) == 1:
                self.controller.catch_up(*first)
            else:
                self.controller.catch_up(
                    np.concatenate([r[0] for r in run]),
                    None if first[1] is None else np.concatenate([r[1] for r in run]),
                    None if first[2] is None else np.concatenate([r[2] for r in run]))
        except ValueError:
            pass                              # not finite: as held samples

    def _handle(self, sample: LoopSample, missed=()) -> None:
        c = self.counters
        c.samples += 1
        supervisor, controller = self.supervisor, self.controller
        valid = sample.valid
        action = RUN if valid is _ALL_VALID and supervisor.state == 'running' \
            and supervisor.clean else supervisor.on_sample(valid)
        safe = False
        if action == RESUME:
            controller.restart()
            self.events.append(('info', f'{supervisor.resumed_because}: control resumes, '
                                        'fading in'))
        if action == RUN or action == RESUME:
            try:
                force = controller.step(sample.leg_force, sample.applied_force,
                                        sample.base_accel)
            except ValueError:               # a non-finite applied force (no r to run on)
                # or base acceleration (for a law that feeds it forward)
                force, action = self._last_command, HOLD
                supervisor.held_samples += 1
            else:
                if not supervisor.check_command(force):
                    controller.restart()
                    force, safe = np.zeros(6), True
                    self._announce_fault()
        elif action == HOLD:
            force = self._last_command
        else:                                              # ZERO
            if not self._last_safe:
                self._announce_fault()
            force, safe = np.zeros(6), True
        written = self.io.write(sample, force, safe)
        wire_force, wire_safe = force, safe
        recorded = ACTION_ZERO if safe else _ACTION_OF[action]
        if isinstance(written, Written):        # the wire says otherwise: record the wire
            sent_ns = written.sent_ns
            if written.force is not None:
                wire_force, wire_safe = written.force, written.safe_state
                recorded = ACTION_ZERO if wire_safe else recorded
            if not written.answered:
                recorded = ACTION_MISSED
        else:
            sent_ns = written
        if sent_ns:
            latency = sent_ns - sample.arrival_ns
            within = latency < self.period_ns
            c.answered += 1
            c.within_period += within
            self.latency.add(latency)
        else:
            latency, within = 0, False
            c.write_failures += 1
        if action == HOLD:
            c.held += 1
        elif action == ZERO or safe:
            c.zeroed += 1
        self._last_command, self._last_safe = force, safe
        records = self.records
        for old, held, held_safe in missed:          # in index order, before the newest
            if isinstance(old, SampleBlock):
                records.add_block(old, held, held_safe, ACTION_MISSED)
            else:
                records.add(old, held, held_safe, ACTION_MISSED, False, 0)
        records.add(sample, wire_force, wire_safe, recorded, within, latency)

    def _announce_fault(self) -> None:
        self.events.append(('error', f'fault: {self.supervisor.reason}; '
                                     'commanding zero force'))
