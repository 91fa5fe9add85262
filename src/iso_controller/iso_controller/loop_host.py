"""Hosting an in-process loop (core/loop.py) in a ROS process: the pieces iso_rig and
iso_sim_rig share. The loop's thread, its real-time options as parameters, the run summary.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import threading
import time

from .core.loop_process import RemoteLoop
from .core.realtime import RealtimeOptions, apply_realtime_options, release_realtime_options
from .node_main import StopSignals, help_requested, init_or_refuse, start_error_text
from .parameters import ParameterSpec, declare_parameters

__all__ = ['LOOP_PARAMETERS', 'LOOP_PROCESS_PARAMETERS', 'LoopProcess', 'LoopThread',
           'declare_loop_parameters', 'realtime_options', 'run_summary', 'write_summary']

#: Parameters of the loop's host node (all fixed at start): name -> ParameterSpec.
LOOP_PARAMETERS = {
    'loop.realtime_priority': ParameterSpec(0, 'SCHED_FIFO priority 1..99 of the loop thread '
                                            '(0: off)', (0, 99), read_only=True),
    'loop.cpu_affinity': ParameterSpec([-1], 'CPUs the loop thread may run on ([-1]: any)',
                                       read_only=True),
    'loop.lock_memory': ParameterSpec(False, 'mlockall the process while the loop runs',
                                      read_only=True),
    'loop.gc_freeze': ParameterSpec(False, "freeze and disable Python's garbage collector "
                                    'while the loop runs', read_only=True),
    'loop.switch_interval_s': ParameterSpec(1e-4, 'GIL switch interval, s: the longest another '
                                            'Python thread holds the loop off (0: the default '
                                            '5 ms)', (0.0, 1.0), read_only=True),
    'loop.slice_s': ParameterSpec(1e-4, "the loop thread's scheduler time slice, s, 0 or "
                                  '1e-4..0.1 (Linux 6.12 on, no privilege needed; 0: the '
                                  "kernel's, ~3 ms): a short slice lets the loop take the CPU "
                                  'from a busy process the moment a frame wakes it',
                                  (0.0, 0.1), read_only=True),
    'loop.summary_file': ParameterSpec('', 'write a JSON run summary here at shutdown (empty: '
                                       'none)', read_only=True),
    'loop.busy_poll_s': ParameterSpec(0.0, 'iso_rig, udp backend: spin on the socket from '
                                      'this long before the next frame is due to this long '
                                      'after, s, sleeping in select() otherwise (0: never '
                                      'spin); wakes the loop in microseconds instead of tens, '
                                      'at the cost of a core while it spins', (0.0, 1.0),
                                      read_only=True),
}


#: iso_rig's choice of where its loop runs (fixed at start).
LOOP_PROCESS_PARAMETERS = {
    'loop.process': ParameterSpec(True, 'run the loop in a process of its own, which shares '
                                  'no interpreter lock with the ROS side '
                                  '(core/loop_process.py); false: in a thread of this process',
                                  read_only=True),
}


def declare_loop_parameters(node) -> None:
    declare_parameters(node, LOOP_PARAMETERS)


def realtime_options(node) -> RealtimeOptions:
    """The loop.* parameters as RealtimeOptions (ValueError naming a bad one)."""
    value = {name: node.get_parameter(name).value for name in LOOP_PARAMETERS}
    cpus = tuple(int(c) for c in value['loop.cpu_affinity'] if int(c) >= 0)
    options = RealtimeOptions(realtime_priority=int(value['loop.realtime_priority']),
                              cpu_affinity=cpus, lock_memory=bool(value['loop.lock_memory']),
                              gc_freeze=bool(value['loop.gc_freeze']),
                              switch_interval_s=float(value['loop.switch_interval_s']),
                              slice_s=float(value['loop.slice_s']))
    options.check()
    return options


def run_summary(runtime, **extra) -> dict:
    """The run as plain data: the loop's counters and latency (us), plus `extra`."""
    p50, p99 = runtime.latency_percentiles(50, 99)
    p100 = runtime.latency.maximum
    return {
        'path': 'loop_process' if isinstance(runtime, RemoteLoop) else 'in_process',
        'rate_hz': runtime.sample_rate_hz,
        **dataclasses.asdict(runtime.counters),
        'records_lost': runtime.records.lost,
        'latency_us': {'p50': p50 / 1e3, 'p99': p99 / 1e3, 'max': p100 / 1e3},
        'faults': runtime.supervisor.faults,
        'elapsed_s': runtime.elapsed_s,
        **extra,
    }


def write_summary(node, runtime, **extra) -> None:
    """Write run_summary to the node's loop.summary_file, if one is set."""
    path = node.get_parameter('loop.summary_file').value
    if path:
        with open(path, 'w') as f:
            json.dump(run_summary(runtime, **extra), f, indent=1)


class LoopThread(threading.Thread):
    """runtime.run() in a thread of its own, with the real-time options applied to it; the
    lines they print go to the runtime's events (logged by the ROS side)."""

    def __init__(self, runtime, options: RealtimeOptions):
        super().__init__(name='iso loop', daemon=True)
        self.runtime, self.options = runtime, options
        self.error = None

    def run(self):
        for line in apply_realtime_options(self.options):
            self.runtime.events.append(('info', line))
        try:
            self.runtime.run()
        except Exception as error:  # noqa: BLE001 - reported by the main thread
            self.error = error
        finally:
            release_realtime_options(self.options)


class LoopProcess:
    """The life of a process that hosts a loop (iso_rig, iso_sim_rig): a context of its
    own, SIGINT and SIGTERM turned into a clean stop (also for a process started in the
    background, where SIGINT is ignored), the loop thread, and the ROS thread's spin.

        with LoopProcess('iso_rig', argv) as process:
            ... build the nodes on process.context ...
            code = process.serve(runtime, options, nodes, tick=..., done=...)
    """

    def __init__(self, name: str, argv=None, help=None):
        """help(): the text printed for -h / --help (node_main.help_text, built only then),
        then SystemExit(0); a bad params file: one line and SystemExit(2)
        (node_main.init_or_refuse)."""
        from rclpy.context import Context
        if help is not None and help_requested(argv):
            print(help())
            raise SystemExit(0)
        self.name = name
        self.context = Context()
        init_or_refuse(name, argv, self.context)
        self.stopping = StopSignals()       # the suite's one stop rule (node_main.py)
        self.thread = None
        self.remote = None                  # a RemoteLoop, when the loop has its own process
        self.executor = None
        self._nodes = []

    def add_nodes(self, nodes) -> None:
        """Serve these nodes from the ROS thread (before or by serve())."""
        from rclpy.experimental import EventsExecutor
        if self.executor is None:
            self.executor = EventsExecutor(context=self.context)
        for node in nodes:
            if node not in self._nodes:
                self.executor.add_node(node)
                self._nodes.append(node)

    def __enter__(self) -> 'LoopProcess':
        return self

    def __exit__(self, *exc) -> None:
        import rclpy
        self.stop_loop()
        if self.executor is not None:
            self.executor.shutdown()
        rclpy.try_shutdown(context=self.context)

    def refuse(self, error) -> int:
        """Say in one line why the process cannot start; the exit code for that (2)."""
        print(f'{self.name}: cannot start: {start_error_text(error)}', file=sys.stderr,
              flush=True)
        return 2

    def serve(self, runtime, options: RealtimeOptions, nodes=(), tick=None,
              done=None) -> int:
        """Run the loop (a LoopRuntime in a thread here, or a RemoteLoop's own process) and
        spin the nodes until a stop signal, the loop's end or done(); tick() after every
        spin. Returns 0, or 3 if the loop failed."""
        self.add_nodes(nodes)
        executor = self.executor
        if isinstance(runtime, RemoteLoop):
            self.remote = runtime
            runtime.start(options)
            alive = runtime.is_alive
        else:
            self.thread = LoopThread(runtime, options)
            self.thread.start()
            alive = self.thread.is_alive
        while self.context.ok() and not self.stopping and alive() \
                and not (done is not None and done()):
            executor.spin_once(timeout_sec=0.01)
            if tick is not None:
                tick()
        self.stop_loop()
        error = runtime.error if self.remote is not None else \
            (None if self.thread.error is None else repr(self.thread.error))
        if error is not None:
            print(f'{self.name}: the loop stopped: {error}', file=sys.stderr, flush=True)
            return 3
        return 0

    def spin_for(self, seconds: float) -> None:
        """Serve the nodes a little longer (a last report on its way out)."""
        end = time.monotonic() + seconds
        while time.monotonic() < end and self.context.ok():
            self.executor.spin_once(timeout_sec=0.05)

    def stop_loop(self) -> None:
        if self.remote is not None:
            self.remote.stop()
        if self.thread is not None and self.thread.is_alive():
            self.thread.runtime.stop()
            self.thread.join(timeout=2.0)
