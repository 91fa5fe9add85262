"""The loop in a process of its own, and its host's view of it (RemoteLoop). No ROS.

    ROS host                                     loop process (no rclpy, no ROS import)
    RemoteLoop  -- pipe: law changes, stop -->   main thread: LoopRuntime.run() (core/loop.py)
                <-- pipe: events, IO status --   a control thread: the pipe, the status
                <== shared ring: every record ==   record, the host's liveness
                <== seqlock: counters, supervisor

Why a process: the loop then shares no interpreter lock with the ROS side (rclpy's
executor, the batch messages built in Python every few ms), which held the in-process
thread off for up to milliseconds: enough to miss every deadline at 5 and 10 kHz.

Start. RemoteLoop runs ``python -m iso_controller.core.loop_process FD`` with one end of a
socket pair and the two shared blocks (core/shared_memory.py) as inherited descriptors, and
sends it a LoopSetup: the IO recipe (a module-level function and its keyword arguments:
the IO is made where it runs, it owns the socket or the boards), the controller and the
supervisor as they are (pickled), the runtime's options and the real-time options (applied
to the loop process's main thread, the loop's).

Law changes cross as data (the law's arrays, a supervisor config, an injection) and take
effect as in the thread variant: the control thread replays a new law's state over the
loop's own input history while the loop keeps stepping, and the loop commits it at a
sample boundary (LoopRuntime.swap_law), bumplessly.

Death. If the loop process dies, the host's pipe ends: RemoteLoop.running turns False
and an error event says so (the host reports ERROR); the outputs are the target's watchdog's
business. If the host dies, the loop process's end of the pipe ends (or the kernel's
parent-death signal arrives): the loop stops, its IO sends the final SAFE and closes, within
one control tick (CONTROL_TICK_S) and one wait of the loop.
"""

from __future__ import annotations

import collections
import ctypes
import dataclasses
import importlib
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from multiprocessing.connection import Connection

import numpy as np

from ..timing import RecentTimes
from .loop import LoopCounters, LoopRuntime, SampleRecords
from .realtime import RealtimeOptions, apply_realtime_options, release_realtime_options
from .shared_memory import SeqlockRecord, SharedBlock

__all__ = ['CONTROL_TICK_S', 'RECORDS_CAPACITY', 'IORecipe', 'LoopSetup', 'LoopStartError',
           'RemoteLoop']

#: How often the loop process's control thread looks at the pipe and rewrites the status, s.
CONTROL_TICK_S = 0.005
#: Rows of the shared record ring by default (a little over 6 s at 10 kHz).
RECORDS_CAPACITY = 1 << 16
#: How often it sends the IO's status (its counters for the host's reports), s.
IO_STATUS_PERIOD_S = 0.05

_COUNTERS = tuple(f.name for f in dataclasses.fields(LoopCounters))
_NUMBERS = _COUNTERS + ('running', 'faults', 'held_samples', 'latched', 'first_sample_s',
                        'last_sample_s', 'controller_samples', 'injection_interrupted')
_TEXTS = ('state', 'reason', 'resumed_because')


class LoopStartError(RuntimeError):
    """The loop process could not start; the message says why, in one line."""


@dataclasses.dataclass(frozen=True)
class IORecipe:
    """How to make the loop's IO in the loop process: function 'package.module:name',
    called with kwargs. The IO may have close() (called when the loop ends: leave the
    outputs safe) and status() (a dict of plain values, sent to the host for its reports)."""

    function: str
    kwargs: dict

    def make(self):
        module, name = self.function.split(':')
        return getattr(importlib.import_module(module), name)(**self.kwargs)


@dataclasses.dataclass(frozen=True)
class LoopSetup:
    io: IORecipe
    controller: object                       # core.controller.DiscreteController
    supervisor: object                       # core.supervisor.Supervisor
    records_capacity: int
    runtime_options: dict                    # LoopRuntime keyword arguments
    realtime: RealtimeOptions
    parent_pid: int


class _TimedRecords(SampleRecords):
    """The host's side of the shared ring: drain() also keeps the latencies of the answered
    samples, for the percentiles the host reports (the loop computes none)."""

    def __init__(self, capacity, block, latency_window: int):
        super().__init__(capacity, block=block)
        self.latency = RecentTimes(latency_window)

    def drain(self, limit=None):
        batch = super().drain(limit)
        if batch is not None:
            self.latency.extend(batch.latency_ns[batch.latency_ns > 0])
        return batch


class _SupervisorView:
    """The loop's supervisor as the status record last showed it (read-only)."""

    def __init__(self, numbers, texts):
        self.state, self.reason = texts['state'] or 'running', texts['reason']
        self.resumed_because = texts['resumed_because']
        self.faults, self.held_samples = int(numbers['faults']), int(numbers['held_samples'])
        self.latched = bool(numbers['latched'])

    @property
    def in_fault(self) -> bool:
        return self.state == 'fault'


class _ControllerView:
    """What the host asks of the loop's controller: an identification's injection."""

    def __init__(self, remote: 'RemoteLoop'):
        self._remote = remote

    @property
    def injection_interrupted(self) -> bool:
        return bool(self._remote.status_numbers()['injection_interrupted'])

    def injection_record(self):
        return self._remote.injection_record


class RemoteLoop:
    """A LoopRuntime in a process of its own, with the runtime's interface for its host:
    records, counters, events, latency, supervisor, the law changes (swap_law, restart_with,
    set_supervisor_config, clear_fault, inject) and start/stop.

    Args:
        io: how the loop process makes its IO.
        inherit_fds: descriptors the IO recipe names (an open socket), inherited as they are.
        controller, supervisor: the loop's, as they start (copied into the loop process).
        sample_rate_hz: the IO's rate.
        records_capacity: rows of the shared record ring.
        latency_window: recent latencies kept for percentiles.
        **runtime_options: LoopRuntime's (missed_policy, max_catch_up, max_samples).
    """

    def __init__(self, io: IORecipe, controller, supervisor, sample_rate_hz: float,
                 records_capacity: int = RECORDS_CAPACITY, latency_window: int = 20000,
                 inherit_fds=(), **runtime_options):
        self._io_recipe, self._runtime_options = io, runtime_options
        self._inherit_fds = tuple(int(fd) for fd in inherit_fds)
        self._start_controller, self._start_supervisor = controller, supervisor
        self.sample_rate_hz = float(sample_rate_hz)
        self.period_ns = int(round(1e9 / self.sample_rate_hz))
        self.capacity = int(records_capacity)
        self._records_block = SharedBlock(SampleRecords.layout(self.capacity).size)
        self.records = _TimedRecords(self.capacity, self._records_block, latency_window)
        self.latency = self.records.latency
        self._status_block = SharedBlock(SeqlockRecord.layout(_NUMBERS, _TEXTS).size)
        self._status = SeqlockRecord(self._status_block, _NUMBERS, _TEXTS)
        self.events: collections.deque[tuple[str, str]] = collections.deque(maxlen=1000)
        self.controller = _ControllerView(self)
        self.io_status: dict = {}            # the IO's status() as last sent
        self.summary: dict = {}              # the IO's status() at the end
        self.error = None                    # why the loop process failed, if it did
        self.injection_record = None         # (applied, sensed) N of the last injection
        self._process = None
        self._connection = None
        self._reader = None
        self._lock = threading.Lock()        # one sender on the pipe at a time
        self._ended = threading.Event()

    # -- life ---------------------------------------------------------------------------------
    def start(self, options: RealtimeOptions | None = None, timeout_s: float = 30.0) -> None:
        """Start the loop process and wait until it has made its IO and its loop runs.
        options: the real-time options for its loop (none by default). Once started, a
        second call does nothing.

        Raises:
            LoopStartError: the loop process could not make its IO (the reason, in one
                line) or did not start within timeout_s.
        """
        if self._process is not None:
            return
        ours, theirs = socket.socketpair()
        fds = (theirs.fileno(), self._records_block.fileno(), self._status_block.fileno())
        # Started with SIGINT ignored (inherited through exec): a Ctrl-C reaches the whole
        # process group, and the host stops the loop in order (the final SAFE is the loop
        # process's). The host's own handler is back at once. In the host's group, so
        # that stopping or killing the group (SIGSTOP, SIGKILL) takes both.
        main_thread = threading.current_thread() is threading.main_thread()
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main_thread else None
        try:
            self._process = subprocess.Popen(
                [sys.executable, '-m', 'iso_controller.core.loop_process', *map(str, fds)],
                pass_fds=fds + self._inherit_fds, close_fds=True)
        finally:
            if main_thread:
                signal.signal(signal.SIGINT, previous)
        theirs.close()
        self._connection = Connection(ours.detach())
        try:
            self._send(('setup', LoopSetup(self._io_recipe, self._start_controller,
                                           self._start_supervisor, self.capacity,
                                           self._runtime_options, options or RealtimeOptions(),
                                           os.getpid())))
            if not self._connection.poll(timeout_s):
                raise LoopStartError(f'the loop process did not start within {timeout_s:g} s')
            kind, *body = self._connection.recv()
        except (OSError, EOFError) as error:
            self._ended.set()
            raise LoopStartError(f'the loop process ended at start ({error})') from None
        if kind != 'ready':
            self._ended.set()
            self._process.wait()
            raise LoopStartError(body[1] if kind == 'finished' and body[1] else
                                 f'the loop process answered {kind!r} at start')
        self._reader = threading.Thread(target=self._read, name='iso loop pipe', daemon=True)
        self._reader.start()

    def is_alive(self) -> bool:
        return self._process is not None and not self._ended.is_set()

    def stop(self, timeout_s: float = 3.0) -> None:
        """Stop the loop (its IO leaves the outputs safe), wait for the process to end."""
        if self._process is None:
            return
        try:
            self._send(('stop',))
        except OSError:
            pass                               # already gone
        self._ended.wait(timeout_s)
        try:
            self._process.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self._process.kill()
            self._process.wait()

    def join(self, timeout: float | None = None) -> None:
        self._ended.wait(timeout)

    @property
    def pid(self) -> int | None:
        return None if self._process is None else self._process.pid

    # -- the runtime's interface ----------------------------------------------------------------
    def status_numbers(self) -> dict:
        """The loop process's status record: counters, supervisor and controller figures."""
        return self._status.read()[0]

    @property
    def counters(self) -> LoopCounters:
        numbers = self.status_numbers()
        return LoopCounters(**{name: int(numbers[name]) for name in _COUNTERS})

    @property
    def supervisor(self) -> _SupervisorView:
        return _SupervisorView(*self._status.read())

    @property
    def running(self) -> bool:
        return self.is_alive() and bool(self.status_numbers()['running'])

    @property
    def elapsed_s(self) -> float:
        numbers = self.status_numbers()
        return max(0.0, numbers['last_sample_s'] - numbers['first_sample_s'])

    def latency_percentiles(self, *q: float) -> list[float]:
        return self.latency.percentiles(*q)

    def swap_law(self, law, delay_compensation, force_limit, replay_s) -> None:
        self._send(('swap_law', law, delay_compensation, force_limit, replay_s))

    def restart_with(self, controller) -> None:
        self.injection_record = None
        self._send(('restart_with', controller))

    def set_supervisor_config(self, config) -> None:
        self._send(('set_supervisor_config', config))

    def clear_fault(self, because: str) -> None:
        self._send(('clear_fault', because))

    def inject(self, force) -> None:
        self.injection_record = None
        self._send(('inject', np.asarray(force, dtype=float)))

    # -- the pipe -----------------------------------------------------------------------------
    def _send(self, message) -> None:
        with self._lock:
            self._connection.send(message)

    def _read(self) -> None:
        """(The pipe's thread.) Events, the IO's status, the injection record, the end."""
        try:
            while True:
                kind, *body = self._connection.recv()
                if kind == 'event':
                    self.events.append(tuple(body))
                elif kind == 'io_status':
                    self.io_status = body[0]
                elif kind == 'injection':
                    self.injection_record = tuple(body)
                elif kind == 'finished':
                    self.summary, self.error = body
                    if self.error:
                        self.events.append(('error', f'the loop stopped: {self.error}'))
                    break
        except (EOFError, OSError):
            code = self._process.wait()
            self.error = f'the loop process ended unexpectedly (exit code {code})'
            self.events.append(('error', f'{self.error}: no commands from it; the target '
                                         "holds its outputs until its own watchdog zeroes them"))
        finally:
            self._ended.set()


# -- the loop process ------------------------------------------------------------------------
class _Control:
    """The loop process's control thread: the host's messages, the status record, events."""

    #: What the host may ask (LoopRuntime's law changes).
    CHANGES = ('swap_law', 'restart_with', 'set_supervisor_config', 'clear_fault', 'inject')

    def __init__(self, connection: Connection, runtime: LoopRuntime, status: SeqlockRecord,
                 parent_pid: int):
        self.connection, self.runtime, self.status = connection, runtime, status
        self.parent_pid = parent_pid
        self.loop_ended = threading.Event()
        self.lock = threading.Lock()
        self._injection_sent = None
        self._next_io_status = 0.0

    def send(self, message) -> None:
        with self.lock:
            self.connection.send(message)

    def run(self) -> None:
        runtime = self.runtime
        try:
            while not self.loop_ended.is_set():
                if self.connection.poll(CONTROL_TICK_S):
                    kind, *body = self.connection.recv()
                    if kind == 'stop':
                        break
                    self._apply(kind, body)
                if os.getppid() != self.parent_pid:
                    break                                   # the host died
                self.publish()
        except (EOFError, OSError):
            pass                                             # the host's end is gone
        finally:
            runtime.stop()

    def _apply(self, kind, body) -> None:
        runtime = self.runtime
        try:
            if kind not in self.CHANGES:
                raise ValueError(f'unknown change {kind!r}')
            getattr(runtime, kind)(*body)
        except Exception as error:  # noqa: BLE001 - a bad change must not stop the loop
            runtime.events.append(('error', f'change not applied: {error}'))

    def publish(self) -> None:
        runtime = self.runtime
        events = runtime.events
        while events:
            self.send(('event', *events.popleft()))
        supervisor, controller, counters = runtime.supervisor, runtime.controller, \
            runtime.counters
        numbers = {name: getattr(counters, name) for name in _COUNTERS}
        numbers.update(running=runtime.running, faults=supervisor.faults,
                       held_samples=supervisor.held_samples, latched=supervisor.latched,
                       first_sample_s=runtime.first_sample_s or 0.0,
                       last_sample_s=runtime.last_sample_s or 0.0,
                       controller_samples=controller.samples,
                       injection_interrupted=controller.injection_interrupted)
        self.status.write(numbers, {'state': supervisor.state, 'reason': supervisor.reason,
                                    'resumed_because': supervisor.resumed_because})
        record = controller.injection_record()
        if record is not None and record[0] is not self._injection_sent:
            self._injection_sent = record[0]              # the same arrays until the next
            self.send(('injection', *record))
        now = time.monotonic()
        if now >= self._next_io_status and hasattr(runtime.io, 'status'):
            self._next_io_status = now + IO_STATUS_PERIOD_S
            self.send(('io_status', runtime.io.status()))


def _die_with_parent() -> None:
    """Ask the kernel for SIGTERM when the host dies (Linux prctl PR_SET_PDEATHSIG: when
    the host's thread that started this process ends, which is its main thread)."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):
        pass                                   # the pipe's end still tells


def serve(connection: Connection, records_block: SharedBlock,
          status_block: SharedBlock) -> int:
    """The loop process: make the IO, run the loop on this (main) thread until the host
    says stop or dies, leave the outputs safe. Returns the exit code."""
    _die_with_parent()
    kind, setup = connection.recv()
    assert kind == 'setup', kind
    status = SeqlockRecord(status_block, _NUMBERS, _TEXTS)
    error, io, summary = None, None, {}
    try:
        io = setup.io.make()
        records = SampleRecords(setup.records_capacity, block=records_block)
        runtime = LoopRuntime(io, setup.controller, setup.supervisor, records=records,
                              **setup.runtime_options)
        signal.signal(signal.SIGTERM, lambda *_: runtime.stop())
        control = _Control(connection, runtime, status, setup.parent_pid)
        control.send(('ready',))
        for line in apply_realtime_options(setup.realtime):
            runtime.events.append(('info', line))
        thread = threading.Thread(target=control.run, name='iso loop control', daemon=True)
        thread.start()
        try:
            runtime.run()
        finally:
            control.loop_ended.set()
            release_realtime_options(setup.realtime)
            thread.join(1.0)
            control.publish()
    except Exception as exc:  # noqa: BLE001 - reported to the host in one line
        error = f'{type(exc).__name__}: {exc}'
    finally:
        if io is not None:
            if hasattr(io, 'status'):
                summary = io.status()
            if hasattr(io, 'close'):
                io.close()                     # outputs safe (the final SAFE), socket closed
    try:
        connection.send(('finished', summary, error))
    except OSError:
        pass
    return 0 if error is None else 3


def main(argv=None) -> int:
    connection_fd, records_fd, status_fd = (int(a) for a in (argv or sys.argv[1:])[:3])
    connection = Connection(connection_fd)
    records = SharedBlock(os.fstat(records_fd).st_size, fd=records_fd)
    status = SharedBlock(os.fstat(status_fd).st_size, fd=status_fd)
    return serve(connection, records, status)


if __name__ == '__main__':
    sys.exit(main())
