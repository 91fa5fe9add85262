"""Long free-running run (issue 6): memory and latency of the closed loop over minutes.

    python bench/bench_long_run.py [--minutes 10 | --seconds S] [--force-limit 50]
                                   [--probe]

Run after `source env.sh` with ROS_DOMAIN_ID set to a free domain. iso_plant_sim and
iso_controller_node as separate processes with config/sim_realtime.yaml (realtime clock,
1 kHz, controller on sensor_frame, loop_delay_samples 1), the controller force-limited
(--force-limit, default 50 N) so that a burst of late commands cannot make the loop
diverge (the figures are about the transport and the processes, not the law).

Reported:
  * VmRSS (/proc/<pid>/status) of each process, sampled every second: the value after the
    warm-up (5 s), at the end, and the growth (end minus warm-up), per block and in total;
  * per block (a minute; a third of the run if it is shorter than 2 minutes): the
    simulator's sample-to-command latency p50/p99 from its /diagnostics at the block's end
    (its window is the last 20 000 samples, 20 s at 1 kHz), and the missing and late
    samples in the block;
  * with --probe, also the latency seen by a subscriber on actuator_command in this
    process (sample stamp -> arrival here) per block, exact per-block windows; it adds a
    third process's work per sample, so it is off by default;
  * the totals of the simulator's `done:` line: published, missing, late, watchdog trips.
Nothing asserted; long_run() is test/helpers/run_harness.py's, and
test/test_long_run_short.py runs it for 25 s and asserts on it.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path


sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / 'test' / 'helpers'))
from bench_loop import bench_process, executable  # noqa: E402
from run_harness import RATE_HZ, CommandProbe, Monitor, load_text, long_run  # noqa: E402

def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--minutes', type=float, default=10.0)
    parser.add_argument('--seconds', type=float, default=None, help='overrides --minutes')
    parser.add_argument('--warmup', type=float, default=5.0)
    parser.add_argument('--force-limit', type=float, default=50.0,
                        help='controller force_limit_n, N (0: none; the loop may diverge)')
    parser.add_argument('--probe', action='store_true',
                        help='also measure latency at a subscriber on actuator_command here')
    args = parser.parse_args()
    seconds = args.seconds if args.seconds is not None else args.minutes * 60.0
    print(f'bench_long_run: {seconds:g} s free-running at {RATE_HZ:g} Hz '
          f'(config/sim_realtime.yaml: isotropic, input frame, loop_delay_samples 1), '
          f'controller force_limit_n {args.force_limit:g} N; '
          f'ROS_DOMAIN_ID={os.environ.get("ROS_DOMAIN_ID", "0 (unset)")}')
    print(f'  uptime: {subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()}')
    log_dir = Path(tempfile.mkdtemp(prefix='bench_long_run-'))
    monitor = Monitor('long_run_bench', events_executor=args.probe)
    probe = CommandProbe(monitor.node, int(seconds * RATE_HZ) + 10000) if args.probe else None
    exes = {'sim': executable('iso_plant_sim'), 'controller': executable('iso_controller_node')}
    loads = []

    def progress(sample):
        t = sample[0]
        if not loads or t - loads[-1][0] >= 60.0:
            loads.append((t, os.getloadavg()[0]))
    try:
        result = long_run(lambda cmd, name: bench_process(cmd, name, log_dir), exes, seconds,
                          monitor, warmup=args.warmup, force_limit=args.force_limit,
                          probe=probe, progress=progress)
    finally:
        monitor.close()
    d = result['done']
    print(f'\n{"block s":>11} {"p50 ms":>7} {"p99 ms":>7} {"missing":>8} {"late":>6} '
          f'{"sim MB":>7} {"ctrl MB":>7}' + (f' {"probe p50":>9} {"p99":>7}' if args.probe else ''))
    for b in result['blocks']:
        line = (f'{b["t0"]:5.0f}-{b["t1"]:<5.0f} {b.get("p50", float("nan")):7.3f} '
                f'{b.get("p99", float("nan")):7.3f} {b.get("missing", float("nan")):8.0f} '
                f'{b.get("late", float("nan")):6.0f} {b.get("rss_sim", float("nan")):7.1f} '
                f'{b.get("rss_ctrl", float("nan")):7.1f}')
        if args.probe:
            line += (f' {b.get("probe_p50", float("nan")):9.3f}'
                     f' {b.get("probe_p99", float("nan")):7.3f}')
        print(line)
    g, w, e = result['rss_growth'], result['rss_warmup'], result['rss_end']
    print(f'\nRSS after {args.warmup:g} s warm-up -> end (growth): simulator {w["sim"]:.1f} -> '
          f'{e["sim"]:.1f} MB ({g["sim"]:+.2f}), controller {w["controller"]:.1f} -> '
          f'{e["controller"]:.1f} MB ({g["controller"]:+.2f})')
    cpu = result['cpu']
    if cpu:
        print(f'CPU after warm-up: simulator {cpu["sim"]:.0f} %, controller '
              f'{cpu["controller"]:.0f} % of one core')
    print(f'simulator done: {d["samples"]:.0f} samples (expected {result["expected_samples"]}), '
          f'published {d["published"]:.0f}, missing {d["missing"]:.0f}, late {d["late"]:.0f}, '
          f'watchdog trips {d.get("watchdog_trips", 0):.0f}, bad commands '
          f'{d.get("bad_commands", 0):.0f}; latency (last 20 000 samples) p50 '
          f'{d.get("latency_p50_ms", float("nan"))} ms, p99 {d.get("latency_p99_ms", float("nan"))}'
          f' ms, max (whole run) {d.get("latency_max_ms", float("nan"))} ms')
    print(f'controller alive at the end: {result["controller_alive"]}; load per minute: '
          + ', '.join(f'{load:.2f}' for _, load in loads) + f'; end: {load_text()}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
