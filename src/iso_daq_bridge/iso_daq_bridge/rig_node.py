"""iso_rig: the rig in one process. DAQ backend -> bridge engine -> controller -> outputs,
closed in a loop thread of its own; ROS around it, never in it.

    loop thread   backend.poll -> BridgeEngine (checks, calibration, bias, watchdog)
                  -> Supervisor -> DiscreteController.step -> BridgeEngine.answer
                  -> backend.write, per sample, with no rclpy call on the way
                  (iso_controller.core.loop.LoopRuntime, iso_daq_bridge.loop_io)
    ROS thread    node iso_controller: the controller's whole interface (parameters with
                  live validation, ~/set_payload, ~/reload_rig, controller/status,
                  /diagnostics), law changes handed to the loop at a sample boundary;
                  the loop's records published off the loop (every sample on the batch
                  topics, every N-th on the per-sample and standard topics)
                  node iso_daq_bridge: bridge/status and its /diagnostics

Both nodes read the same parameter file (sections iso_controller and iso_daq_bridge, as
for the two-process path); the loop's own options are iso_daq_bridge parameters `loop.*`
(docs/daq_bridge.md). Commands never cross DDS: actuator_command is only a record here.
"""

from __future__ import annotations

import json
import signal
import sys
import threading
import time

__all__ = ['main', 'RIG_LOOP_PARAMETERS']

#: iso_daq_bridge parameters of the in-process loop: name -> (default, description).
RIG_LOOP_PARAMETERS = {
    'loop.realtime_priority': (0, 'SCHED_FIFO priority 1..99 of the loop thread (0: off)'),
    'loop.cpu_affinity': ([-1], 'CPUs the loop thread may run on ([-1]: any)'),
    'loop.lock_memory': (False, 'mlockall the process while the loop runs'),
    'loop.gc_freeze': (False, "freeze and disable Python's garbage collector while the loop "
                              'runs'),
    'loop.switch_interval_s': (1e-4, 'GIL switch interval, s: the longest another Python '
                                     'thread holds the loop off (0: the default 5 ms)'),
    'loop.summary_file': ('', 'write a JSON run summary here at shutdown (empty: none)'),
}


def realtime_options(node):
    from iso_controller.core.realtime import RealtimeOptions
    value = {name: node.get_parameter(name).value for name in RIG_LOOP_PARAMETERS}
    cpus = tuple(int(c) for c in value['loop.cpu_affinity'] if int(c) >= 0)
    options = RealtimeOptions(realtime_priority=int(value['loop.realtime_priority']),
                              cpu_affinity=cpus, lock_memory=bool(value['loop.lock_memory']),
                              gc_freeze=bool(value['loop.gc_freeze']),
                              switch_interval_s=float(value['loop.switch_interval_s']))
    options.check()
    return options


def run_summary(runtime, engine, sender) -> dict:
    """The run as plain data (loop.summary_file; also what a bench reads)."""
    import dataclasses
    p50, p99, p100 = runtime.latency_percentiles(50, 99, 100)
    status = engine.status()
    return {
        'path': 'in_process',
        'rate_hz': runtime.io.sample_rate_hz,
        **dataclasses.asdict(runtime.counters),
        'records_lost': runtime.records.lost,
        'latency_us': {'p50': p50 / 1e3, 'p99': p99 / 1e3, 'max': p100 / 1e3},
        'faults': runtime.supervisor.faults,
        'watchdog_trips': status['watchdog_trips'],
        'bridge': {k: v for k, v in status.items() if isinstance(v, (int, float, str, bool))},
        'frames_sent': sender.sent,
    }


class LoopThread(threading.Thread):
    """runtime.run() in a thread of its own, with the real-time options applied to it."""

    def __init__(self, runtime, options):
        super().__init__(name='iso_rig loop', daemon=True)
        self.runtime, self.options = runtime, options
        self.error = None

    def run(self):
        from iso_controller.core.realtime import (apply_realtime_options,
                                                  release_realtime_options)
        for line in apply_realtime_options(self.options):
            self.runtime.events.append(('info', line))
        try:
            self.runtime.run()
        except Exception as error:  # noqa: BLE001 - reported by the main thread
            self.error = error
        finally:
            release_realtime_options(self.options)


def main(argv=None) -> int:
    import rclpy
    from rclpy.context import Context
    from rclpy.experimental import EventsExecutor

    from iso_controller.controller_node import ControllerNode
    from iso_controller.core.loop import LoopRuntime
    from iso_controller.core.rig import RigError
    from iso_controller.core.settings import SettingsError

    from .backends import BackendError
    from .bridge_node import BridgeNode
    from .calibration import CalibrationError
    from .loop_io import BridgeLoopIO

    argv = sys.argv if argv is None else argv
    context = Context()
    rclpy.init(args=argv, context=context)
    stop = []
    # Our own handlers: a process started in the background (SIGINT ignored) still stops
    # on SIGINT and SIGTERM, and a stop never interrupts a publish half-way.
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.append(True))
    bridge = controller = thread = None
    code = 0
    try:
        try:
            bridge = BridgeNode(context, in_process=True)
            for name, (default, text) in RIG_LOOP_PARAMETERS.items():
                bridge.node.declare_parameter(name, default)
            options = realtime_options(bridge.node)
            io = BridgeLoopIO(bridge.engine, bridge.backend, bridge.sender)
            controller = ControllerNode(
                context=context,
                runtime_factory=lambda law, supervisor: LoopRuntime(io, law, supervisor))
        except (BackendError, CalibrationError, SettingsError, RigError, ValueError,
                rclpy.exceptions.InvalidParameterValueException,
                rclpy.exceptions.InvalidParameterTypeException) as error:
            print(f'iso_rig: cannot start: {error}', file=sys.stderr, flush=True)
            return 2
        runtime = controller.runtime
        thread = LoopThread(runtime, options)
        thread.start()
        executor = EventsExecutor(context=context)
        executor.add_node(controller)
        executor.add_node(bridge.node)
        period = 1.0 / max(float(bridge.params['status_rate_hz']), 0.1)
        next_report = time.monotonic() + period
        engine = bridge.engine
        while context.ok() and not stop and thread.is_alive():
            executor.spin_once(timeout_sec=0.01)
            now = time.monotonic()
            if now >= next_report or engine.watchdog.tripped != bridge.last_state:
                bridge.last_state = engine.watchdog.tripped
                next_report = now + period
                bridge.report()
        runtime.stop()
        thread.join(timeout=2.0)
        controller.publish_loop_records()
        if thread.error is not None:
            print(f'iso_rig: the loop stopped: {thread.error!r}', file=sys.stderr, flush=True)
            code = 3
        summary_file = bridge.node.get_parameter('loop.summary_file').value
        if summary_file:
            with open(summary_file, 'w') as f:
                json.dump(run_summary(runtime, engine, bridge.sender), f, indent=1)
    finally:
        if thread is not None and thread.is_alive():
            controller.runtime.stop()
            thread.join(timeout=2.0)
        if bridge is not None:
            bridge.close()              # outputs to zero (SAFE) if there is a target
        if controller is not None:
            controller.destroy_node()
        rclpy.try_shutdown(context=context)
    return code


if __name__ == '__main__':
    sys.exit(main())
