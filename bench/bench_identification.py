"""Benchmark of the leg-space modal identification (no ROS): a 20 s session at 10 kHz.

    python bench/bench_identification.py [--repeats 3] [--duration 20] [--noise 0.05]

Records one open-loop injection on the default rig with the core simulator (the stepper the
simulators use; its time is printed but not counted), then times identify_leg_modes plus
estimate_payload on it and prints the median over repeats, with the accuracy of the result.
This machine is shared and noisy: compare medians, not single runs.
"""

import argparse
import statistics
import time

import numpy as np

from iso_controller.core.mechanism import mechanism_model
from iso_controller.core.modal_identification import (identification_excitation,
                                                      identify_leg_modes)
from iso_controller.core.payload_estimate import estimate_payload
from iso_controller.core.rig import default_rig
from iso_controller.core.simulated_rig import ArrayExcitation, SensorErrors, SimulatedRig

RATE = 10_000.0


def record(model, duration_s, noise_n):
    force = identification_excitation(RATE, duration_s, 50.0, seed=1)
    count = force.shape[0]
    rig = SimulatedRig(model.rig, RATE, ArrayExcitation(np.zeros((count, 6)), RATE),
                       sensor_errors=SensorErrors(force_noise_std_n=noise_n, seed=8))
    applied, sensed = np.empty((count, 6)), np.empty((count, 6))
    for n in range(count):
        reading = rig.reading()
        applied[n], sensed[n] = reading.applied_force, reading.leg_force
        rig.apply(force[n])
    return applied, sensed


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--repeats', type=int, default=3)
    parser.add_argument('--duration', type=float, default=20.0)
    parser.add_argument('--noise', type=float, default=0.05, help='force noise std, N')
    args = parser.parse_args()
    model = mechanism_model(default_rig())
    start = time.perf_counter()
    applied, sensed = record(model, args.duration, args.noise)
    print(f'recorded {args.duration:g} s at {RATE:g} Hz ({applied.shape[0]} samples, force '
          f'noise {args.noise:g} N) in {time.perf_counter() - start:.1f} s')
    times = []
    for _ in range(args.repeats):
        start = time.perf_counter()
        identified = identify_leg_modes(applied, sensed, RATE, model)
        payload = estimate_payload(identified.psi, model.rig, identified.psi_segments)
        times.append(time.perf_counter() - start)
    error = np.abs(identified.natural_frequencies_hz / model.natural_frequencies_hz - 1).max()
    print(f'identification + payload: median {statistics.median(times):.2f} s over '
          f'{args.repeats} (min {min(times):.2f}, max {max(times):.2f})')
    print(f'  max frequency error {error:.1e}, mass error '
          f'{payload.mass / model.rig.mass - 1:+.1e} (std {payload.mass_std / model.rig.mass:.1e})'
          f', centre of mass error '
          f'{np.linalg.norm(payload.center_of_mass - model.rig.center_of_mass) * 1e3:.3f} mm')


if __name__ == '__main__':
    main()
