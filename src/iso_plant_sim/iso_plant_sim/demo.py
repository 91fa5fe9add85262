"""iso_demo: the main job. The simulated rig and the controller over real topics, lockstep at
10 kHz on the default rig: open loop, the paper's design, the decentralized baseline.
Prints the per-mode table, writes the figures and a JSON summary.

Each run starts a fresh simulated rig with its controller (by default iso_sim_rig: plant
and law on the rig's in-process loop, every sample published on the batch topics;
--loop topics: iso_plant_sim and iso_controller_node as two processes over the per-sample
topics), with a periodic sweep exciting every mode equally for settle + window seconds of
simulated time, and a recorder (iso_record) writing the run's bag to <out>/bags/<run>; the
analysis reads the bags, last whole sweep period of each (iso_plant_sim/demo_report.py).
The settle time follows from the loop's slowest decay (core/frf_plan.py), so a lightly
damped rig (--rig) runs longer; the period before the analysed one checks the steady state.

DDS: the environment's (source env.sh: loopback-only profile, ROS_DOMAIN_ID as set).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from iso_controller.core.frf_plan import settle_for_loop
from iso_controller.core.identify import SWEEP_END_HZ, modal_sweep
from iso_controller.core.mechanism import mechanism_model
from iso_controller.core.rig import RigError, default_rig_path, load_rig
from iso_controller.core.settings import ControllerSettings

from . import demo_identification, demo_report
from .processes import NodeProcess

#: (name, controller mode). Each run waits until its loop's start-up ring-down has decayed
#: (core.frf_plan.settle_for_loop, at least one period: the open loop rings longest,
#: 0.87 s per e-fold on the default rig, 2.9 s on a lightly damped one), then analyses one
#: sweep period and checks it against the period before (demo_report.analyse_run).
RUNS = (('open loop', 'off'), ('isotropic', 'isotropic'), ('decentralized', 'decentralized'))


def executable(package: str, name: str) -> str:
    """Like `ros2 run`: <prefix of package>/lib/<package>/<name>."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix
    try:
        path = Path(get_package_prefix(package)) / 'lib' / package / name
    except PackageNotFoundError:
        raise SystemExit(f'iso_demo: package {package} not found: build the workspace and '
                         'source its setup (make setup; source env.sh)') from None
    if not os.access(path, os.X_OK):
        raise SystemExit(f'iso_demo: {path} is not an executable: rebuild the workspace')
    return str(path)


def run_case(name: str, mode: str, settle_s: float, decay_s: float, args, model,
             workdir: Path, bag_dir: Path, progress) -> demo_report.RunRecord:
    """One run: controller, recorder and simulator as processes; the bag is the result."""
    from iso_bags import BagError, open_bag, read_sensor_frames

    fs = args.sample_rate_hz
    period = int(round(args.period_s * fs))
    total = int(round(settle_s * fs)) + period
    settings = ControllerSettings(mode=mode, sample_rate_hz=fs)
    tag = name.replace(' ', '_')
    controller_params = {'iso_controller': {'ros__parameters': {
        'mode': mode, 'sample_rate_hz': fs, 'input': args.input,
        'rig_file': str(args.rig or '')}}}
    # sensor_frame subscribers before sample 0: the recorder, and the controller on 'frame'
    frame_readers = 1 + (args.input == 'frame')
    sim_values = {'sample_rate_hz': fs, 'duration_s': total / fs,
                  'summary_file': str(workdir / f'{tag}_summary.json'),
                  'wait_for_subscribers': frame_readers, 'rig_file': str(args.rig or '')}
    for axis, spec in modal_sweep(model, args.period_s).items():
        for field in ('kind', 'amplitude', 'start_hz', 'end_hz', 'duration_s'):
            sim_values[f'excitation.{axis}.{field}'] = getattr(spec, field)
    (workdir / f'{tag}_controller.yaml').write_text(yaml.safe_dump(controller_params))
    (workdir / f'{tag}_sim.yaml').write_text(
        yaml.safe_dump({'iso_plant_sim': {'ros__parameters': sim_values}}))

    bag = bag_dir / tag
    if bag.exists():
        shutil.rmtree(bag)
    if args.loop == 'in_process':
        wall, sim_summary = _run_in_process(name, tag, sim_values, controller_params, args,
                                            workdir, bag, progress)
    else:
        wall, sim_summary = _run_topics(name, tag, workdir, bag, args, progress)
    try:
        with open_bag(bag) as reader:
            frames = read_sensor_frames(reader)
    except BagError as error:
        raise RuntimeError(f'{name}: {error}') from None
    index = frames.sample_index.astype(np.int64)
    if frames.sample_index.size < total or not np.array_equal(np.unique(index),
                                                              np.arange(total)):
        raise RuntimeError(f'{name}: the bag holds {np.unique(index).size} of {total} samples')
    order = np.unique(index, return_index=True)[1]          # a resent sample appears twice
    base, payload = frames.base_accel[order], frames.payload_accel[order]
    window = slice(total - period, total)
    before = slice(max(0, total - 2 * period), total - period)
    progress(f'  {name}: {total} samples in {wall:.1f} s ({total / wall:.0f} steps/s), '
             f'bag {bag} ({len(frames)} frames); {sim_summary}')
    return demo_report.RunRecord(name, settings, fs, period, base[window].copy(),
                                 payload[window].copy(), frames.applied_force[order][window],
                                 wall, max_frequency_hz=0.9 * SWEEP_END_HZ,
                                 settle_s=total / fs - args.period_s, decay_time_s=decay_s,
                                 base_before=base[before].copy(),
                                 payload_before=payload[before].copy())


def _watch(name, sim, others, recorder, progress):
    """Wait for the simulator to exit, failing if a helper process stops first."""
    start = time.monotonic()
    last_report = start
    while sim.popen.poll() is None:
        time.sleep(0.2)
        for proc in others:
            if proc.popen.poll() is not None:
                raise RuntimeError(f'{proc.log_path.stem} stopped:\n{proc.tail()}')
        if time.monotonic() - last_report > 5.0:
            last_report = time.monotonic()
            progress(f'  {name}: {last_report - start:.0f} s; recorder: '
                     f'{recorder.tail(1).strip()}')
    if sim.popen.returncode != 0:
        raise RuntimeError(f'the simulator failed:\n{sim.tail()}')
    return time.monotonic() - start


def _recorder(bag, args, workdir, tag):
    return NodeProcess([executable('iso_bags', 'iso_record'), str(bag), '--storage',
                        args.storage, '--progress-s', '2'], workdir / f'{tag}_recorder.log')


def _run_in_process(name, tag, sim_values, controller_params, args, workdir, bag, progress):
    """iso_sim_rig (plant and law on the in-process loop, lockstep) and iso_record; the
    samples reach the bag on the batch topics. Returns (wall s, summary text)."""
    summary_file = workdir / f'{tag}_summary.json'
    values = dict(sim_values, wait_for_subscribers=1, clock_mode='lockstep')
    values['loop.summary_file'] = str(summary_file)
    controller = {k: v for k, v in controller_params['iso_controller']['ros__parameters']
                  .items() if k != 'input'}
    params = workdir / f'{tag}_sim_rig.yaml'
    params.write_text(yaml.safe_dump({'iso_plant_sim': {'ros__parameters': values},
                                      'iso_controller': {'ros__parameters': controller}}))
    processes = []
    try:
        recorder = _recorder(bag, args, workdir, tag)
        processes.append(recorder)
        sim = NodeProcess([executable('iso_plant_sim', 'iso_sim_rig'), '--ros-args',
                           '--params-file', str(params)], workdir / f'{tag}_sim.log')
        processes.append(sim)
        wall = _watch(name, sim, [recorder], recorder, progress)
        recorder.stop(timeout=30.0)          # SIGINT: drains, then closes a complete bag
    finally:
        for proc in reversed(processes):
            proc.stop()
    summary = json.loads(summary_file.read_text())
    return wall, (f"in-process loop {summary['samples']} samples, {summary['missed']} "
                  f"missed, records lost {summary['records_lost']}")


def _run_topics(name, tag, workdir, bag, args, progress):
    """iso_plant_sim and iso_controller_node as two processes over topics, and iso_record.
    Returns (wall s, the simulator's summary)."""
    processes = []
    try:
        processes.append(NodeProcess([executable('iso_controller', 'iso_controller_node'),
                                      '--ros-args', '--params-file',
                                      str(workdir / f'{tag}_controller.yaml')],
                                     workdir / f'{tag}_controller.log'))
        recorder = _recorder(bag, args, workdir, tag)
        processes.append(recorder)
        sim = NodeProcess([executable('iso_plant_sim', 'iso_plant_sim'), '--ros-args',
                           '--params-file', str(workdir / f'{tag}_sim.yaml')],
                          workdir / f'{tag}_sim.log')
        processes.append(sim)
        wall = _watch(name, sim, processes[:2], recorder, progress)
        recorder.stop(timeout=30.0)
    finally:
        for proc in reversed(processes):
            proc.stop()
    summary = json.loads((workdir / f'{tag}_summary.json').read_text())
    return wall, ('sim ' + ', '.join(f'{k} {summary[k]}' for k in (
        'samples', 'resent', 'late', 'missing', 'latency_p50_ms', 'latency_p99_ms')
        if k in summary))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='iso_demo', description=__doc__.split('\n\n')[0])
    parser.add_argument('--out', type=Path, default=Path('out/demo'),
                        help='output directory (default out/demo)')
    parser.add_argument('--rig', type=Path, default=None, help='rig file (default rig)')
    parser.add_argument('--sample-rate-hz', type=float, default=10000.0)
    parser.add_argument('--period-s', type=float, default=1.0,
                        help='sweep period = analysis window, s (1 s: 1 Hz resolution)')
    parser.add_argument('--settle-s', type=float, default=None,
                        help='time before the analysed period, s (default: from the loop\'s '
                             'slowest decay, tau ln(1/0.002), at least one period)')
    parser.add_argument('--loop', choices=('in_process', 'topics'), default='in_process',
                        help='in_process (default): iso_sim_rig, plant and law on the '
                             "rig's in-process loop, every sample recorded on the batch "
                             'topics; topics: iso_plant_sim and iso_controller_node as two '
                             'processes over the per-sample topics')
    parser.add_argument('--input', choices=('legs', 'frame'), default='legs',
                        help="the controller's input: the six leg topics (default) or the "
                             'compact sensor_frame (--loop topics)')
    parser.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap',
                        help='bag storage (default mcap)')
    parser.add_argument('--runs', default='open loop,isotropic,decentralized',
                        help='comma-separated subset of: ' + ', '.join(r[0] for r in RUNS)
                        + ', identification (docs/identification.md; not a default)')
    parser.add_argument('--controller-rig', type=Path, default=None,
                        help='identification: the rig file the controller and the payload '
                             "estimate's geometry and stiffness use (default rig); --rig is "
                             'what the simulator runs')
    parser.add_argument('--identification-s', type=float, default=20.0,
                        help='identification: injection length, s (default 20)')
    args = parser.parse_args(argv)
    if args.settle_s is not None and not args.settle_s >= 0:
        parser.error(f'--settle-s must be zero or positive, got {args.settle_s}')

    try:
        rig = load_rig(args.rig or default_rig_path())
    except RigError as error:
        print(f'iso_demo: {error}', file=sys.stderr)
        return 2
    try:
        controller_rig = load_rig(args.controller_rig or default_rig_path())
    except RigError as error:
        print(f'iso_demo: --controller-rig: {error}', file=sys.stderr)
        return 2
    model = mechanism_model(rig)
    wanted = [w.strip() for w in args.runs.split(',') if w.strip()]
    unknown = set(wanted) - {r[0] for r in RUNS} - {'identification'}
    if unknown:
        print(f'iso_demo: unknown run(s) {sorted(unknown)}', file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)

    def progress(text):
        print(text, flush=True)

    records = []
    bag_dir = args.out / 'bags'
    bag_dir.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()
    try:
        with tempfile.TemporaryDirectory(prefix='iso_demo_') as tmp:
            for name, mode in RUNS:
                if name in wanted:
                    # at least a period: the steady-state check needs the one before
                    settle, decay = settle_for_loop(
                        model, ControllerSettings(mode=mode,
                                                  sample_rate_hz=args.sample_rate_hz),
                        min_settle_s=args.period_s)
                    if args.settle_s is not None:
                        settle = args.settle_s
                    progress(f'run {len(records) + 1}/{len(wanted)}: {name} '
                             f'({settle + args.period_s:.3g} s at {args.sample_rate_hz:g} Hz: '
                             f'{settle:.3g} s to settle, slowest decay {decay:.3g} s; '
                             'lockstep, recorded)')
                    records.append(run_case(name, mode, settle, decay, args, model,
                                            Path(tmp), bag_dir, progress))
            if 'identification' in wanted:
                progress(f'identification: {args.identification_s:g} s of random actuator '
                         'force on the simulated rig, the law faded out (lockstep, recorded)')
                demo_identification.run_identification(
                    args, rig, controller_rig, Path(tmp), bag_dir,
                    lambda cmd, log: NodeProcess(
                        [executable('iso_plant_sim', cmd[0]), *cmd[1:]], log),
                    lambda bag, tag: _recorder(bag, args, Path(tmp), tag), progress)
                progress(f'wrote {args.out}/identification.json, '
                         f'{args.out}/identification_frf.png')
    except RuntimeError as error:
        print(f'iso_demo: {error}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130

    if not records:
        return 0
    analyses = [demo_report.analyse_run(model, r) for r in records]
    print()
    print(demo_report.table(model, analyses))
    for warning in demo_report.warnings(analyses):
        print(f'warning: {warning}')
    demo_report.plot(model, analyses, args.out / 'transmissibility.png',
                     args.out / 'payload_acceleration.png')
    (args.out / 'demo.json').write_text(json.dumps(demo_report.summary(model, analyses),
                                                   indent=2))
    print(f'\nwrote {args.out}/transmissibility.png, payload_acceleration.png, demo.json; '
          f'bags in {bag_dir}/; {time.monotonic() - started:.0f} s in all')
    rig_option = f' --rig {args.rig}' if args.rig else ''
    print(f'analyse a bag again with: iso_analyze {bag_dir}/isotropic '
          f'--open-loop {bag_dir}/open_loop{rig_option} --set mode=isotropic '
          f'--out {args.out}/analysis')
    return 0


if __name__ == '__main__':
    sys.exit(main())
