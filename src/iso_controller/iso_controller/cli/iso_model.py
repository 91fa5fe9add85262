"""iso_model: natural frequencies, Psi and the isotropic gains of a rig, from the command line.

    iso_model [--rig FILE] --eta 0.5 --corner-hz 5 --zeta 1 [--g-i-decentralized 300] [--json]
"""

from __future__ import annotations

import argparse
import json
import math
import sys


from ..core.design import DesignError, decentralized_damping, isotropic_gains
from ..core.mechanism import mechanism_model
from ..core.rig import RigError, default_rig_path, load_rig


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='iso_model',
        description='Modes, Psi = J Phi and the eq. 26 gains of a 6-UPS isolator.')
    parser.add_argument('--rig', default=None,
                        help='rig description YAML (default: the package\'s default rig)')
    parser.add_argument('--eta', type=float, required=True,
                        help='rate of low-frequency transmissibility, in (0, 1)')
    parser.add_argument('--corner-hz', type=float, required=True, help='corner frequency, Hz')
    parser.add_argument('--zeta', type=float, required=True, help='active damping ratio')
    parser.add_argument('--g-i-decentralized', type=float, default=300.0,
                        help='integral gain of the decentralized baseline, 1/s (eq. 13)')
    parser.add_argument('--json', action='store_true', help='print one JSON object')
    return parser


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
    args = build_parser().parse_args(argv)
    try:
        result = compute(args.rig, args.eta, args.corner_hz, args.zeta, args.g_i_decentralized)
    except (RigError, DesignError) as err:
        print(f'iso_model: error: {err}', file=sys.stderr)
        return 2
    print(json.dumps(result) if args.json else format_table(result))
    return 0


if __name__ == '__main__':
    sys.exit(main())
