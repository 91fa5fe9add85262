"""iso_sim_bringup: simulator and controller composed in one process, one executor.

The same two nodes as `iso_plant_sim` and `iso_controller_node`, on the same topics (a
recorder or any tool sees no difference), but the per-sample round trip stays inside one
process: measured here about 3x the lockstep rate of two processes with every standard
topic published (docs/performance.md). This is the suite's answer to the machine's limit,
in the spirit of ROS 2 composition. Parameters go to each node by its name in a
--params-file (iso_plant_sim:, iso_controller:).

Exits when the simulation is done (duration_s) or on SIGINT/SIGTERM.
"""

from __future__ import annotations

import sys

import rclpy
from iso_controller.controller_node import make_controller_node

from .sim_node import make_sim_node, serve


def main(args=None) -> int:
    from rclpy.experimental import EventsExecutor
    rclpy.init(args=args)
    sim = make_sim_node()
    controller = make_controller_node() if sim is not None else None
    if controller is None:
        if sim is not None:
            sim.destroy_node()
        rclpy.try_shutdown()
        return 2
    executor = EventsExecutor(context=sim.context)
    executor.add_node(sim)
    executor.add_node(controller)
    try:
        serve(sim, executor)
    finally:
        executor.shutdown()
        controller.destroy_node()
        sim.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
