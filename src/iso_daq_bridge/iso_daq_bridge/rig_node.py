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

import sys
import time

__all__ = ['main']

def main(argv=None) -> int:
    import rclpy

    from iso_controller.controller_node import ControllerNode
    from iso_controller.core.loop import LoopRuntime
    from iso_controller.core.loop_process import LoopStartError, RemoteLoop
    from iso_controller.core.rig import RigError
    from iso_controller.core.settings import SettingsError
    from iso_interfaces.msg import RigInfo
    from iso_controller.loop_host import LoopProcess, write_summary

    from .backends import BackendError
    from .calibration import CalibrationError

    bridge = controller = None
    with LoopProcess('iso_rig', argv, help=_help) as process:
        try:
            try:
                bridge, runtime_factory, rate = _bridge_and_loop(process, LoopRuntime)
                # The rig's name is the bridge's to state: the law's rig must agree with it
                # at start and on every live rig_file change (rig_info.rig_disagreement).
                controller = ControllerNode(
                    context=process.context, runtime_factory=runtime_factory,
                    announced_rig=RigInfo(source='iso_daq_bridge',
                                          rig_name=bridge.params['rig_name'],
                                          sample_rate_hz=rate))
                if isinstance(controller.runtime, RemoteLoop):
                    # started here, so that an IO it cannot make is a refusal at start
                    controller.runtime.start(bridge.loop_options)
                    bridge.get_logger().info(
                        f'the loop runs in process {controller.runtime.pid} (loop.process)')
                bridge.announce_ready()     # (the thread's loop starts in serve, at once)
            except (BackendError, CalibrationError, SettingsError, RigError, ValueError,
                    LoopStartError,
                    rclpy.exceptions.InvalidParameterValueException,
                    rclpy.exceptions.InvalidParameterTypeException) as error:
                return process.refuse(error)
            runtime = controller.runtime
            remote = isinstance(runtime, RemoteLoop)
            if remote:           # bridge/status and its diagnostics from the loop process
                bridge.status_source = lambda: runtime.io_status
            period = 1.0 / max(float(bridge.params['status_rate_hz']), 0.1)
            next_report = [time.monotonic() + period]

            def report():            # bridge/status at its rate, and at once on a trip
                now = time.monotonic()
                tripped = bool(runtime.io_status.get('watchdog_active')) if remote \
                    else bridge.engine.watchdog.tripped
                if now >= next_report[0] or tripped != bridge.last_state:
                    bridge.last_state = tripped
                    next_report[0] = now + period
                    bridge.report()

            code = process.serve(runtime, bridge.loop_options, [controller, bridge],
                                 tick=report)
            controller.publish_loop_records()
            if remote and runtime.error:    # the loop process died: say so on /diagnostics
                controller.publish_status()   # (ERROR) before this process ends too
                process.spin_for(0.5)
            status = runtime.summary if remote else runtime.io.status()
            write_summary(bridge, runtime, watchdog_trips=status.get('watchdog_trips', 0),
                          bridge={k: v for k, v in status.items()
                                  if isinstance(v, (int, float, str, bool))},
                          frames_sent=status.get('frames_sent', 0))
            return code
        finally:
            process.stop_loop()
            if bridge is not None:
                bridge.destroy_node()       # outputs to zero (SAFE) if there is a target
            if controller is not None:
                controller.destroy_node()


def _bridge_and_loop(process, runtime_class):
    """The bridge node and how the loop is made: (bridge, runtime_factory(law, supervisor),
    sample rate). loop.process: the loop runs in a process of its own, which makes its own
    IO from the bridge's parts (core/loop_process.py); else in a thread of this one."""
    from iso_controller.core.loop_process import IORecipe, RemoteLoop
    from iso_controller.loop_host import realtime_options

    from .bridge_node import BridgeNode
    from .loop_io import BridgeLoopIO, configure_loop_backend

    bridge = BridgeNode(process.context, in_process=True)
    in_own_process = bridge.loop_process
    bridge.loop_options = realtime_options(bridge)
    busy_poll = float(bridge.get_parameter('loop.busy_poll_s').value)
    if not 0 <= busy_poll <= 1.0:
        raise ValueError(f'loop.busy_poll_s must be in [0, 1] s, got {busy_poll}')
    rate = float(bridge.params['sample_rate_hz'])
    if in_own_process:
        recipe = IORecipe('iso_daq_bridge.loop_io:bridge_loop_io', {
            'calibration': bridge.calibration, 'config': bridge.engine.config,
            'backend': bridge.backend, 'busy_poll_s': busy_poll,
            'open_backend': not bridge.backend_open})
        fds = (bridge.backend.fileno(),) if bridge.backend_open else ()
        return bridge, (lambda law, supervisor: RemoteLoop(
            recipe, law, supervisor, rate, inherit_fds=fds)), rate
    configure_loop_backend(bridge.backend, rate, busy_poll)
    io = BridgeLoopIO(bridge.engine, bridge.backend, bridge.sender)
    return bridge, (lambda law, supervisor: runtime_class(io, law, supervisor)), rate


def _help() -> str:
    from iso_controller.controller_node import IN_PROCESS_TABLES
    from iso_controller.loop_host import LOOP_PARAMETERS, LOOP_PROCESS_PARAMETERS
    from iso_controller.node_main import help_text

    from .bridge_node import PARAMETERS
    return help_text('iso_rig', __doc__.split('\n\n')[0], 'node iso_daq_bridge:', PARAMETERS,
                     LOOP_PROCESS_PARAMETERS, LOOP_PARAMETERS, 'node iso_controller:',
                     *IN_PROCESS_TABLES)


if __name__ == '__main__':
    sys.exit(main())
