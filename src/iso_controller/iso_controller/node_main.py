"""The one main() of the suite's node executables (iso_controller_node, iso_plant_sim,
iso_daq_bridge; iso_rig and iso_sim_rig through loop_host.LoopProcess).

Each runs on a context of its own and turns SIGINT and SIGTERM into a flag that its spin
loop checks between callbacks, so a stop never lands in the middle of a publish (rclpy's
own handler shuts the context down asynchronously, and a publish in flight then fails with
"publisher's context is invalid": an exit 1 on a plain Ctrl-C), and a process started in
the background, where the shell leaves SIGINT ignored, stops on it all the same. Bad input
at start-up is one line on stderr and exit 2, never a traceback.
"""

from __future__ import annotations

import signal
import sys

__all__ = ['StopSignals', 'node_main', 'spin_until_stopped']


class StopSignals:
    """True once SIGINT or SIGTERM arrived (installed in the main thread)."""

    def __init__(self):
        self.requested = False
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, self._on_signal)

    def _on_signal(self, *_):
        self.requested = True

    def __bool__(self) -> bool:
        return self.requested


def node_main(name: str, build, serve, errors=(), argv=None) -> int:
    """Run one executable: build(context) -> a node or a list of nodes (or raises one of
    `errors`, reported as 'NAME: cannot start: ...', exit 2); serve(nodes, stop) runs them
    until stop is true or they are done and returns an exit code (None: 0); each node's
    destroy_node() and the context's shutdown follow in every case."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import ExternalShutdownException

    context = Context()
    rclpy.init(args=sys.argv if argv is None else argv, context=context,
               signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    stop = StopSignals()
    nodes = []
    try:
        try:
            built = build(context)
        except errors as error:
            print(f'{name}: cannot start: {error}', file=sys.stderr, flush=True)
            return 2
        nodes = list(built) if isinstance(built, (list, tuple)) else [built]
        return serve(built, stop) or 0
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    finally:
        for node in reversed(nodes):
            node.destroy_node()
        rclpy.try_shutdown(context=context)


def spin_until_stopped(nodes, stop, timeout_s: float = 0.1) -> None:
    """Serve nodes with the EventsExecutor's spin_once loop until a stop signal.

    The loop, not spin(): in the rclpy 7.1 wheels spin() starves other threads and a
    spin_once loop is the fastest executor path measured here (docs/performance.md)."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    nodes = list(nodes) if isinstance(nodes, (list, tuple)) else [nodes]
    executor = EventsExecutor(context=nodes[0].context)
    for node in nodes:
        executor.add_node(node)
    try:
        while rclpy.ok(context=nodes[0].context) and not stop:
            executor.spin_once(timeout_sec=timeout_s)
    finally:
        executor.shutdown()
