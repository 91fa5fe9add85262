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
Nothing asserted; test/test_long_run_short.py runs long_run() for 25 s and asserts on it.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_loop import (CONFIG, Monitor, bench_process, cpu_seconds, executable, load_text,  # noqa: E402
                        read_summary, rss_mb, summary_file, wait_for_output)

RATE_HZ = 1000.0            # config/sim_realtime.yaml


class CommandProbe:
    """Arrival time (CLOCK_REALTIME ns) of each ActuatorCommand against its sample stamp."""

    def __init__(self, node, capacity):
        from iso_controller import topics
        from iso_interfaces.msg import ActuatorCommand
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        self.stamp_ns = np.zeros(capacity, dtype=np.int64)
        self.recv_ns = np.zeros(capacity, dtype=np.int64)
        self.count = 0
        qos = QoSProfile(depth=topics.SAMPLE_QUEUE_DEPTH,
                         reliability=ReliabilityPolicy.RELIABLE)
        node.create_subscription(ActuatorCommand, topics.ACTUATOR_COMMAND_TOPIC,
                                 self._on_command, qos)

    def _on_command(self, msg):
        i = self.count
        if i < self.stamp_ns.size:
            self.recv_ns[i] = time.time_ns()
            self.stamp_ns[i] = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            self.count = i + 1

    def latency_ms(self, t0_ns, t1_ns):
        """Latencies (ms) of the commands for samples stamped in [t0_ns, t1_ns)."""
        s, r = self.stamp_ns[:self.count], self.recv_ns[:self.count]
        keep = (s >= t0_ns) & (s < t1_ns)
        return (r[keep] - s[keep]) / 1e6


def long_run(start, exes, seconds, monitor, warmup=5.0, force_limit=50.0, probe=None,
             block_s=None, progress=None):
    """Run the free-running loop for `seconds` and return its figures (a dict).

    start(cmd, name) starts a process and returns an object with pid, poll(), output(),
    stop() (bench_loop.bench_process, or the tests' ros_process fixture); exes = {'sim': path,
    'controller': path}; monitor = bench_loop.Monitor; probe = CommandProbe or None.
    """
    if block_s is None:
        block_s = 60.0 if seconds >= 120 else seconds / 3.0
    controller = start([exes['controller'], '--ros-args', '--params-file',
                        CONFIG / 'sim_realtime.yaml',
                        '-p', f'force_limit_n:={float(force_limit)!r}'], 'iso_controller_node')
    wait_for_output(controller, 'control of rig')
    summary = summary_file()
    sim = start([exes['sim'], '--ros-args', '--params-file', CONFIG / 'sim_realtime.yaml',
                 '-p', f'duration_s:={float(seconds)!r}',
                 '-p', 'wait_for_subscribers:=1', '-p', f'summary_file:={summary}'],
                'iso_plant_sim')
    wait_for_output(sim, 'realtime simulation')
    memory = []            # (s since the first sample, sim MB, controller MB)
    cpu0 = {}
    state = {'first': None, 'next_rss': 0.0, 'alive_at_end': None}

    def tick():
        now = time.monotonic()
        if state['first'] is None:
            if not monitor.sim_diags:
                return sim.poll() is None
            # the first diagnostics message comes 1 s into the sampling
            state['first'] = monitor.sim_diags[0][0] - monitor.sim_diags[0][1]['sample'] / RATE_HZ
        if now >= state['next_rss']:
            state['next_rss'] = now + 1.0
            s, c = rss_mb(sim.pid), rss_mb(controller.pid)
            if s is not None and c is not None and sim.poll() is None:
                memory.append((now - state['first'], s, c))
                state['alive_at_end'] = controller.poll() is None
                if not cpu0 and now - state['first'] >= warmup:
                    cpu0.update(t=now, sim=cpu_seconds(sim.pid), ctrl=cpu_seconds(controller.pid))
                if cpu0:
                    cpu0.update(t1=now, sim1=cpu_seconds(sim.pid) or cpu0['sim'],
                                ctrl1=cpu_seconds(controller.pid) or cpu0['ctrl'])
                if progress is not None:
                    progress(memory[-1])
        return sim.poll() is None

    monitor.spin_for(seconds + 90.0, tick, period=0.1)
    monitor.spin_for(0.5)
    controller_alive = controller.poll() is None
    sim_rc = sim.poll()
    sim_log = sim.output()
    sim.stop()
    controller.stop()
    done = read_summary(summary)
    if done is None or not memory:
        raise RuntimeError(f'long run incomplete (simulator exit {sim_rc}):\n{sim_log[-3000:]}')

    mem = np.array(memory)
    after_warmup = mem[np.searchsorted(mem[:, 0], warmup)] if mem[-1, 0] >= warmup else mem[0]
    diags = [(t - state['first'], v) for t, v in monitor.sim_diags]
    blocks = []
    edges = np.arange(0.0, seconds + 1e-9, block_s)
    if edges[-1] < seconds - 1e-6:
        edges = np.append(edges, seconds)
    prev = {'missing': 0.0, 'late': 0.0}
    # the stamps are start + n / rate (CLOCK_REALTIME); the smallest answered is ~sample 0
    origin_ns = int(probe.stamp_ns[:probe.count].min()) if probe is not None and probe.count \
        else 0
    for b0, b1 in zip(edges[:-1], edges[1:]):
        inside = [v for _, v in diags if b0 * RATE_HZ < v['sample'] <= b1 * RATE_HZ + 1]
        last = inside[-1] if inside else None
        if b1 >= seconds - 1e-6:                  # the run's end: the done line's figures
            last = {**(last or {}), **{k: v for k, v in done.items()},
                    'latency_p50_ms': done.get('latency_p50_ms', float('nan')),
                    'latency_p99_ms': done.get('latency_p99_ms', float('nan'))}
        block = {'t0': b0, 't1': b1}
        if last is not None:
            block.update(p50=last.get('latency_p50_ms', float('nan')),
                         p99=last.get('latency_p99_ms', float('nan')),
                         missing=last['missing'] - prev['missing'],
                         late=last['late'] - prev['late'])
            prev = {'missing': last['missing'], 'late': last['late']}
        m = mem[(mem[:, 0] > b0) & (mem[:, 0] <= b1)]
        if m.size:
            block.update(rss_sim=m[-1, 1], rss_ctrl=m[-1, 2])
        if probe is not None and probe.count:
            lat = probe.latency_ms(origin_ns + int(b0 * 1e9), origin_ns + int(b1 * 1e9))
            if lat.size:
                block.update(probe_p50=float(np.median(lat)),
                             probe_p99=float(np.percentile(lat, 99)), probe_n=int(lat.size))
        blocks.append(block)
    wall = cpu0.get('t1', 0) - cpu0.get('t', 0)
    return {
        'seconds': seconds, 'warmup': warmup, 'force_limit': force_limit, 'done': done,
        'expected_samples': int(round(seconds * RATE_HZ)),
        'rss_warmup': {'sim': after_warmup[1], 'controller': after_warmup[2]},
        'rss_end': {'sim': mem[-1, 1], 'controller': mem[-1, 2]},
        'rss_growth': {'sim': mem[-1, 1] - after_warmup[1],
                       'controller': mem[-1, 2] - after_warmup[2]},
        'memory': mem, 'blocks': blocks,
        'cpu': {'sim': 100 * (cpu0['sim1'] - cpu0['sim']) / wall,
                'controller': 100 * (cpu0['ctrl1'] - cpu0['ctrl']) / wall} if wall > 0 else {},
        'sim_exit': sim_rc, 'controller_alive': controller_alive,
        'controller_alive_at_last_sample': state['alive_at_end'],
    }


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
