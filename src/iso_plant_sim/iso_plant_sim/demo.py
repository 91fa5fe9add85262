"""iso_demo: the main job. The simulated rig and the controller as separate processes over
real topics, lockstep at 10 kHz on the default rig: open loop, the paper's design, the
decentralized baseline. Prints the per-mode table, writes the figures and a JSON summary.

Each run starts a fresh controller (iso_controller_node, its mode set by parameter) and a
fresh simulator (iso_plant_sim, a periodic sweep exciting every mode equally, for settle +
window seconds of simulated time); this process watches sensor_frame and actuator_command
and analyses the last whole sweep period (iso_plant_sim/demo_report.py).

DDS: the environment's (source env.sh: loopback-only profile, ROS_DOMAIN_ID as set).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from iso_controller import topics
from iso_controller.core.mechanism import mechanism_model
from iso_controller.core.rig import RigError, default_rig_path, load_rig
from iso_controller.core.settings import ControllerSettings

from . import demo_report

#: (name, controller mode, settle time s): the open loop rings for seconds (passive damping
#: ~0.4 % at 42 Hz), the closed loops settle in well under a second.
RUNS = (('open loop', 'off', 3.0), ('isotropic', 'isotropic', 1.0),
        ('decentralized', 'decentralized', 0.5))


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


class Process:
    """A node process in its own process group, output to a log file."""

    def __init__(self, cmd, log_path: Path):
        self.log_path = log_path
        self._log = open(log_path, 'wb')
        self.popen = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=self._log,
                                      stderr=subprocess.STDOUT, start_new_session=True)

    def stop(self, timeout: float = 5.0) -> int:
        if self.popen.poll() is None:
            os.killpg(self.popen.pid, signal.SIGINT)
            try:
                self.popen.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.popen.pid, signal.SIGKILL)
                self.popen.wait()
        self._log.close()
        return self.popen.returncode

    def tail(self, lines: int = 15) -> str:
        self._log.flush()
        return '\n'.join(self.log_path.read_text(errors='replace').splitlines()[-lines:])


def run_case(context, name: str, mode: str, settle_s: float, args, model, workdir: Path,
             progress) -> demo_report.RunRecord:
    from .frame_collector import FrameCollector

    fs = args.sample_rate_hz
    period = int(round(args.period_s * fs))
    total = int(round(settle_s * fs)) + period
    settings = ControllerSettings(mode=mode, sample_rate_hz=fs)
    tag = name.replace(' ', '_')
    controller_params = {'iso_controller': {'ros__parameters': {
        'mode': mode, 'sample_rate_hz': fs, 'input': args.input,
        'rig_file': str(args.rig or '')}}}
    sim_values = {'sample_rate_hz': fs, 'duration_s': total / fs, 'wait_for_subscribers': 1,
                  'rig_file': str(args.rig or '')}
    for axis, spec in demo_report.modal_sweep(model, args.period_s).items():
        for field in ('kind', 'amplitude', 'start_hz', 'end_hz', 'duration_s'):
            sim_values[f'excitation.{axis}.{field}'] = getattr(spec, field)
    (workdir / f'{tag}_controller.yaml').write_text(yaml.safe_dump(controller_params))
    (workdir / f'{tag}_sim.yaml').write_text(
        yaml.safe_dump({'iso_plant_sim': {'ros__parameters': sim_values}}))

    collector = FrameCollector(context, total, fs, name=f'iso_demo_{tag}')
    controller = Process([executable('iso_controller', 'iso_controller_node'), '--ros-args',
                          '--params-file', str(workdir / f'{tag}_controller.yaml')],
                         workdir / f'{tag}_controller.log')
    sim = None
    try:
        collector.wait_for_publisher(topics.ACTUATOR_COMMAND_TOPIC, timeout=30.0)
        sim = Process([executable('iso_plant_sim', 'iso_plant_sim'), '--ros-args',
                       '--params-file', str(workdir / f'{tag}_sim.yaml')],
                      workdir / f'{tag}_sim.log')
        start = time.monotonic()
        last_report = 0.0
        while collector.last_index < total - 1:
            collector.spin_for(0.2)
            if sim.popen.poll() is not None and collector.last_index < total - 1:
                collector.spin_for(1.0)
                if collector.last_index < total - 1:
                    raise RuntimeError(f'the simulator stopped at sample '
                                       f'{collector.last_index}:\n{sim.tail()}')
            if controller.popen.poll() is not None:
                raise RuntimeError(f'the controller stopped:\n{controller.tail()}')
            now = time.monotonic()
            if now - last_report > 5.0:
                last_report = now
                done = collector.last_index + 1
                rate = done / max(now - start, 1e-9)
                progress(f'  {name}: {done}/{total} samples, {rate:.0f} steps/s')
        wall = time.monotonic() - start
        collector.spin_until(lambda: not np.isnan(collector.command[total - 2, 0]), 10.0,
                             'the last commands')
    finally:
        if sim is not None:
            sim.stop()
        controller.stop()
        collector.close()
    window = slice(total - period, total)
    if np.isnan(collector.payload_accel[window]).any():
        raise RuntimeError(f'{name}: samples were lost in the analysis window')
    progress(f'  {name}: {total} samples in {wall:.1f} s ({total / wall:.0f} steps/s)')
    return demo_report.RunRecord(name, settings, fs, period, collector.base_accel[window].copy(),
                                 collector.payload_accel[window].copy(),
                                 collector.command[window].copy(), wall,
                                 max_frequency_hz=0.9 * demo_report.SWEEP_END_HZ)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='iso_demo', description=__doc__.split('\n\n')[0])
    parser.add_argument('--out', type=Path, default=Path('out/demo'),
                        help='output directory (default out/demo)')
    parser.add_argument('--rig', type=Path, default=None, help='rig file (default rig)')
    parser.add_argument('--sample-rate-hz', type=float, default=10000.0)
    parser.add_argument('--period-s', type=float, default=1.0,
                        help='sweep period = analysis window, s (1 s: 1 Hz resolution)')
    parser.add_argument('--input', choices=('legs', 'frame'), default='legs',
                        help="the controller's input: the six leg topics (default) or the "
                             'compact sensor_frame')
    parser.add_argument('--runs', default='open loop,isotropic,decentralized',
                        help='comma-separated subset of: ' + ', '.join(r[0] for r in RUNS))
    args = parser.parse_args(argv)

    try:
        rig = load_rig(args.rig or default_rig_path())
    except RigError as error:
        print(f'iso_demo: {error}', file=sys.stderr)
        return 2
    model = mechanism_model(rig)
    wanted = [w.strip() for w in args.runs.split(',') if w.strip()]
    unknown = set(wanted) - {r[0] for r in RUNS}
    if unknown:
        print(f'iso_demo: unknown run(s) {sorted(unknown)}', file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)

    def progress(text):
        print(text, flush=True)

    import rclpy
    from rclpy.context import Context
    context = Context()
    rclpy.init(context=context)
    records = []
    try:
        with tempfile.TemporaryDirectory(prefix='iso_demo_') as tmp:
            for name, mode, settle in RUNS:
                if name in wanted:
                    progress(f'run {len(records) + 1}/{len(wanted)}: {name} '
                             f'({settle + args.period_s:g} s at {args.sample_rate_hz:g} Hz, '
                             'lockstep)')
                    records.append(run_case(context, name, mode, settle, args, model,
                                            Path(tmp), progress))
    except (RuntimeError, TimeoutError) as error:
        print(f'iso_demo: {error}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
    finally:
        rclpy.try_shutdown(context=context)

    analyses = [demo_report.analyse_run(model, r) for r in records]
    print()
    print(demo_report.table(model, analyses))
    demo_report.plot(model, analyses, args.out / 'transmissibility.png',
                     args.out / 'payload_acceleration.png')
    (args.out / 'demo.json').write_text(json.dumps(demo_report.summary(model, analyses),
                                                   indent=2))
    print(f'\nwrote {args.out}/transmissibility.png, payload_acceleration.png, demo.json')
    return 0


if __name__ == '__main__':
    sys.exit(main())
