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

import os
import re
import signal
import sys

__all__ = ['StopSignals', 'help_requested', 'help_text', 'init_or_refuse', 'node_main',
           'spin_until_stopped', 'start_error_text']


_INVALID_VALUE = re.compile(r'Invalid parameter value \((?P<value>.*)\) for parameter\. '
                            r'Reason: (?P<reason>.*)', re.S)
_RANGE = re.compile(r'Parameter \S+ out of range Min: (?P<low>\S+), Max: (?P<high>\S+), '
                    r'value: \S+')


def start_error_text(error: Exception) -> str:
    """One line for a start-up refusal. rclpy's own words for a value out of its declared
    range ('Invalid parameter value (1.5) for parameter. Reason: Parameter eta out of range
    Min: 0.0, Max: 1.0, value: 1.5: eta') become 'eta = 1.5 refused: out of range 0.0 to
    1.0'."""
    import rclpy.exceptions
    if isinstance(error, rclpy.exceptions.InvalidParameterValueException):
        found = _INVALID_VALUE.match(str(error))
        if found:                            # '... Reason: REASON: NAME'
            reason, _, name = found['reason'].rpartition(': ')
            in_range = _RANGE.fullmatch(reason.strip())
            if in_range:
                reason = f"out of range {in_range['low']} to {in_range['high']}"
            return f"{name} = {found['value']} refused: {reason}"
    return ' '.join(str(error).split())


def help_requested(argv) -> bool:
    """-h or --help among the arguments before --ros-args."""
    args = list(sys.argv[1:] if argv is None else argv[1:])
    if '--ros-args' in args:
        args = args[:args.index('--ros-args')]
    return bool({'-h', '--help'} & set(args))


def help_text(prog: str, summary: str, *parameter_tables) -> str:
    """What an executable prints for --help: its usage, what it is, and every parameter it
    declares (name, default, range, description) from its ParameterSpec tables; a string
    among the tables is a heading (the node the next tables belong to)."""
    lines = [f'usage: {prog} [-h] [--ros-args [--params-file FILE] [-p NAME:=VALUE] ...]', '',
             summary.strip(), '', 'parameters (ros__parameters of its node in a params file; '
             'see docs/nodes.md):']
    for table in parameter_tables:
        if isinstance(table, str):
            lines += ['', table]
            continue
        for name, spec in table.items():
            bounds = '' if spec.bounds is None else f', {spec.bounds[0]:g} to {spec.bounds[1]:g}'
            fixed = ', read-only' if spec.read_only else ''
            lines.append(f'  {name} (default {spec.default!r}{bounds}{fixed}): '
                         f'{spec.description}')
    return '\n'.join(lines)


def init_or_refuse(name: str, argv, context) -> None:
    """rclpy.init on `context`; a params file that is missing or not valid YAML is one line
    on stderr and SystemExit(2) instead of rcl's traceback."""
    import rclpy
    from rclpy._rclpy_pybind11 import RCLError      # what rcl's argument parsing raises
    args = sys.argv if argv is None else argv
    for k, arg in enumerate(args[:-1]):
        if arg == '--params-file' and not os.path.isfile(args[k + 1]):
            print(f'{name}: cannot start: params file {args[k + 1]!r} not found',
                  file=sys.stderr, flush=True)
            raise SystemExit(2)
    try:
        rclpy.init(args=args, context=context,
                   signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    except RCLError as error:
        # rcl's text names its own source files: keep what it says, not where.
        reason = re.sub(r', at [^,]*:\d+', '', str(error)).replace(
            'failed to initialize rcl: ', '')
        print(f'{name}: cannot start: {reason}', file=sys.stderr, flush=True)
        raise SystemExit(2) from None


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


def node_main(name: str, build, serve, errors=(), argv=None, help=None) -> int:
    """Run one executable: build(context) -> a node or a list of nodes (or raises one of
    `errors`, reported as 'NAME: cannot start: ...', exit 2); serve(nodes, stop) runs them
    until stop is true or they are done and returns an exit code (None: 0); each node's
    destroy_node() and the context's shutdown follow in every case. help() gives the text
    printed for -h / --help (help_text; built only then), and nothing starts."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import ExternalShutdownException

    if help is not None and help_requested(argv):
        print(help())
        return 0
    context = Context()
    try:
        init_or_refuse(name, argv, context)
    except SystemExit as refused:
        return int(refused.code)
    stop = StopSignals()
    nodes = []
    try:
        try:
            built = build(context)
        except errors as error:
            print(f'{name}: cannot start: {start_error_text(error)}', file=sys.stderr,
                  flush=True)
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
