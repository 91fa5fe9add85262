"""The node loop over topics (issue 3): free-running latency and lockstep speed.

    python bench/bench_loop.py [--seconds 60] [--rates 1000 2000 5000] [--repeats 1]
                               [--mode isotropic] [--force-limit 50] [--quick]
                               [--only realtime|lockstep]

Run after `source env.sh` with ROS_DOMAIN_ID set to a free domain. Every ROS process uses
the environment's DDS profile (env.sh: Fast DDS on loopback).

Free-running (`clock_mode: realtime`): iso_plant_sim and iso_controller_node as separate
processes, the controller with loop_delay_samples 1 (a command acts from the next tick
on), three input paths per rate:
  legs        controller on the six WrenchStamped topics; the simulator publishes all
              standard topics (6 WrenchStamped, 2 Imu) and sensor_frame
  frame       controller on sensor_frame; simulator still publishes all standard topics
  frame-only  controller on sensor_frame; simulator with publish_legs/publish_imu false
Figures per run, all from the simulator (no extra subscriber on the per-sample topics):
sample-to-command latency (publish of sample n -> its ActuatorCommand in the simulator's
callback) p50/p99/max from the `done:` line, i.e. over the simulator's last 20 000 samples
(the whole run if shorter; max over the whole run, start-up included); missing (ticks with
no fresh command) and late (command applied a tick later than planned) counted after the
warm-up, from the simulator's /diagnostics at the warm-up's end and the `done:` line;
CPU of each process (utime+stime from /proc/<pid>/stat over the measured window).
The controller design is delay sensitive: with late commands the free-running loop can
diverge, so by default the controller runs with force_limit_n 50 N (transport figures on
a bounded loop); watchdog trips and non-finite commands are reported.

Lockstep (`clock_mode: lockstep`) at 10 kHz: steps per second (samples per wall second
after the warm-up, from the simulator's /diagnostics), two processes with the controller
on legs or on sensor_frame, and composed in one process (iso_sim_bringup), all with every
standard topic published, plus the two-process frame path without the standard topics.

Prints medians over --repeats runs and the machine's load. Targets (issue 3): 2 kHz
free-running with no missed samples and p99 <= 0.5 ms; lockstep >= 2000 steps/s.
Nothing asserted. The harness (Monitor, /proc figures, the run summary) is
test/helpers/run_harness.py, shared with the tests.
"""
from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from iso_plant_sim.processes import NodeProcess

# The measurement harness is the test suite's (test/helpers/run_harness.py).
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / 'test' / 'helpers'))
from run_harness import (CONFIG, Monitor, cpu_seconds, load_text, read_summary,  # noqa: E402,F401
                         rss_mb, summary_file, wait_for_output)


# -- processes ------------------------------------------------------------------------------
def bench_process(cmd, name, log_dir):
    """A node process of the bench (iso_plant_sim.processes.NodeProcess), logging into
    log_dir; the tests pass their ros_process fixture instead, with the same interface."""
    return NodeProcess(cmd, Path(log_dir) / f'{name}-{time.monotonic_ns()}.log',
                       env=dict(os.environ, PYTHONUNBUFFERED='1'), name=name)


def executable(name):
    path = shutil.which(name)
    if path is None:
        sys.exit(f'{name}: not on PATH (make setup; source env.sh)')
    return path


# -- one run ---------------------------------------------------------------------------------
def controller_args(rate, input_path, mode, force_limit):
    lowpass = min(600.0, 0.3 * rate)      # the loop low-pass must stay below Nyquist
    return ['--ros-args', '--params-file', CONFIG / 'sim_realtime.yaml',
            '-p', f'input:={input_path}', '-p', f'sample_rate_hz:={float(rate)!r}',
            '-p', f'lowpass_hz:={float(lowpass)!r}', '-p', 'loop_delay_samples:=1',
            '-p', f'force_limit_n:={float(force_limit)!r}', '-p', f'mode:={mode}']


def sim_realtime_args(rate, duration, standard_topics, wait_subscribers):
    args = ['--ros-args', '--params-file', CONFIG / 'sim_realtime.yaml',
            '-p', f'sample_rate_hz:={float(rate)!r}', '-p', f'duration_s:={float(duration)!r}',
            '-p', f'wait_for_subscribers:={wait_subscribers}']
    if not standard_topics:
        args += ['-p', 'publish_legs:=false', '-p', 'publish_imu:=false']
    return args


def realtime_run(monitor, start, rate, seconds, input_path, standard_topics, mode,
                 force_limit, warmup=3.0):
    """One free-running run: the controller, then the simulator for warmup + seconds.
    `start(cmd, name)` starts a process (bench_process here, the ros_process fixture in tests)."""
    monitor.reset()
    controller = start([executable('iso_controller_node'),
                        *controller_args(rate, input_path, mode, force_limit)],
                       'iso_controller_node')
    wait_for_output(controller, 'control of rig')
    if input_path == 'legs':            # no sensor_frame subscriber to wait for
        monitor.spin_for(1.5)
    summary = summary_file()
    sim = start([executable('iso_plant_sim'),
                 *sim_realtime_args(rate, warmup + seconds, standard_topics,
                                    1 if input_path == 'frame' else 0),
                 '-p', f'summary_file:={summary}'], 'iso_plant_sim')
    base = {}
    last = {}

    def sample_cpu():
        if 'sample' not in base:
            found = monitor.first_diag_after(warmup * rate)
            if found is not None:
                base.update(t=time.monotonic(), diag=found[1], sim=cpu_seconds(sim.pid),
                            ctrl=cpu_seconds(controller.pid), sample=True)
        elif sim.poll() is None:
            s, c = cpu_seconds(sim.pid), cpu_seconds(controller.pid)
            if s is not None and c is not None:
                last.update(t=time.monotonic(), sim=s, ctrl=c)
        return sim.poll() is None

    monitor.spin_for(warmup + seconds + 60.0, sample_cpu, period=0.25)
    monitor.spin_for(0.3)
    status = monitor.status
    controller_alive = controller.poll() is None
    sim_rc = sim.poll()
    sim.stop()
    controller.stop()
    done = read_summary(summary)
    if done is None or 'sample' not in base or 't' not in last:
        raise RuntimeError(f'run incomplete (sim exit {sim_rc}):\n{sim.output()[-3000:]}')
    wall = last['t'] - base['t']
    b = base['diag']
    # NaN latency: no answer came back within the 64 samples the simulator remembers
    return {
        'p50': done.get('latency_p50_ms', float('nan')),
        'p99': done.get('latency_p99_ms', float('nan')),
        'max': done.get('latency_max_ms', float('nan')),
        'missing': done['missing'] - b['missing'], 'late': done['late'] - b['late'],
        'measured': done['samples'] - b['sample'],
        'published': done['published'], 'samples': done['samples'],
        'watchdog': done.get('watchdog_trips', 0), 'bad': done.get('bad_commands', 0),
        'sim_cpu': 100 * (last['sim'] - base['sim']) / wall,
        'ctrl_cpu': 100 * (last['ctrl'] - base['ctrl']) / wall,
        'compute_us': status.compute_time_median_us if status is not None else float('nan'),
        'controller_alive': controller_alive,
    }


def lockstep_run(monitor, start, seconds, variant, warmup=3.0, rate=10000.0):
    """One lockstep run at `rate`: variant legs | frame | frame-only | composed-legs |
    composed-frame; steps/s over `seconds` after the warm-up."""
    monitor.reset()
    composed = variant.startswith('composed')
    input_path = 'legs' if variant.endswith('legs') else 'frame'
    standard = variant != 'frame-only'
    ctrl = ['-p', f'input:={input_path}']
    sim = ['-p', f'sample_rate_hz:={float(rate)!r}', '-p', 'duration_s:=0.0']
    if not standard:
        sim += ['-p', 'publish_legs:=false', '-p', 'publish_imu:=false']
    params = ['--ros-args', '--params-file', CONFIG / 'sim_lockstep.yaml']
    procs = []
    if composed:
        procs.append(start([executable('iso_sim_bringup'), *params, *ctrl, *sim],
                           'iso_sim_bringup'))
        pids = {'composed': procs[0].pid}
    else:
        controller = start([executable('iso_controller_node'), *params, *ctrl],
                           'iso_controller_node')
        wait_for_output(controller, 'control of rig')
        monitor.spin_for(1.0)
        procs = [controller, start([executable('iso_plant_sim'), *params, *sim],
                                   'iso_plant_sim')]
        pids = {'ctrl': controller.pid, 'sim': procs[1].pid}
    mark = {}

    def wait_warm():
        if not monitor.sim_diags:
            return True
        t0 = monitor.sim_diags[0][0]
        if time.monotonic() - t0 >= warmup and 'diag' not in mark:
            mark.update(diag=monitor.sim_diags[-1], cpu={k: cpu_seconds(p)
                                                         for k, p in pids.items()},
                        t=time.monotonic())
            return False
        return all(p.poll() is None for p in procs)

    monitor.spin_for(warmup + 60.0, wait_warm, period=0.1)
    if 'diag' not in mark:
        out = '\n'.join(p.output()[-2000:] for p in procs)
        for p in procs:
            p.stop()
        raise RuntimeError(f'lockstep {variant}: no diagnostics:\n{out}')
    monitor.spin_for(seconds)
    cpu = {k: cpu_seconds(p) for k, p in pids.items()}
    t_end = time.monotonic()
    monitor.spin_for(1.1)                    # the next diagnostics message
    for p in reversed(procs):
        p.stop()
    (t0, d0), (t1, d1) = mark['diag'], monitor.sim_diags[-1]
    result = {'steps_per_s': (d1['sample'] - d0['sample']) / (t1 - t0),
              'resent': d1.get('resent', 0)}
    for k in pids:
        result[f'{k}_cpu'] = 100 * (cpu[k] - mark['cpu'][k]) / (t_end - mark['t'])
    return result


# -- main -------------------------------------------------------------------------------------
REALTIME_CASES = (('legs', True), ('frame', True), ('frame', False))
LOCKSTEP_CASES = ('legs', 'frame', 'frame-only', 'composed-legs', 'composed-frame')


def med(runs, key):
    values = [r[key] for r in runs if key in r and r[key] == r[key]]   # no NaN
    return statistics.median(values) if values else float('nan')


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--seconds', type=float, default=60.0,
                        help='measured seconds per free-running run (after a 3 s warm-up)')
    parser.add_argument('--lockstep-seconds', type=float, default=None,
                        help='measured seconds per lockstep run (default: min(--seconds, 20))')
    parser.add_argument('--rates', type=float, nargs='+', default=[1000.0, 2000.0, 5000.0])
    parser.add_argument('--repeats', type=int, default=1)
    parser.add_argument('--mode', default='isotropic', choices=['isotropic', 'decentralized'])
    parser.add_argument('--force-limit', type=float, default=50.0,
                        help='controller force_limit_n, N (0: none; the loop may diverge)')
    parser.add_argument('--only', choices=['realtime', 'lockstep'])
    parser.add_argument('--quick', action='store_true', help='5 s runs, one repeat')
    args = parser.parse_args()
    if args.quick:
        args.seconds, args.repeats = 5.0, 1
    lock_seconds = args.lockstep_seconds or min(args.seconds, 20.0)
    print(f'bench_loop: ROS_DOMAIN_ID={os.environ.get("ROS_DOMAIN_ID", "0 (unset)")}, '
          f'{args.repeats} repeat(s), {load_text()}')
    print(f'  uptime: {subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()}')
    log_dir = Path(tempfile.mkdtemp(prefix='bench_loop-'))
    monitor = Monitor()

    def start(cmd, name):
        return bench_process(cmd, name, log_dir)

    try:
        if args.only != 'lockstep':
            print(f'\nfree-running (realtime), controller mode {args.mode}, force_limit_n '
                  f'{args.force_limit:g} N, loop_delay_samples 1, {args.seconds:g} s measured '
                  'per run after 3 s warm-up; latency = the simulator\'s last 20 000 samples')
            header = (f'{"rate":>6} {"input":<11} {"p50 ms":>7} {"p99 ms":>7} {"max ms":>8} '
                      f'{"missing":>8} {"late":>7} {"of":>7} {"sim %":>6} {"ctrl %":>6} '
                      f'{"step us":>7} {"wdog":>4} {"load":>5}')
            print(header)
            for rate in args.rates:
                for input_path, standard in REALTIME_CASES:
                    label = input_path if standard else 'frame-only'
                    runs = []
                    for _ in range(args.repeats):
                        try:
                            runs.append(realtime_run(monitor, start, rate, args.seconds,
                                                     input_path, standard, args.mode,
                                                     args.force_limit))
                        except RuntimeError as error:
                            print(f'  {rate:g} Hz {label}: {error}'.splitlines()[0])
                    if not runs:
                        continue
                    print(f'{rate:6.0f} {label:<11} {med(runs, "p50"):7.3f} '
                          f'{med(runs, "p99"):7.3f} {med(runs, "max"):8.2f} '
                          f'{med(runs, "missing"):8.0f} {med(runs, "late"):7.0f} '
                          f'{med(runs, "measured"):7.0f} {med(runs, "sim_cpu"):6.0f} '
                          f'{med(runs, "ctrl_cpu"):6.0f} {med(runs, "compute_us"):7.0f} '
                          f'{max(r["watchdog"] + r["bad"] for r in runs):4.0f} '
                          f'{os.getloadavg()[0]:5.2f}', flush=True)
                    if args.repeats > 1:
                        print('       per run missing ' + ', '.join(
                            f'{r["missing"]:.0f}' for r in runs) + '; p99 ' + ', '.join(
                            f'{r["p99"]:.3f}' for r in runs))
        if args.only != 'realtime':
            print(f'\nlockstep at 10 kHz, {lock_seconds:g} s measured per run after 3 s '
                  'warm-up; steps/s = samples per wall second')
            print(f'{"variant":<15} {"steps/s":>8} {"sim %":>6} {"ctrl %":>6} '
                  f'{"composed %":>10} {"load":>5}')
            for variant in LOCKSTEP_CASES:
                runs = []
                for _ in range(args.repeats):
                    try:
                        runs.append(lockstep_run(monitor, start, lock_seconds, variant))
                    except RuntimeError as error:
                        print(f'  {variant}: {error}'.splitlines()[0])
                if runs:
                    print(f'{variant:<15} {med(runs, "steps_per_s"):8.0f} '
                          f'{med(runs, "sim_cpu"):6.0f} {med(runs, "ctrl_cpu"):6.0f} '
                          f'{med(runs, "composed_cpu"):10.0f} {os.getloadavg()[0]:5.2f}',
                          flush=True)
                    if args.repeats > 1:
                        print('       per run ' + ', '.join(
                            f'{r["steps_per_s"]:.0f}' for r in runs))
    finally:
        monitor.close()
    print(f'\ntargets (issue 3): 2 kHz free-running, no missed samples, p99 <= 0.5 ms; '
          f'lockstep >= 2000 steps/s. End: {load_text()}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
