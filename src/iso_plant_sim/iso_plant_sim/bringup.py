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

from iso_controller.controller_node import START_ERRORS as CONTROLLER_START_ERRORS
from iso_controller.controller_node import PARAMETER_TABLES, ControllerNode
from iso_controller.node_main import help_text, node_main

from .sim_node import SIM_PARAMETERS, START_ERRORS, PlantSimNode, serve_until_stopped


def main(args=None) -> int:
    def build(context):
        sim = PlantSimNode(context=context)
        try:
            return [sim, ControllerNode(context=context)]
        except CONTROLLER_START_ERRORS:
            sim.destroy_node()
            raise

    return node_main('iso_sim_bringup', build, serve_until_stopped,
                     START_ERRORS + CONTROLLER_START_ERRORS, args,
                     help=lambda: help_text('iso_sim_bringup', __doc__.split('\n\n')[0],
                                           SIM_PARAMETERS, *PARAMETER_TABLES))


if __name__ == '__main__':
    sys.exit(main())
