"""Benchmarks of the core (no ROS): controller step cost, offline simulator speed, iso_model.

    python bench/bench_core.py [--repeats 7]

Prints medians over repeats (this machine is shared and noisy; compare ratios, not single
runs). Targets (issue 2): controller step <= 20 us; offline simulator >= 50x real time at
10 kHz.
"""

import argparse
import math
import shutil
import statistics
import subprocess
import sys
import time

import numpy as np

from iso_controller.core.control_law import ControlLaw
from iso_controller.core.controller import DiscreteController
from iso_controller.core.design import isotropic_gains
from iso_controller.core.mechanism import mechanism_model
from iso_controller.core.plant import DiscretePlant
from iso_controller.core.rig import default_rig
from iso_controller.core.simulate import simulate


def controller_step_us(law, samples=20_000):
    controller = DiscreteController(law)
    forces = np.random.default_rng(0).standard_normal((samples, 6))
    step = controller.step
    start = time.perf_counter()
    for row in forces:
        step(row)
    return (time.perf_counter() - start) / samples * 1e6


def simulator_speed(model, law, seconds, lifted, fs=10_000.0):
    base = 0.1 * np.random.default_rng(1).standard_normal((int(seconds * fs), 6))
    start = time.perf_counter()
    simulate(DiscretePlant(model, fs), DiscreteController(law), base, lifted=lifted)
    return seconds / (time.perf_counter() - start)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument('--repeats', type=int, default=7)
    args = parser.parse_args()
    model = mechanism_model(default_rig())
    gains = isotropic_gains(model.omega, model.c_over_k, 0.5, 2 * math.pi * 5.0, 1.0)
    law = ControlLaw.isotropic(model, gains).discretize(10_000.0)
    print(f'controller law: {law.states} states, 10 kHz')

    steps = [controller_step_us(law) for _ in range(args.repeats)]
    print(f'controller step: median {statistics.median(steps):.2f} us '
          f'(min {min(steps):.2f}, max {max(steps):.2f}; target <= 20 us)')

    lifted = [simulator_speed(model, law, 10.0, True) for _ in range(args.repeats)]
    stepwise = [simulator_speed(model, law, 1.0, False) for _ in range(max(3, args.repeats // 2))]
    print(f'offline simulator, 10 kHz, lifted (linear loop): median '
          f'{statistics.median(lifted):.1f}x real time (target >= 50x)')
    print(f'offline simulator, 10 kHz, sample by sample (force limits): median '
          f'{statistics.median(stepwise):.1f}x real time; lifted/stepwise = '
          f'{statistics.median(lifted) / statistics.median(stepwise):.1f}')

    exe = shutil.which('iso_model')
    if exe is None:
        print('iso_model: not on PATH (source env.sh); skipped')
        return 0
    walls = []
    for _ in range(args.repeats):
        start = time.perf_counter()
        subprocess.run([exe, '--eta', '0.5', '--corner-hz', '5', '--zeta', '1', '--json'],
                       check=True, capture_output=True)
        walls.append(time.perf_counter() - start)
    print(f'iso_model --json wall time: median {statistics.median(walls) * 1e3:.0f} ms '
          f'(process start, imports, model, gains)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
