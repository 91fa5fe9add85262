"""iso_sim_rig: the simulated rig and the controller in one process, on the loop iso_rig
runs (iso_controller.core.loop), so realtime simulation and the rig share one code path.

    loop thread   SimLoopIO (the exact sampled plant; lockstep, or free-running on the
                  wall clock with a target's watchdog) -> Supervisor -> DiscreteController
                  -> SimLoopIO, per sample, no rclpy on the way
    ROS thread    node iso_plant_sim: the simulator's parameters (excitation, noise, force
                  limit, cut legs) and ~/set_true_payload, applied at a sample boundary;
                  node iso_controller: the controller's whole interface, and the loop's
                  records published off the loop (every sample on the batch topics)

Parameters: the same file as the two-process simulator (sections iso_plant_sim and
iso_controller); the loop's options are iso_plant_sim parameters `loop.*`. With
duration_s set, the process exits when the simulated time has run, writing
loop.summary_file if set.
"""

from __future__ import annotations

import sys
import time

from .recorder_gate import recorder_gate, wait_for_progress, wait_until_recorded

__all__ = ['main']


def _wait_for_recorders(controller, executor, wanted: int, gate=None) -> None:
    """Hold sample 0 until sensor_frame_batch has `wanted` subscribers, then let matching
    settle (the count runs ahead of the match), so a recorder misses nothing; with a gate,
    also until they report their progress."""
    if not wanted:
        return
    publisher = controller.loop_publisher.frame_batch_pub
    while publisher.get_subscription_count() < wanted:
        executor.spin_once(timeout_sec=0.05)
    settle = time.monotonic() + 1.0
    while time.monotonic() < settle:
        executor.spin_once(timeout_sec=0.05)
    wait_for_progress(gate, executor, controller, publisher.topic_name)


def main(argv=None) -> int:
    import rclpy

    from iso_controller.controller_node import ControllerNode
    from iso_controller.core.excitation import ExcitationError
    from iso_controller.core.loop import LoopRuntime
    from iso_controller.core.rig import RigError
    from iso_interfaces.msg import RigInfo
    from iso_controller.core.settings import SettingsError
    from iso_controller.loop_host import (LoopProcess, declare_loop_parameters,
                                          realtime_options, write_summary)

    from .sim_io import SimLoopIO
    from .sim_node import PlantSimNode

    sim = controller = None
    with LoopProcess('iso_sim_rig', argv, help=_help) as process:
        try:
            try:
                sim = PlantSimNode(in_process=True, context=process.context)
                declare_loop_parameters(sim)
                options = realtime_options(sim)
                io = SimLoopIO(sim.rig, sim.clock_mode,
                               watchdog_samples=sim.get_parameter(
                                   'command_watchdog_samples').value,
                               max_samples=sim.max_samples)
                io.dropped_legs = sim.dropped_legs
                sim.sim_io = io
                # The simulator's rate is the controller's default. No rig name: the
                # simulated rig may differ from the controller's belief on purpose (that is
                # how a payload change untold is simulated).
                controller = ControllerNode(
                    context=process.context,
                    runtime_factory=lambda law, supervisor: LoopRuntime(io, law, supervisor),
                    announced_rig=RigInfo(source='iso_plant_sim', rig_name='',
                                          sample_rate_hz=io.sample_rate_hz))
            except (SettingsError, RigError, ExcitationError, ValueError,
                    rclpy.exceptions.InvalidParameterValueException,
                    rclpy.exceptions.InvalidParameterTypeException) as error:
                return process.refuse(error)
            runtime = controller.runtime
            sim.submit = lambda change: runtime.submit(lambda rt: change())
            process.add_nodes([controller, sim])
            io.gate = recorder_gate(sim, controller.loop_publisher.frame_batch_pub.topic_name)
            if io.gate is not None:     # the lead must fit in the batch topics' history
                controller.loop_publisher.carry_lead(io.gate.lead_samples)
            _wait_for_recorders(controller, process.executor,
                                sim.get_parameter('wait_for_subscribers').value, io.gate)
            code = process.serve(runtime, options, done=lambda: io.done)
            controller.loop_publisher.min_batch = 1     # the loop has ended: the rest goes out
            controller.publish_loop_records()
            if io.done:
                sim.get_logger().info(
                    f'done: {sim.rig.index} samples ({sim.rig.index / sim.sample_rate_hz:g} '
                    f's), {runtime.counters.missed} missed, {io.watchdog_trips} watchdog trips')
                end = time.monotonic() + 0.3           # let the last batches leave
                while time.monotonic() < end:
                    process.executor.spin_once(timeout_sec=0.05)
                wait_until_recorded(io.gate, sim.rig.index - 1, process.executor, sim)
            write_summary(sim, runtime, clock=sim.clock_mode, simulated_samples=sim.rig.index,
                          watchdog_trips=io.watchdog_trips,
                          recorder_backpressure=bool(io.gate and io.gate.active),
                          recorder_waits=io.gate.refusals if io.gate else 0,
                          saturated_samples=sim.rig.saturated_samples)
            return code
        finally:
            process.stop_loop()
            for node in (controller, sim):
                if node is not None:
                    node.destroy_node()


def _help() -> str:
    from iso_controller.controller_node import IN_PROCESS_TABLES
    from iso_controller.loop_host import LOOP_PARAMETERS
    from iso_controller.node_main import help_text

    from .sim_node import SIM_PARAMETERS
    return help_text('iso_sim_rig', __doc__.split('\n\n')[0], 'node iso_plant_sim:', SIM_PARAMETERS,
                     LOOP_PARAMETERS, 'node iso_controller:', *IN_PROCESS_TABLES)


if __name__ == '__main__':
    sys.exit(main())
