"""What one iso_monitor report costs: the per-mode estimate of a full window (H1, the eq.-27
fits, the perturbed fits for the std) and the grid, at the suite's sample rates.

    python bench/bench_monitor.py [--rates 1000 2000 10000] [--window-s 10] [--repeats 5]

Prints the median time per report and the share of one core it takes at one report a
second. The window is the offline closed loop's (core.simulate), as the monitor would hold.
"""
from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from iso_controller.core.excitation import BaseExcitation
from iso_controller.core.identify import modal_random
from iso_controller.core.mechanism import mechanism_model
from iso_controller.core.plant import DiscretePlant
from iso_controller.core.rig import default_rig
from iso_controller.core.settings import ControllerSettings, start_controller
from iso_controller.core.simulate import simulate
from iso_monitor.estimate import Design, estimate_window, grid_db


def window(model, rate_hz: float, seconds: float):
    settings = ControllerSettings(sample_rate_hz=rate_hz, design='discrete',
                                  lowpass_hz=min(600.0, 0.3 * rate_hz))
    base = BaseExcitation(modal_random(model, start_hz=1.0), rate_hz).samples(
        0, int(seconds * rate_hz))
    payload = simulate(DiscretePlant(model, rate_hz), start_controller(model, settings),
                       base).payload_accel
    return base, payload, Design.of(model, settings)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--rates', type=float, nargs='+', default=[1000.0, 2000.0, 10000.0])
    parser.add_argument('--window-s', type=float, default=10.0)
    parser.add_argument('--repeats', type=int, default=5)
    args = parser.parse_args(argv)
    model = mechanism_model(default_rig())
    grid = np.geomspace(1.0, 200.0, 60)
    print(f'{"rate Hz":>8} {"samples":>8} {"averages":>8} {"report ms":>10} {"core share":>10}')
    for rate in args.rates:
        base, payload, design = window(model, rate, args.window_s)
        times = []
        for _ in range(args.repeats):
            start = time.perf_counter()
            estimate = estimate_window(base, payload, design, band_hz=(2.0, 20.0))
            grid_db(estimate, grid)
            times.append(time.perf_counter() - start)
        median = statistics.median(times)
        print(f'{rate:>8g} {base.shape[0]:>8} {estimate.averages:>8} {1e3 * median:>10.1f} '
              f'{median:>10.3f}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
