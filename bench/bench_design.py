"""Benchmark of the design: the time to build one law from settings (core.settings.build_law),
as the controller node does on every live parameter change and payload update.

    python bench/bench_design.py [--repeats 15]

Prints the median over repeats of each case (this machine is shared and noisy; compare
ratios, not single runs). Target (issue 12): <= 50 ms per law for the discrete design. A
refused discrete design also searches the lowest corner that passes (up to ten more
designs); that case is printed too, and so are the stability gate alone (part of every
build_law) and a refusal by the gate with its search for the nearest value that passes.
Also the per-sample cost of the controller that runs
each law (the discrete law has 48 states against the continuous law's 24, more with an
accelerometer-aided predictor, whose input is r, the base acceleration and the sent
command).
"""

import argparse
import statistics
import time

import numpy as np

from iso_controller.core.mechanism import mechanism_model
from iso_controller.core.plant import DiscretePlant
from iso_controller.core.rig import default_rig
from iso_controller.core.settings import (ControllerSettings, SettingsError, build_controller,
                                          build_law, controller_for, nearest_stable_setting)
from iso_controller.core.stability import loop_stability
from iso_controller.core.simulated_rig import ArrayExcitation, SimulatedRig


def median_ms(build, repeats: int) -> str:
    """'wall / cpu' medians, ms: the CPU time of this process is what a busy machine's
    other work does not add to."""
    build()                                  # first call: imports and caches out of the way
    wall, cpu = [], []
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        build()
        wall.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    return f'{1e3 * statistics.median(wall):8.1f} {1e3 * statistics.median(cpu):8.1f}'


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--repeats', type=int, default=15)
    args = parser.parse_args()
    rig = default_rig()
    model = mechanism_model(rig)
    heavier = rig.with_payload(rig.mass * 1.2, rig.center_of_mass, np.asarray(rig.inertia) * 1.2)
    cases = [
        ('continuous, 10 kHz', ControllerSettings()),
        ('discrete, 10 kHz, 1 extra sample', ControllerSettings(design='discrete',
                                                                loop_delay_samples=1)),
        ('discrete, 2 kHz, 1 extra sample', ControllerSettings(
            design='discrete', sample_rate_hz=2000.0, loop_delay_samples=1)),
        ('discrete, 1 kHz, no extra sample', ControllerSettings(
            design='discrete', sample_rate_hz=1000.0, lowpass_hz=300.0)),
        ('discrete, 1 kHz, 1 extra (base-accel predictor)', ControllerSettings(
            design='discrete', sample_rate_hz=1000.0, lowpass_hz=300.0, loop_delay_samples=1)),
        ('discrete, 2 kHz, 2 extra (base-accel predictor)', ControllerSettings(
            design='discrete', sample_rate_hz=2000.0, loop_delay_samples=2)),
    ]
    # From the leg forces alone (the node's legs input): the predictor on r.
    alone = ('discrete, 2 kHz, 2 extra, 11.2 Hz, legs input', ControllerSettings(
        design='discrete', sample_rate_hz=2000.0, loop_delay_samples=2,
        corner_frequency_hz=11.22))
    print(f'median of {args.repeats} (ms per law, build_law on the default rig): wall, cpu')
    for label, settings in cases:
        print(f'  {label:<48} {median_ms(lambda s=settings: build_law(model, s), args.repeats)}')
    print(f'  {alone[0]:<48} '
          f'{median_ms(lambda: build_law(model, alone[1], base_accel=False), args.repeats)}')
    settings = cases[2][1]
    payload_ms = median_ms(lambda: build_law(mechanism_model(heavier), settings), args.repeats)
    print(f"  {'payload update (model + law), 2 kHz':<48} {payload_ms}")
    refused = ControllerSettings(design='discrete', sample_rate_hz=1000.0, lowpass_hz=300.0,
                                 loop_delay_samples=1)

    def refuse():
        try:
            build_law(model, refused, base_accel=False)
        except SettingsError:
            return
        raise AssertionError('expected a refusal')
    print(f"  {'refused (1 kHz, 1 sample, legs input) + search':<48} "
          f'{median_ms(refuse, max(3, args.repeats // 5))}')
    # The stability gate (core/stability.py) is part of every build_law above; alone:
    for label, settings in (('gate alone: continuous, 10 kHz', cases[0][1]),
                            ('gate alone: discrete, 1 kHz, 1 extra', cases[4][1])):
        controller = controller_for(build_law(model, settings), settings)
        print(f"  {label:<48} "
              f'{median_ms(lambda c=controller: loop_stability(model, c), args.repeats)}')
    wanted = ControllerSettings(damping_ratio=0.001)

    def unstable_with_nearest():
        try:
            build_law(model, wanted)
        except SettingsError:
            nearest_stable_setting(model, ControllerSettings(), wanted)
            return
        raise AssertionError('expected a refusal')
    print(f"  {'refused damping_ratio 0.001 + nearest value':<48} "
          f'{median_ms(unstable_with_nearest, max(3, args.repeats // 5))}')
    print('controller step (us per sample in a simulated loop, median of 5 runs of 20000 '
          'samples)')
    for label, settings in cases[:2] + cases[4:5]:
        print(f'  {label:<48} '
              f'{step_us(build_controller(model, settings), model, settings):8.2f}')


def step_us(controller, model, settings, samples: int = 20_000) -> float:
    """Median over 5 runs of the time of controller.step alone, us, in a closed loop with
    the simulated rig under random base motion (the rig's time is not counted): without a
    plant a law's own output would come back as r and as its sent command, and a law with
    a predictor would run away with itself."""
    fs, delay = float(settings.sample_rate_hz), int(settings.loop_delay_samples)
    base = 0.1 * np.random.default_rng(0).standard_normal((samples, 6))
    runs = []
    for _ in range(5):
        controller.reset()
        rig = SimulatedRig.of_plant(DiscretePlant(model, fs), ArrayExcitation(base, fs),
                                    extra_delay_samples=delay)
        step, clock, spent = controller.step, time.perf_counter, 0.0
        for _ in range(samples):
            reading = rig.reading()
            start = clock()
            command = step(reading.leg_force, None, reading.base_accel)
            spent += clock() - start
            rig.apply(command)
        runs.append(spent / samples * 1e6)
    return statistics.median(runs)


if __name__ == '__main__':
    main()
