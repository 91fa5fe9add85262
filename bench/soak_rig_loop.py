"""A long run of iso_rig against the light timing target: memory of both processes, and
whether the loop keeps its deadlines for minutes, not seconds.

    source env.sh && export ROS_DOMAIN_ID=<a free domain>
    python bench/soak_rig_loop.py --rate-hz 5000 --minutes 10 [--json FILE]

iso_rig (its loop in a process of its own) at the rate against bench/timing_target.py
(constant frames on an absolute schedule, no plant). Every --every-s the resident memory
(VmRSS) of the ROS process and of the loop process is read from /proc; at the end the
target's figures (within_period, watchdog trips, its own send lateness). Prints the RSS of
each process at the first sample after the warm-up and at the end, their growth, and the
target's figures; --json writes them with every RSS sample.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import tempfile
import threading
import time
from pathlib import Path

from bench_rig_loop import executable, light_figures, rig_params, run_light_target, wait_port
from iso_controller.core.loop_process import RECORDS_CAPACITY
from iso_plant_sim.processes import NodeProcess


def rss_mb(pid: int) -> float:
    """Resident memory of process pid, MB (VmRSS)."""
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1]) / 1024.0
    return float('nan')


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--rate-hz', type=float, default=5000.0)
    p.add_argument('--minutes', type=float, default=10.0)
    p.add_argument('--every-s', type=float, default=10.0)
    p.add_argument('--warmup-s', type=float, default=None,
                   help='RSS growth is counted from the first sample after this (default: '
                        '30 s, or 1.5 passes of the record ring, whichever is longer: the '
                        "ring's pages count once written, in both processes)")
    p.add_argument('--json', help='write the figures here')
    args = p.parse_args(argv)
    work = Path(tempfile.mkdtemp(prefix='soak_rig_loop_'))
    if args.warmup_s is None:
        args.warmup_s = max(30.0, 1.5 * RECORDS_CAPACITY / args.rate_hz)
    seconds = 60.0 * args.minutes
    params, _ = rig_params(work, args.rate_hz, watchdog_samples=20)
    rig = NodeProcess([executable('iso_daq_bridge', 'iso_rig'), '--ros-args', '--params-file',
                       str(params)], work / 'rig.log', name='iso_rig')
    samples = []
    try:
        port = wait_port(rig, timeout=60.0)
        loop_pid = int(re.search(r'the loop runs in process (\d+)', rig.output()).group(1))
        stats = {}
        target = threading.Thread(target=lambda: stats.update(
            figures=run_light_target(work, port, args.rate_hz, seconds)))
        target.start()
        start = time.monotonic()
        while target.is_alive():
            samples.append({'t_s': time.monotonic() - start, 'host_mb': rss_mb(rig.pid),
                            'loop_mb': rss_mb(loop_pid)})
            target.join(args.every_s)
    finally:
        rig.stop()
    after = [s for s in samples if s['t_s'] >= args.warmup_s] or samples
    first, last = after[0], after[-1]
    result = {'rate_hz': args.rate_hz, 'minutes': args.minutes,
              'load_average': list(os.getloadavg()), **light_figures(stats.get('figures')),
              'host_rss_mb': [first['host_mb'], last['host_mb']],
              'loop_rss_mb': [first['loop_mb'], last['loop_mb']],
              'host_growth_mb': last['host_mb'] - first['host_mb'],
              'loop_growth_mb': last['loop_mb'] - first['loop_mb'], 'rss': samples}
    print(f"{args.rate_hz:g} Hz for {args.minutes:g} min: within_period "
          f"{result['within_period']:.4f}, watchdog trips {result['watchdog_trips']}, target's "
          f"send p99 {result.get('target_schedule_p99_us')} us")
    print(f"RSS from {first['t_s']:.0f} s to {last['t_s']:.0f} s: ROS process "
          f"{first['host_mb']:.1f} -> {last['host_mb']:.1f} MB "
          f"({result['host_growth_mb']:+.1f}), loop process {first['loop_mb']:.1f} -> "
          f"{last['loop_mb']:.1f} MB ({result['loop_growth_mb']:+.1f}); load "
          f"{result['load_average'][0]:.2f}")
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
