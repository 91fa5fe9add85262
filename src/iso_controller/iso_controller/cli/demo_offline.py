"""iso_demo_offline: the paper's design against the decentralized baseline, no ROS.

On the default rig (or --rig), computes the exact frequency response of the sampled loop
for: the isotropic design at 10 kHz with and without delay compensation, at 1 kHz, and the
decentralized g_I baseline; prints per mode the identified eta, corner frequency and damping
ratio and |T| at 1/5/10/50 Hz against eq. 27; writes the six modal transmissibilities as a
PNG (like the paper's Figs. 3 and 5) and the numbers as JSON into --out.

With --design (continuous or discrete), --sample-rate-hz and --loop-delay-samples it runs one
case instead: that design on the sampled loop with that delay, per mode the identified eta,
corner and damping (1 to 20 Hz) and |T / T_continuous - 1| at 10 Hz, their spread across
modes, and whether the design is refused (docs/control_law.md, the discrete design); --json
prints it as one JSON object.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from pathlib import Path

import numpy as np

from ..core.control_law import ControlLaw, FilterSpec, filter_response
from ..core.controller import DiscreteController
from ..core.design import (DesignError, decentralized_gains, isotropic_gains,
                           transmissibility_isotropic)
from ..core.discrete_design import (IDENTIFICATION_BAND_HZ, DesignRefused, default_filters,
                                    design_discrete)
from ..core.frequency import continuous_transmissibility, sampled_transmissibility
from ..core.identify import identify_mode, isotropy_spread
from ..core.mechanism import mechanism_model
from ..core.plant import DiscretePlant
from ..core.rig import RigError, default_rig_path, load_rig

TABLE_FREQUENCIES_HZ = (1.0, 5.0, 10.0, 50.0)


@dataclasses.dataclass
class Case:
    label: str
    law: ControlLaw
    sample_rate_hz: float | None       # None: continuous time
    compensate: bool = True


def analyse(model, case: Case, frequencies_hz: np.ndarray) -> dict:
    """Modal transmissibility and per-mode identification for one case."""
    if case.sample_rate_hz is None:
        t = continuous_transmissibility(model, case.law, frequencies_hz)
    else:
        controller = DiscreteController(case.law.discretize(case.sample_rate_hz),
                                        delay_compensation=case.compensate)
        t = sampled_transmissibility(DiscretePlant(model, case.sample_rate_hz), controller,
                                     frequencies_hz)
    modal = np.einsum('kii->ki', t)
    loop_filter = filter_response(case.law.filters, 2j * math.pi * frequencies_hz)
    modes = []
    for i in range(6):
        ident = identify_mode(frequencies_hz, modal[:, i], model.omega[i], model.c_over_k,
                              loop_filter)
        at = {f'{f:g}': float(abs(np.interp(f, frequencies_hz, modal[:, i].real)
                                  + 1j * np.interp(f, frequencies_hz, modal[:, i].imag)))
              for f in TABLE_FREQUENCIES_HZ}
        modes.append({'natural_frequency_hz': float(model.natural_frequencies_hz[i]),
                      'eta': ident.eta, 'corner_hz': ident.corner_hz,
                      'damping_ratio': ident.damping_ratio, 'fit_residual': ident.residual,
                      'abs_T': at})
    return {'label': case.label, 'magnitude': np.abs(modal), 'modes': modes}


def print_table(result: dict, eq27_at: dict) -> None:
    print(f"\n{result['label']}")
    header = (f"{'mode':>4} {'f_n Hz':>8} {'eta':>7} {'f_c Hz':>8} {'zeta':>7}  "
              + ' '.join(f"{'|T| ' + k + ' Hz':>11}" for k in eq27_at))
    print(header)
    def cell(value, width, digits):
        # NaN: the mode's response has no second-order shape for eqs. 23-25 to describe.
        return f'{"n/a":>{width}}' if not math.isfinite(value) else f'{value:>{width}.{digits}f}'

    for i, mode in enumerate(result['modes']):
        print(f"{i + 1:>4} {mode['natural_frequency_hz']:>8.2f} {cell(mode['eta'], 7, 3)} "
              f"{cell(mode['corner_hz'], 8, 3)} {cell(mode['damping_ratio'], 7, 3)}  "
              + ' '.join(f"{mode['abs_T'][k]:>11.4g}" for k in eq27_at))
    corners = np.array([m['corner_hz'] for m in result['modes']])
    spread = (f'{100 * np.ptp(corners) / np.mean(corners):.1f} %' if np.all(np.isfinite(corners))
              else 'n/a (not second-order)')
    print(f"{'':>4} {'eq. 27':>8} {'':>7} {'':>8} {'':>7}  "
          + ' '.join(f'{v:>11.4g}' for v in eq27_at.values())
          + f'    corner spread across modes {spread}')


def plot(path: Path, frequencies_hz, results: list[dict], open_loop, eq27, title: str) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    colours = plt.cm.viridis(np.linspace(0.0, 0.9, 6))
    fig, axes = plt.subplots(2, 2, figsize=(12, 8.5), sharex=True, sharey=True)
    for ax, result in zip(axes.flat, results):
        for i in range(6):
            ax.loglog(frequencies_hz, open_loop[:, i], '--', color=colours[i], lw=0.8)
            ax.loglog(frequencies_hz, result['magnitude'][:, i], color=colours[i], lw=1.4,
                      label=f"mode {i + 1} ({result['modes'][i]['natural_frequency_hz']:.0f} Hz)")
        ax.loglog(frequencies_hz, eq27, 'k:', lw=1.5, label='eq. 27')
        ax.set_title(result['label'], fontsize=10)
        ax.grid(True, which='both', alpha=0.3)
        ax.set_ylim(1e-4, 30)
    for ax in axes[1]:
        ax.set_xlabel('frequency [Hz]')
    for ax in axes[:, 0]:
        ax.set_ylabel('|q_Phi / d_Phi|')
    axes[0, 0].legend(fontsize=7, loc='lower left')
    fig.suptitle(title + '   (dashed: open loop)', fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def one_design(model, design: str, eta: float, corner_hz: float, zeta: float,
               sample_rate_hz: float, loop_delay_samples: int, base_accel: bool = True) -> dict:
    """The --design report: one design on the sampled loop, measured on the whole 6-DOF loop
    against the same loop in continuous time with the same filters."""
    filters = default_filters(sample_rate_hz)
    gains = isotropic_gains(model.omega, model.c_over_k, eta, 2 * math.pi * corner_hz, zeta)
    law = ControlLaw.isotropic(model, gains, filters)
    refused, best_corner = None, None
    if design == 'discrete':
        try:
            result = design_discrete(model, law, sample_rate_hz, loop_delay_samples,
                                     corner_hz, eta, zeta, base_accel=base_accel)
        except DesignRefused as refusal:
            refused, best_corner, result = refusal.reason, refusal.best_corner_hz, \
                refusal.attempt
        controller = DiscreteController(result.discrete_law(),
                                        loop_delay_samples=loop_delay_samples,
                                        delay_compensation=False)
    else:
        controller = DiscreteController(law.discretize(sample_rate_hz),
                                        loop_delay_samples=loop_delay_samples)
    f = np.unique(np.r_[np.geomspace(*IDENTIFICATION_BAND_HZ, 40), 10.0])
    at_10 = int(np.argmin(np.abs(f - 10.0)))
    try:
        sampled = np.einsum('kii->ki', sampled_transmissibility(
            DiscretePlant(model, sample_rate_hz), controller, f,
            plant_delay_samples=loop_delay_samples))
    except ValueError as unstable:               # no steady state to measure
        sampled = None
        refused = refused or str(unstable)
    continuous = np.einsum('kii->ki', continuous_transmissibility(model, law, f))
    loop_filter = filter_response(filters, 2j * math.pi * f)
    modes = []
    for i in range(6):
        mode = {'natural_frequency_hz': float(model.natural_frequencies_hz[i]), 'eta': None,
                'corner_hz': None, 'zeta': None, 't_rel_error_10hz': None}
        if sampled is not None:
            ident = identify_mode(f, sampled[:, i], model.omega[i], model.c_over_k,
                                  loop_filter, band_hz=IDENTIFICATION_BAND_HZ)
            mode.update(eta=ident.eta, corner_hz=ident.corner_hz, zeta=ident.damping_ratio,
                        t_rel_error_10hz=float(abs(sampled[at_10, i] / continuous[at_10, i]
                                                   - 1.0)))
        modes.append({k: (v if v is None or math.isfinite(v) else None)
                      for k, v in mode.items()})
    spread = {name: (None if sampled is None else isotropy_spread([m[name] for m in modes]))
              for name in ('eta', 'corner_hz', 'zeta')}
    spread = {k: (v if v is None or math.isfinite(v) else None) for k, v in spread.items()}
    report = {'rig': model.rig.name, 'design': design, 'sample_rate_hz': sample_rate_hz,
              'loop_delay_samples': loop_delay_samples,
              'target': {'eta': eta, 'corner_hz': corner_hz, 'zeta': zeta},
              'filters': dataclasses.asdict(filters), 'modes': modes, 'spread': spread,
              'refused': refused}
    if refused is not None and design == 'discrete':
        report['best_corner_hz'] = best_corner
    return report


def print_one_design(report: dict) -> None:
    print(f"rig {report['rig']}: {report['design']} design at {report['sample_rate_hz']:g} Hz "
          f"with {report['loop_delay_samples']} extra sample(s) of loop delay; target eta "
          f"{report['target']['eta']:g}, f_c {report['target']['corner_hz']:g} Hz, zeta "
          f"{report['target']['zeta']:g}")
    print(f"{'mode':>4} {'f_n Hz':>8} {'eta':>7} {'f_c Hz':>8} {'zeta':>7} {'|T/Tc-1| 10 Hz':>15}")

    def cell(value, width, digits):
        return f'{"n/a":>{width}}' if value is None else f'{value:>{width}.{digits}f}'

    for i, m in enumerate(report['modes']):
        print(f"{i + 1:>4} {m['natural_frequency_hz']:>8.2f} {cell(m['eta'], 7, 3)} "
              f"{cell(m['corner_hz'], 8, 3)} {cell(m['zeta'], 7, 3)} "
              f"{cell(m['t_rel_error_10hz'], 15, 4)}")
    print('spread across modes: ' + ', '.join(
        f"{k} {'n/a' if v is None else f'{100 * v:.2f} %'}" for k, v in report['spread'].items()))
    if report['refused'] is not None:
        best = report.get('best_corner_hz')
        print(f"refused: {report['refused']}"
              + ('' if 'best_corner_hz' not in report else
                 '; lowest corner that passes: ' + (
                     f'{best:.3g} Hz' if best is not None else
                     "none below the mechanism's limit (iso_model --limits shows the rates "
                     'and delays at which one does)')))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='iso_demo_offline', description=__doc__.split('\n')[0])
    parser.add_argument('--rig', default=None, help='rig YAML (default rig when absent)')
    parser.add_argument('--eta', type=float, default=0.5)
    parser.add_argument('--corner-hz', type=float, default=5.0)
    parser.add_argument('--zeta', type=float, default=1.0)
    parser.add_argument('--g-i-decentralized', type=float, default=300.0)
    parser.add_argument('--out', default='out', help='output directory (created)')
    parser.add_argument('--design', choices=('continuous', 'discrete'), default=None,
                        help='run this one design at --sample-rate-hz and '
                             '--loop-delay-samples instead of the four demo cases')
    parser.add_argument('--sample-rate-hz', type=float, default=10_000.0,
                        help='loop sample rate for --design, Hz')
    parser.add_argument('--loop-delay-samples', type=int, default=0,
                        help='extra samples of loop delay beyond the hold, for --design')
    parser.add_argument('--no-base-accel', action='store_true',
                        help="the loop gives the controller no base acceleration (the "
                        "controller node's legs input): the discrete design predicts from "
                        "the leg forces alone")
    parser.add_argument('--json', action='store_true',
                        help='with --design: print one JSON object')
    args = parser.parse_args(argv)
    if args.design is not None:
        try:
            if not (math.isfinite(args.sample_rate_hz) and args.sample_rate_hz > 0):
                raise DesignError(f'--sample-rate-hz must be positive, got '
                                  f'{args.sample_rate_hz}')
            if args.loop_delay_samples < 0:
                raise DesignError(f'--loop-delay-samples must be >= 0, got '
                                  f'{args.loop_delay_samples}')
            model = mechanism_model(load_rig(args.rig or default_rig_path()))
            report = one_design(model, args.design, args.eta, args.corner_hz, args.zeta,
                                args.sample_rate_hz, args.loop_delay_samples,
                                base_accel=not args.no_base_accel)
        except (RigError, DesignError) as err:
            print(f'iso_demo_offline: error: {err}', file=sys.stderr)
            return 2
        if args.json:
            print(json.dumps(report))
        else:
            print_one_design(report)
        return 0
    if args.json:
        parser.error('--json needs --design')

    try:
        rig = load_rig(args.rig or default_rig_path())
        model = mechanism_model(rig)
        corner = 2 * math.pi * args.corner_hz
        gains = isotropic_gains(model.omega, model.c_over_k, args.eta, corner, args.zeta)
    except (RigError, DesignError) as err:
        print(f'iso_demo_offline: error: {err}', file=sys.stderr)
        return 2
    filters = FilterSpec()
    filters_1khz = FilterSpec(lowpass_hz=300.0)       # 600 Hz is above the 500 Hz Nyquist
    cases = [
        Case('isotropic, 10 kHz, delay compensation', ControlLaw.isotropic(model, gains, filters),
             10_000.0),
        Case('isotropic, 10 kHz, no compensation', ControlLaw.isotropic(model, gains, filters),
             10_000.0, compensate=False),
        Case('isotropic, 1 kHz, delay compensation (low-pass 300 Hz)',
             ControlLaw.isotropic(model, gains, filters_1khz), 1000.0),
        Case(f'decentralized g_I = {args.g_i_decentralized:g}, 10 kHz',
             ControlLaw.decentralized(decentralized_gains(args.g_i_decentralized), filters),
             10_000.0),
    ]
    reference = Case('isotropic, continuous time, same filters',
                     ControlLaw.isotropic(model, gains, filters), None)
    f = np.geomspace(0.5, 500.0, 240)
    eq27 = np.abs(transmissibility_isotropic(2j * math.pi * f, model.c_over_k, args.eta,
                                             corner, args.zeta))
    eq27_at = {f'{x:g}': float(abs(transmissibility_isotropic(
        2j * math.pi * x, model.c_over_k, args.eta, corner, args.zeta)))
        for x in TABLE_FREQUENCIES_HZ}
    open_loop = np.abs(np.einsum('kii->ki', continuous_transmissibility(
        model, ControlLaw.off(), f)))

    print(f'rig {rig.name}: natural frequencies '
          + ', '.join(f'{x:.2f}' for x in model.natural_frequencies_hz) + ' Hz')
    print(f'design: eta {args.eta:g}, corner {args.corner_hz:g} Hz, zeta {args.zeta:g}; '
          f'filters: high-pass {filters.highpass_hz:g} Hz (order {filters.highpass_order}), '
          f'low-pass {filters.lowpass_hz:g} Hz (order {filters.lowpass_order})')
    print('identified per mode from the exact sampled-loop frequency response '
          '(eqs. 23-25 on the effective sub-controller)')
    results = []
    for case in [reference] + cases:
        try:
            result = analyse(model, case, f)
        except (ValueError, DesignError) as err:
            print(f'\n{case.label}: {err}')
            continue
        print_table(result, eq27_at)
        results.append(result)

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    figure = out / 'transmissibility_offline.png'
    plot(figure, f, [r for r in results if r['label'] != reference.label][:4], open_loop, eq27,
         f'{rig.name}: modal transmissibility, eta {args.eta:g}, f_c {args.corner_hz:g} Hz, '
         f'zeta {args.zeta:g}')
    summary = out / 'demo_offline.json'
    summary.write_text(json.dumps({
        'natural_frequencies_hz': model.natural_frequencies_hz.tolist(),
        'design': {'eta': args.eta, 'corner_hz': args.corner_hz, 'zeta': args.zeta},
        'eq27_abs_T': eq27_at,
        'cases': [{'label': r['label'], 'modes': r['modes']} for r in results]}, indent=1))
    print(f'\nwrote {figure} and {summary}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
