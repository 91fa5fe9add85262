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
    from iso_controller.core.rig import RigError
    from iso_controller.core.settings import SettingsError
    from iso_interfaces.msg import RigInfo
    from iso_controller.loop_host import (LoopProcess, declare_loop_parameters,
                                          realtime_options, write_summary)

    from .backends import BackendError
    from .bridge_node import BridgeNode
    from .calibration import CalibrationError
    from .loop_io import BridgeLoopIO

    bridge = controller = None
    with LoopProcess('iso_rig', argv, help=_help) as process:
        try:
            try:
                bridge = BridgeNode(process.context, in_process=True)
                declare_loop_parameters(bridge)
                options = realtime_options(bridge)
                busy_poll = float(bridge.get_parameter('loop.busy_poll_s').value)
                if not 0 <= busy_poll <= 1.0:
                    raise ValueError(f'loop.busy_poll_s must be in [0, 1] s, got {busy_poll}')
                if hasattr(bridge.backend, 'busy_poll_s'):
                    bridge.backend.busy_poll_s = busy_poll
                    # spin only around the next frame's due time, sleep otherwise
                    bridge.backend.period_s = 1.0 / float(bridge.params['sample_rate_hz'])
                if hasattr(bridge.backend, 'max_batch'):
                    # the loop drains every frame waiting and answers the newest: a backlog
                    # is never worked off a batch per wake-up
                    bridge.backend.max_batch = 1 << 16
                io = BridgeLoopIO(bridge.engine, bridge.backend, bridge.sender)
                # The rig's name is the bridge's to state: the law's rig must agree with it
                # at start and on every live rig_file change (rig_info.rig_disagreement).
                controller = ControllerNode(
                    context=process.context,
                    runtime_factory=lambda law, supervisor: LoopRuntime(io, law, supervisor),
                    announced_rig=RigInfo(source='iso_daq_bridge',
                                          rig_name=bridge.params['rig_name'],
                                          sample_rate_hz=io.sample_rate_hz))
            except (BackendError, CalibrationError, SettingsError, RigError, ValueError,
                    rclpy.exceptions.InvalidParameterValueException,
                    rclpy.exceptions.InvalidParameterTypeException) as error:
                return process.refuse(error)
            runtime, engine = controller.runtime, bridge.engine
            period = 1.0 / max(float(bridge.params['status_rate_hz']), 0.1)
            next_report = [time.monotonic() + period]

            def report():            # bridge/status at its rate, and at once on a trip
                now = time.monotonic()
                if now >= next_report[0] or engine.watchdog.tripped != bridge.last_state:
                    bridge.last_state = engine.watchdog.tripped
                    next_report[0] = now + period
                    bridge.report()

            code = process.serve(runtime, options, [controller, bridge], tick=report)
            controller.publish_loop_records()
            status = engine.status()
            write_summary(bridge, runtime, watchdog_trips=status['watchdog_trips'],
                          bridge={k: v for k, v in status.items()
                                  if isinstance(v, (int, float, str, bool))},
                          frames_sent=bridge.sender.sent)
            return code
        finally:
            process.stop_loop()
            if bridge is not None:
                bridge.destroy_node()       # outputs to zero (SAFE) if there is a target
            if controller is not None:
                controller.destroy_node()


def _help() -> str:
    from iso_controller.controller_node import IN_PROCESS_TABLES
    from iso_controller.loop_host import LOOP_PARAMETERS
    from iso_controller.node_main import help_text

    from .bridge_node import PARAMETERS
    return help_text('iso_rig', __doc__.split('\n\n')[0], 'node iso_daq_bridge:', PARAMETERS,
                     LOOP_PARAMETERS, 'node iso_controller:', *IN_PROCESS_TABLES)


if __name__ == '__main__':
    sys.exit(main())
