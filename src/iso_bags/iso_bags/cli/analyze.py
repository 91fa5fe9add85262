"""iso_analyze: transmissibility base -> payload of recorded sessions, per DOF and per mode.

For each bag: H1 estimate with Welch averaging and coherence from the sensor samples' six-axis
accelerations (sensor_frame_batch if the bag has it, as from an in-process loop, else
sensor_frame), per rig DOF and per mode (the rig model's modes, the modal
coordinates of core/frequency.py), and per mode eta, corner frequency and damping ratio with
their spread across the modes (isotropy). With --open-loop BAG, each bag is compared with
that open-loop session. Writes into --out: transmissibility_<label>.png (per mode, like the
paper's Figs. 3/5/10), payload_accel_<label>.png (like Fig. 8), analysis.json.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from pathlib import Path

import numpy as np

from iso_controller import topics as contract
from iso_controller.core.control_law import filter_response
from iso_controller.core.frf_plan import loop_decay_time_s
from iso_controller.core.plant import DiscretePlant
from iso_controller.core.settings import build_controller

from ..analysis import (CLOSED_LOOP_BAND_HZ, DOF_NAMES, OPEN_LOOP_BAND_HZ, analyse_session,
                        compare_sessions)
from .. import BagError, open_bag, read_sensor_frames
from .common import add_settings_options, model_from_args, run, settings_from_args

PROG = 'iso_analyze'


def parse_args(argv=None):
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.split('\n')[0])
    parser.add_argument('bags', nargs='+', help='bag directories (closed-loop sessions)')
    parser.add_argument('--open-loop', metavar='BAG', help='open-loop session to compare with')
    parser.add_argument('--out', default='out/analysis', help='output directory')
    parser.add_argument('--topic', default=None,
                        help='SensorFrame or SensorFrameBatch topic (default: '
                             f'{contract.SENSOR_FRAME_BATCH_TOPIC} if the bag has messages '
                             f'on it, else {contract.SENSOR_FRAME_TOPIC})')
    parser.add_argument('--band-hz', type=float, nargs=2, default=CLOSED_LOOP_BAND_HZ,
                        metavar=('LOW', 'HIGH'), help='fit band of the sessions, Hz')
    parser.add_argument('--open-band-hz', type=float, nargs=2, default=OPEN_LOOP_BAND_HZ,
                        metavar=('LOW', 'HIGH'), help='fit band of the open loop, Hz')
    parser.add_argument('--resolution-hz', type=float, default=None,
                        help='Welch frequency resolution, Hz (default: from the loop\'s '
                             'decay time, fine enough to resolve its narrowest peak to 1 %%, '
                             'at least 7 averages)')
    parser.add_argument('--decay-s', type=float, default=None,
                        help='slowest decay time of the sessions\' loop, s (default: that of '
                             'the sampled loop with --params/--set, the open loop\'s modes '
                             'without them); sets the start-up transient left out and the '
                             'window')
    parser.add_argument('--transient-s', type=float, default=None,
                        help='start of each session to leave out, s (default: decay time x '
                             'ln(1/0.002), at most half the session)')
    parser.add_argument('--min-coherence', type=float, default=0.8,
                        help='bins below it are flagged and left out of the fits')
    parser.add_argument('--no-plots', action='store_true')
    add_settings_options(parser)
    args = parser.parse_args(argv)
    for name in ('resolution_hz', 'decay_s'):
        value = getattr(args, name)
        if value is not None and not value > 0:
            parser.error(f'--{name.replace("_", "-")} must be positive, got {value}')
    if args.transient_s is not None and not args.transient_s >= 0:
        parser.error(f'--transient-s must be zero or positive, got {args.transient_s}')
    args.use_filter = bool(args.params or args.overrides)
    return args


def _label(path: str) -> str:
    return re.sub(r'[^A-Za-z0-9_.-]+', '_', Path(path).resolve().name) or 'bag'


def recording_note(custom_data: dict) -> str | None:
    """What the recorder said of its losses (the bag's custom_data), as a warning line, or
    None when it recorded every sample (or the bag was not made by iso_record)."""
    if custom_data.get('iso_record.complete') != 'false':
        return None
    import json
    missing = json.loads(custom_data.get('iso_record.missing_samples', '{}'))
    lost = ', '.join(f'{topic} {count}' for topic, count in missing.items() if count)
    return f'the recording is incomplete: samples missing per topic (iso_record): {lost}'


def _load(path: str, topic: str):
    with open_bag(path) as bag:
        frames = read_sensor_frames(bag, topic)
        note = recording_note(bag.info.custom_data)
    if note:
        print(f'warning: {path}: {note}')
    if len(frames) < 64:
        raise BagError(f'{path}: {len(frames)} sensor samples on {frames.topic}: too few to '
                       'analyse')
    return frames


def _loop_decay_s(args, model, sample_rate_hz: float):
    """The sessions' loop decay time: --decay-s, else that of the sampled loop with the
    --params/--set settings, else None (analyse_session then takes the open loop's modes,
    which ring at least as long as a loop that damps them)."""
    if args.decay_s is not None:
        return args.decay_s
    if not args.use_filter:
        return None
    settings, _ = settings_from_args(args, sample_rate_hz)
    controller = None if settings.mode == 'off' else build_controller(model, settings)
    return loop_decay_time_s(DiscretePlant(model, sample_rate_hz), controller)


def _analyse(path, args, model, band, loop_filter, open_loop=False):
    frames = _load(path, args.topic)
    fs = frames.sample_rate_hz()
    # the open loop's modes ring for 1 / (zeta omega) each: analyse_session's default
    decay = None if open_loop else _loop_decay_s(args, model, fs)
    return analyse_session(frames.base_accel, frames.payload_accel, fs,
                           model, label=_label(path), band_hz=tuple(band),
                           resolution_hz=args.resolution_hz, min_coherence=args.min_coherence,
                           loop_filter=loop_filter, decay_time_s=decay,
                           transient_s=args.transient_s)


def plot_transmissibility(path: Path, session, c_over_k: float, open_loop=None) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    f = session.per_mode.frequencies_hz
    keep = f > 0
    fig, axes = plt.subplots(2, 3, figsize=(13, 7.5), sharex=True, sharey=True)
    for i, ax in enumerate(axes.flat):
        mode = session.modes[i]
        if open_loop is not None:
            fo = open_loop.per_mode.frequencies_hz
            ax.loglog(fo[fo > 0], np.abs(open_loop.per_mode.response[fo > 0, i]), '--',
                      color='0.5', lw=0.9, label='open loop')
        magnitude = np.abs(session.per_mode.response[keep, i])
        trusted = session.per_mode.coherence[keep, i] >= session.min_coherence
        line, = ax.loglog(f[keep], np.where(trusted, magnitude, np.nan), lw=1.3,
                          label=session.label)
        ax.loglog(f[keep], np.where(trusted, np.nan, magnitude), lw=0.6, alpha=0.5,
                  color=line.get_color(),
                  label=f'coherence < {session.min_coherence:g} (flagged)')
        if math.isfinite(mode.corner_hz):
            w = 2 * np.pi * mode.corner_hz
            s = 2j * np.pi * f[keep]
            model = (mode.eta * w ** 2 * (1 + c_over_k * s)
                     / (s ** 2 + 2 * mode.damping_ratio * w * s + w ** 2))
            ax.loglog(f[keep], np.abs(model), 'k:', lw=1.0,
                      label=f'eq. 27 fit: eta {mode.eta:.2f}, f_c {mode.corner_hz:.2f} Hz, '
                            f'zeta {mode.damping_ratio:.2f}')
        ax.set_title(f'mode {i + 1} ({mode.natural_frequency_hz:.1f} Hz)', fontsize=10)
        ax.grid(True, which='both', alpha=0.3)
        ax.legend(fontsize=6, loc='lower left')
    for ax in axes[1]:
        ax.set_xlabel('frequency [Hz]')
    for ax in axes[:, 0]:
        ax.set_ylabel('|q_Phi / d_Phi|')
    fig.suptitle(f'modal transmissibility (H1, {session.per_mode.averages} averages): '
                 f'{session.label}', fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_payload(path: Path, session, open_loop=None) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(6, 1, figsize=(11, 9), sharex=True)
    step = max(1, session.samples // 20000)   # plot at most ~20k points per trace
    for k, ax in enumerate(axes):
        if open_loop is not None:
            ax.plot(open_loop.time_s[::step], open_loop.payload_accel[::step, k], color='0.6',
                    lw=0.6, label='open loop')
        ax.plot(session.time_s[::step], session.payload_accel[::step, k], lw=0.6,
                label=session.label)
        ax.set_ylabel(DOF_NAMES[k] + (' [m/s^2]' if k < 3 else ' [rad/s^2]'), fontsize=8)
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=7, loc='upper right')
    axes[-1].set_xlabel('time [s]')
    fig.suptitle(f'payload acceleration: {session.label}', fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv=None) -> int:
    args = parse_args(argv)
    model = model_from_args(args)
    loop_filter = None
    if args.use_filter:
        settings, _ = settings_from_args(args)
        spec = settings.filters()
        loop_filter = lambda f_hz: filter_response(spec, 2j * np.pi * np.asarray(f_hz))  # noqa
    sessions = [_analyse(p, args, model, args.band_hz, loop_filter) for p in args.bags]
    open_loop = _analyse(args.open_loop, args, model, args.open_band_hz, None, open_loop=True) \
        if args.open_loop else None
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    summary = {'rig_natural_frequencies_hz': [float(v) for v in model.natural_frequencies_hz],
               'loop_filter_removed': loop_filter is not None,
               'sessions': [s.summary() for s in sessions],
               'open_loop': open_loop.summary() if open_loop else None,
               'comparisons': [compare_sessions(s, open_loop) for s in sessions]
               if open_loop else []}
    for s in sessions + ([open_loop] if open_loop else []):
        print(f'\n{s.label}: {s.samples} samples at {s.sample_rate_hz:g} Hz '
              f'({s.duration_s:.1f} s, the first {s.transient_s:.2f} s left out), '
              f'{s.per_mode.averages} Welch averages, resolution '
              f'{s.per_mode.frequencies_hz[1]:.3g} Hz')
        print(f"{'mode':>4} {'f_n Hz':>8} {'eta':>7} {'f_c Hz':>8} {'zeta':>7} {'coh':>6}")
        for m in s.modes:
            print(f'{m.mode:>4} {m.natural_frequency_hz:>8.2f} {m.eta:>7.3f} '
                  f'{m.corner_hz:>8.3f} {m.damping_ratio:>7.3f} {m.mean_coherence:>6.3f}')
        spread = s.isotropy()
        print('isotropy spread (max-min)/mean: ' + ', '.join(
            f'{k} {100 * v:.1f} %' for k, v in spread.items()))
        for warning in s.warnings:
            print(f'warning: {warning}')
        if s is open_loop:
            continue
        if not args.no_plots:
            plot_transmissibility(out / f'transmissibility_{s.label}.png', s, model.c_over_k,
                                  open_loop)
            plot_payload(out / f'payload_accel_{s.label}.png', s, open_loop)
    for c in summary['comparisons']:
        print(f"\n{c['closed']} against open loop {c['open']}: reduction at the open-loop "
              'peaks ' + ', '.join(f"mode {m['mode']} {m['reduction_at_open_peak_db']:.1f} dB"
                                   for m in c['modes']))
    (out / 'analysis.json').write_text(json.dumps(summary, indent=2))
    print(f'\nwrote {out / "analysis.json"}' + ('' if args.no_plots else ' and figures'))
    return 0


def entry(argv=None) -> int:
    sys.exit(run(PROG, main, argv))
