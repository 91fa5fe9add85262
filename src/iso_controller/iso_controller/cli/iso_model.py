"""iso_model: natural frequencies, Psi and the isotropic gains of a rig, from the command line.

    iso_model [--rig FILE] --eta 0.5 --corner-hz 5 --zeta 1 [--g-i-decentralized 300] [--json]
              [--design discrete --sample-rate-hz 2000 --loop-delay-samples 1]
    iso_model [--rig FILE] --limits --sample-rate-hz 2000 --loop-delay-samples 1
              [--eta 0.5 --zeta 1] [--plot FILE] [--json]

--design discrete adds the discrete design at that rate and delay (or why it is refused and
the lowest corner that passes); --limits is the design-limits report: which (eta, f_c, zeta)
the discrete design meets at this rate and delay (every mode within 5 % of the continuous
loop up to 10 Hz, identified parameters spread <= 5 %), and a plot over f_c and rate.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path


import numpy as np

from ..core.control_law import ControlLaw
from ..core.design import DesignError, decentralized_damping, isotropic_gains
from ..core.discrete_design import (SPREAD_TOLERANCE, TOLERANCE, DesignRefused,
                                    default_filters, design_discrete, limit_point)
from ..core.mechanism import mechanism_model
from ..core.rig import RigError, default_rig_path, load_rig
from ..core.settings import (ControllerSettings, SettingsError, UnstableLoop, build_law,
                             controller_for)
from ..core.stability import loop_stability


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='iso_model',
        description='Modes, Psi = J Phi and the eq. 26 gains of a 6-UPS isolator.')
    parser.add_argument('--rig', default=None,
                        help='rig description YAML (default: the package\'s default rig)')
    parser.add_argument('--eta', type=float, default=None,
                        help='rate of low-frequency transmissibility, in (0, 1) (--limits: '
                             'the plot\'s; default 0.5)')
    parser.add_argument('--corner-hz', type=float, default=None,
                        help='corner frequency, Hz (not with --limits)')
    parser.add_argument('--zeta', type=float, default=None,
                        help='active damping ratio (--limits: the plot\'s; default 1)')
    parser.add_argument('--g-i-decentralized', type=float, default=300.0,
                        help='integral gain of the decentralized baseline, 1/s (eq. 13)')
    parser.add_argument('--design', choices=('continuous', 'discrete'), default='continuous',
                        help='discrete: also the discrete design at --sample-rate-hz and '
                             '--loop-delay-samples')
    parser.add_argument('--sample-rate-hz', type=float, default=10_000.0,
                        help='loop sample rate, Hz (--design discrete, --limits)')
    parser.add_argument('--loop-delay-samples', type=int, default=0,
                        help='extra samples of loop delay beyond the hold (--design '
                             'discrete, --limits)')
    parser.add_argument('--limits', action='store_true',
                        help='the design-limits report for this rig, rate and delay')
    parser.add_argument('--plot', default='out/design_limits.png',
                        help='--limits: where to write the plot over f_c and rate (PNG)')
    parser.add_argument('--no-base-accel', action='store_true',
                        help="the loop gives the controller no base acceleration (the "
                        "controller node's legs input): the discrete design predicts from "
                        "the leg forces alone")
    parser.add_argument('--json', action='store_true', help='print one JSON object')
    return parser


#: The --limits grid: eta and zeta values of the table, corners per eta up to 95 % of the
#: mechanism's limit omega_1 / sqrt(eta), and the rates of the plot.
LIMIT_ETAS = (0.3, 0.5, 0.7)
LIMIT_ZETAS = (0.7, 1.0)
LIMIT_CORNERS = 10
LIMIT_RATES_HZ = (500.0, 1000.0, 2000.0, 5000.0, 10_000.0)


def _limit_corners(model, eta: float) -> np.ndarray:
    top = 0.95 * model.natural_frequencies_hz.min() / math.sqrt(eta)
    return np.geomspace(1.0, top, LIMIT_CORNERS)


def discrete_section(model, eta, corner_hz, zeta, sample_rate_hz, loop_delay_samples,
                     base_accel: bool = True) -> dict:
    """The discrete design of this design at this rate and delay, or its refusal."""
    law = ControlLaw.isotropic(model, isotropic_gains(model.omega, model.c_over_k, eta,
                                                      2 * math.pi * corner_hz, zeta),
                               default_filters(sample_rate_hz))
    out = {'sample_rate_hz': sample_rate_hz, 'loop_delay_samples': loop_delay_samples,
           'refused': None}
    try:
        design = design_discrete(model, law, sample_rate_hz, loop_delay_samples, corner_hz,
                                 eta, zeta, base_accel=base_accel)
    except DesignRefused as refused:
        out.update(refused=refused.reason, best_corner_hz=refused.best_corner_hz)
        design = refused.attempt
    out.update(band_error=design.band_error, spectral_radius=design.spectral_radius,
               identified={k: v.tolist() for k, v in design.identified.items()},
               spread=design.spread)
    return out


def compute_limits(rig_path, eta, zeta, sample_rate_hz, loop_delay_samples,
                   base_accel: bool = True) -> dict:
    """The --limits report: the table's grid at this rate and delay, the plot's grid over
    corner and rate for (eta, zeta)."""
    rig = load_rig(rig_path or default_rig_path())
    model = mechanism_model(rig)
    table = [limit_point(model, e, float(c), z, sample_rate_hz, loop_delay_samples,
                         base_accel=base_accel)
             for e in LIMIT_ETAS for z in LIMIT_ZETAS for c in _limit_corners(model, e)]
    plot = [limit_point(model, eta, float(c), zeta, r, loop_delay_samples,
                        base_accel=base_accel)
            for r in LIMIT_RATES_HZ for c in _limit_corners(model, eta)]

    def row(point):
        return {'eta': point.eta, 'corner_hz': point.corner_hz, 'zeta': point.zeta,
                'sample_rate_hz': point.sample_rate_hz, 'passed': point.passed,
                'band_error': _finite(point.band_error), 'spread': _finite(point.spread),
                'reason': point.reason}
    best = {}
    for point in plot:
        if point.passed and point.sample_rate_hz not in best:
            best[point.sample_rate_hz] = point.corner_hz
    return {'rig': rig.name, 'natural_frequencies_hz': model.natural_frequencies_hz.tolist(),
            'sample_rate_hz': sample_rate_hz, 'loop_delay_samples': loop_delay_samples,
            'criteria': {'band_hz': [0.5, 10.0], 'tolerance': TOLERANCE,
                         'spread_tolerance': SPREAD_TOLERANCE},
            'table': [row(p) for p in table],
            'plot': {'eta': eta, 'zeta': zeta, 'points': [row(p) for p in plot],
                     'lowest_passing_corner_hz': {f'{r:g}': best.get(r)
                                                  for r in LIMIT_RATES_HZ}}}


def _finite(value):
    return value if math.isfinite(value) else None


def format_limits(result: dict) -> str:
    lines = [f"rig: {result['rig']}    modes "
             + ', '.join(f'{f:.2f}' for f in result['natural_frequencies_hz']) + ' Hz',
             f"discrete design at {result['sample_rate_hz']:g} Hz with "
             f"{result['loop_delay_samples']} extra sample(s) of loop delay: every mode within "
             f"{100 * result['criteria']['tolerance']:g} % of the continuous loop up to 10 Hz, "
             f"spread <= {100 * result['criteria']['spread_tolerance']:g} %",
             '', f"{'eta':>5} {'zeta':>5}  corners f_c [Hz]: + passes, . fails"]
    groups = {}
    for point in result['table']:
        groups.setdefault((point['eta'], point['zeta']), []).append(point)
    for (eta, zeta), points in groups.items():
        cells = ' '.join(f"{p['corner_hz']:5.1f}{'+' if p['passed'] else '.'}" for p in points)
        passing = [p['corner_hz'] for p in points if p['passed']]
        lowest = f'lowest {min(passing):.3g} Hz' if passing else 'none passes'
        lines.append(f'{eta:>5g} {zeta:>5g}  {cells}   {lowest}')
    plot = result['plot']
    lines += ['', f"lowest passing corner for eta {plot['eta']:g}, zeta {plot['zeta']:g} by "
              f"rate (same delay):"]
    for rate, corner in plot['lowest_passing_corner_hz'].items():
        lines.append(f'  {float(rate):>7g} Hz: ' + ('none' if corner is None
                                                   else f'{corner:.3g} Hz'))
    return '\n'.join(lines)


def plot_limits(result: dict, path: Path) -> None:
    """Band error over corner (x) and rate (y) for the plot's (eta, zeta); passing points
    marked. Written as PNG."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    points = result['plot']['points']
    rates = sorted({p['sample_rate_hz'] for p in points})
    fig, ax = plt.subplots(figsize=(8, 4.5))
    for p in points:
        error = p['band_error']
        colour = 'tab:green' if p['passed'] else ('tab:red' if error is None or error > 0.05
                                                  else 'tab:orange')
        ax.scatter(p['corner_hz'], rates.index(p['sample_rate_hz']), s=140, c=colour,
                   marker='o' if p['passed'] else 'x')
        if error is not None:
            ax.annotate(f'{100 * error:.2g}', (p['corner_hz'], rates.index(p['sample_rate_hz'])),
                        textcoords='offset points', xytext=(0, 9), ha='center', fontsize=7)
    ax.set_xscale('log')
    ax.set_yticks(range(len(rates)), [f'{r:g}' for r in rates])
    ax.set_xlabel('corner frequency f_c [Hz]')
    ax.set_ylabel('sample rate [Hz]')
    ax.set_title(f"{result['rig']}: discrete design, eta {result['plot']['eta']:g}, zeta "
                 f"{result['plot']['zeta']:g}, {result['loop_delay_samples']} extra sample(s) "
                 f"of delay\n(o passes; x fails: red more than 5 % off up to 10 Hz, orange "
                 f"on stability, amplification or spread; numbers: worst error, %)",
                 fontsize=9)
    ax.grid(True, which='both', alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def compute(rig_path, eta, corner_hz, zeta, g_i_decentralized) -> dict:
    rig = load_rig(rig_path or default_rig_path())
    model = mechanism_model(rig)
    gains = isotropic_gains(model.omega, model.c_over_k, eta, 2 * math.pi * corner_hz, zeta)
    return {
        'rig': rig.name,
        'natural_frequencies_hz': model.natural_frequencies_hz.tolist(),
        'gains': {'g_P': gains.g_P.tolist(), 'g_I': gains.g_I.tolist(),
                  'g_II': gains.g_II.tolist()},
        'psi': model.Psi.tolist(),
        'psi_condition_number': model.psi_condition_number,
        'c_over_k': model.c_over_k,
        'damping_decentralized': decentralized_damping(model.omega, g_i_decentralized,
                                                       model.c_over_k).tolist(),
        'design': {'eta': eta, 'corner_hz': corner_hz, 'zeta': zeta,
                   'g_i_decentralized': g_i_decentralized},
    }


def stability_section(model, eta, corner_hz, zeta, g_i_decentralized, sample_rate_hz,
                      loop_delay_samples, design, base_accel=True) -> dict:
    """The stability gate's verdict (core/stability.py) on the isotropic law of this design
    and on the decentralized baseline, as the controller node would run them at this rate and
    loop delay (the paper's filters, default_filters; delay compensation on)."""
    filters = default_filters(sample_rate_hz)
    settings = ControllerSettings(
        eta=eta, corner_frequency_hz=corner_hz, damping_ratio=zeta,
        decentralized_gain_i=g_i_decentralized, sample_rate_hz=sample_rate_hz,
        loop_delay_samples=loop_delay_samples, design=design,
        highpass_hz=filters.highpass_hz, highpass_order=filters.highpass_order,
        lowpass_hz=filters.lowpass_hz, lowpass_order=filters.lowpass_order)
    section = {'sample_rate_hz': sample_rate_hz, 'loop_delay_samples': loop_delay_samples,
               'lowpass_hz': filters.lowpass_hz, 'highpass_hz': filters.highpass_hz}
    for mode in ('isotropic', 'decentralized'):
        wanted = settings.replace(mode=mode)
        try:
            law = build_law(model, wanted, base_accel=base_accel)
            verdict = loop_stability(model, controller_for(law, wanted))
        except UnstableLoop as refusal:
            verdict = refusal.stability
        except SettingsError as error:
            section[mode] = {'passes': False, 'verdict': str(error)}
            continue
        section[mode] = {'passes': verdict.stable, 'radius': verdict.radius,
                         'decay_rate_per_s': verdict.decay_rate,
                         'pole_frequency_hz': verdict.frequency_hz,
                         'verdict': verdict.describe()}
    return section


def format_stability(section: dict) -> str:
    lines = ['', f"stability gate at {section['sample_rate_hz']:g} Hz with "
             f"{section['loop_delay_samples']} extra sample(s) of loop delay (high-pass "
             f"{section['highpass_hz']:g} Hz, low-pass {section['lowpass_hz']:g} Hz):"]
    for mode in ('isotropic', 'decentralized'):
        entry = section[mode]
        lines.append(f"  {mode}: {'passes' if entry['passes'] else 'REFUSED'}: "
                     f"{entry['verdict']}")
    return '\n'.join(lines)


def format_table(result: dict) -> str:
    lines = [f"rig: {result['rig']}    c/k = {result['c_over_k']:.4g} s    "
             f"cond(Psi) = {result['psi_condition_number']:.4f}",
             f"design: eta = {result['design']['eta']:g}, f_c = "
             f"{result['design']['corner_hz']:g} Hz, zeta_a = {result['design']['zeta']:g}",
             '',
             f"{'mode':>4} {'f_n [Hz]':>10} {'g_P':>11} {'g_I [1/s]':>11} "
             f"{'g_II [1/s^2]':>13} {'zeta decentr.':>14}"]
    gains = result['gains']
    for i, f_n in enumerate(result['natural_frequencies_hz']):
        lines.append(f'{i + 1:>4} {f_n:>10.3f} {gains["g_P"][i]:>11.4g} {gains["g_I"][i]:>11.4g} '
                     f'{gains["g_II"][i]:>13.4g} {result["damping_decentralized"][i]:>14.4f}')
    lines += ['', f"decentralized g_I = {result['design']['g_i_decentralized']:g} 1/s (eq. 14)",
              '', 'Psi = J Phi (rows = legs, columns = modes):']
    for row in result['psi']:
        lines.append('  ' + ' '.join(f'{v:>10.4f}' for v in row))
    return '\n'.join(lines)


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not (math.isfinite(args.sample_rate_hz) and args.sample_rate_hz > 0):
        parser.error(f'--sample-rate-hz must be positive, got {args.sample_rate_hz}')
    if args.loop_delay_samples < 0:
        parser.error(f'--loop-delay-samples must be >= 0, got {args.loop_delay_samples}')
    if args.limits:
        if args.corner_hz is not None:
            parser.error('--limits searches the corner: leave --corner-hz out')
        try:
            result = compute_limits(args.rig, 0.5 if args.eta is None else args.eta,
                                    1.0 if args.zeta is None else args.zeta,
                                    args.sample_rate_hz, args.loop_delay_samples,
                                    base_accel=not args.no_base_accel)
        except (RigError, DesignError) as err:
            print(f'iso_model: error: {err}', file=sys.stderr)
            return 2
        plot_limits(result, Path(args.plot))
        result['plot']['file'] = args.plot
        print(json.dumps(result) if args.json else
              format_limits(result) + f'\n\nplot: {args.plot}')
        return 0
    missing = [name for name in ('eta', 'corner_hz', 'zeta') if getattr(args, name) is None]
    if missing:
        parser.error('the following arguments are required: '
                     + ', '.join('--' + m.replace('_', '-') for m in missing))
    try:
        result = compute(args.rig, args.eta, args.corner_hz, args.zeta, args.g_i_decentralized)
        model = mechanism_model(load_rig(args.rig or default_rig_path()))
        result['stability'] = stability_section(
            model, args.eta, args.corner_hz, args.zeta, args.g_i_decentralized,
            args.sample_rate_hz, args.loop_delay_samples, args.design,
            base_accel=not args.no_base_accel)
        if args.design == 'discrete':
            result['discrete_design'] = discrete_section(
                model, args.eta, args.corner_hz, args.zeta, args.sample_rate_hz,
                args.loop_delay_samples, base_accel=not args.no_base_accel)
    except (RigError, DesignError) as err:
        print(f'iso_model: error: {err}', file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(result))
    else:
        print(format_table(result))
        print(format_stability(result['stability']))
        if 'discrete_design' in result:
            print(format_discrete(result['discrete_design']))
    return 0


def format_discrete(section: dict) -> str:
    lines = ['', f"discrete design at {section['sample_rate_hz']:g} Hz with "
             f"{section['loop_delay_samples']} extra sample(s) of loop delay:"]
    if section['refused'] is not None:
        best = section.get('best_corner_hz')
        lines.append(f"  REFUSED: {section['refused']}")
        lines.append('  lowest corner that passes: '
                     + ('none' if best is None else f'{best:.3g} Hz'))
    lines.append(f"  worst mode {100 * section['band_error']:.3g} % off the continuous loop "
                 f"up to 10 Hz; largest pole |z| = {section['spectral_radius']:.6f}")
    ident = section['identified']
    lines.append('  identified eta ' + ' '.join(f'{v:.3f}' for v in ident['eta']))
    lines.append('  identified f_c ' + ' '.join(f'{v:.3f}' for v in ident['corner_hz']) + ' Hz')
    lines.append('  identified zeta ' + ' '.join(f'{v:.3f}' for v in ident['zeta']))
    lines.append('  spread ' + ', '.join(f'{k} {100 * v:.2f} %'
                                         for k, v in section['spread'].items()))
    return '\n'.join(lines)


if __name__ == '__main__':
    sys.exit(main())
