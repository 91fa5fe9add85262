"""The rig's free-running loop, in-process against the two-process topic path, in one run.

    source env.sh && export ROS_DOMAIN_ID=<a free domain>
    python bench/bench_rig_loop.py --rates 1000 2000 5000 10000 --seconds 20 --json FILE

Per rate and path, a free-running target at that rate on 127.0.0.1 and the paper's design
(eta 0.5, corner 5 Hz, zeta 1, loop_delay_samples 1):

  in_process        iso_rig (the bridge and the controller in one ROS process, the loop in
                    a process of its own: loop.process) against iso_rig_emulator (its own
                    absolute schedule, the exact plant, a watchdog of 20 samples)
  in_process_light  iso_rig against bench/timing_target.py: constant frames, no plant, so
                    the figures are the loop's; stopped (SIGSTOP, both processes) for
                    100 ms half-way, and recovery_samples counts the ticks from SIGCONT to
                    the first answer within the period again
  thread_light      the same with loop.process false (the loop in a thread of the ROS
                    process)
  loop_alone        in_process_light with iso_rig's ROS process stopped (SIGSTOP) for the
                    run and its loop process left running: what the ROS side's own work
                    costs the loop and the target on this machine (no stop half-way)
  reference         bench/reference_loop.py (UDP in, a 30-state law step, UDP out, no ROS)
                    against the same light target: this machine's limit, in the same run
  reference+Nus     the same loop spinning N us more per answered frame
                    (--reference-extra-us N ...): what a loop that much costlier reaches
  topics            iso_daq_bridge (no standard topics) + iso_controller_node (input frame),
                    two processes over DDS, against the emulator

Figures (the first second, start-up and bias window, excluded):
  within_period  fraction of the target's samples whose command arrived before its next
                 tick (the target's count)
  p50_us, p99_us arrival of the frame (kernel stamp) to the command sent, in the process
                 that answers it (iso_rig's loop; the bridge's latency log for topics)
  missed         the target's samples with no answer by the next tick
  watchdog_trips the target's watchdog trips (20 samples without a fresh command)
The light target's rows add its own send lateness (target_schedule_p50_us, _p99_us),
`answered` (any answer at all, on time or not) and, for iso_rig, `cpu`: the share of one core
its ROS host, its loop process and the target each took over the run (2 cores: 2.0 in
all). The in-process 10 kHz run is recorded with iso_record and its per-mode eta, corner
and zeta are identified from the bag (a repeating modal sweep of period --period-s). A
lockstep row (path in_process_lockstep) gives iso_sim_rig's lockstep steps per second at
10 kHz.

--loop-slice-s S asks the scheduler for that slice for iso_rig's loop and the reference
loop (loop.slice_s); the light target always asks for 100 us (it stands for hardware).
--neighbour-burst-ms B runs every row beside a process that computes B ms in every 10 ms,
as other work on a rig PC would.

Prints a table and, with --json, writes {"load_average": [...], "runs": [...]}.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import signal
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from iso_plant_sim.processes import NodeProcess


def executable(package, name):
    from ament_index_python.packages import get_package_prefix
    return str(Path(get_package_prefix(package)) / 'lib' / package / name)


def controller_parameters(rate):
    return {'sample_rate_hz': float(rate), 'loop_delay_samples': 1,
            'lowpass_hz': float(min(600.0, 0.3 * rate))}


def excitation_file(path, period_s):
    from iso_controller.core.identify import modal_sweep
    from iso_controller.core.mechanism import mechanism_model
    from iso_controller.core.rig import default_rig
    sweep = modal_sweep(mechanism_model(default_rig()), period_s, end_hz=100.0)
    path.write_text(yaml.safe_dump({axis: {
        'kind': spec.kind, 'amplitude': spec.amplitude, 'start_hz': spec.start_hz,
        'end_hz': spec.end_hz, 'duration_s': spec.duration_s} for axis, spec in sweep.items()}))
    return path


def wait_port(proc, timeout=20.0):
    proc.wait_for_output('iso_daq_bridge ready', timeout)
    from iso_daq_bridge.bridge_node import READY_LINE
    found = READY_LINE.search(proc.output())
    return int(found.group(1))


def target_figures(stats, rate):
    if stats is None:
        return {'within_period': float('nan'), 'missed': -1, 'watchdog_trips': -1,
                'target_samples': 0, 'completed': False}
    return {'within_period': stats['answered_within_period'] / max(stats['samples'], 1),
            'missed': stats['missing'], 'watchdog_trips': stats['watchdog_trips'],
            'target_samples': stats['samples'],
            'schedule_error_us': stats['schedule_error_us'],
            'round_trip_us': stats['round_trip_us']}


def run_emulator(work, port, rate, seconds, excitation):
    stats = work / 'emulator.json'
    emulator = NodeProcess([executable('iso_daq_bridge', 'iso_rig_emulator'), '--mode',
                            'realtime', '--rate-hz', str(rate), '--bridge-port', str(port),
                            '--samples', str(int(seconds * rate)), '--excitation-file',
                            str(excitation), '--stats-json', str(stats)],
                           work / 'emulator.log', name='emulator')
    try:
        emulator.popen.wait(timeout=2 * seconds + 30)
    except Exception:  # noqa: BLE001 - a target that cannot keep its schedule: stop it
        emulator.stop(timeout=10)
    if not stats.exists():
        return None
    return json.loads(stats.read_text())


def rig_params(work, rate, busy_poll_s=None, slice_s=1e-4, **bridge):
    """iso_rig's parameter file in `work` (loop.busy_poll_s one period by default);
    returns (params file, the loop summary file it asks for)."""
    summary = work / 'rig.json'
    params = work / 'rig.yaml'
    params.write_text(yaml.safe_dump({
        'iso_controller': {'ros__parameters': controller_parameters(rate)},
        'iso_daq_bridge': {'ros__parameters': {
            'sample_rate_hz': float(rate), 'udp_port': 0, 'bias_window_samples': int(rate / 10),
            'loop.busy_poll_s': busy_poll_s if busy_poll_s is not None else 1.0 / rate,
            'loop.slice_s': float(slice_s),
            'loop.summary_file': str(summary), **bridge}}}))
    return params, summary


def run_in_process(work, rate, seconds, excitation, record, period_s, busy_poll_s=None,
                   slice_s=1e-4):
    params, summary = rig_params(work, rate, busy_poll_s, slice_s)
    rig = NodeProcess([executable('iso_daq_bridge', 'iso_rig'), '--ros-args', '--params-file',
                       str(params)], work / 'rig.log', name='iso_rig')
    recorder = None
    try:
        port = wait_port(rig)
        if record:
            recorder = NodeProcess([executable('iso_bags', 'iso_record'), str(work / 'bag'),
                                    '--rescan-s', '0.2'], work / 'record.log', name='record')
            recorder.wait_for_output('subscribed /actuator_command_batch', 30)
            time.sleep(1.5)
        stats = run_emulator(work, port, rate, seconds, excitation)
        time.sleep(0.3)
    finally:
        rig.stop()
        if recorder is not None:
            recorder.stop(timeout=60)
    loop = json.loads(summary.read_text())
    row = {'path': 'in_process', 'rate_hz': rate, **target_figures(stats, rate),
           'p50_us': loop['latency_us']['p50'], 'p99_us': loop['latency_us']['p99'],
           'loop': {k: loop[k] for k in ('samples', 'answered', 'within_period', 'missed',
                                         'faults', 'records_lost')}}
    if record:
        row['modes'] = identify_from_bag(work / 'bag', rate, period_s)
    return row


BENCH = Path(__file__).resolve().parent


def group_cpu_s(pgid: int) -> dict:
    """CPU seconds (user + system) of each live process in process group `pgid`, by its
    role: 'loop' (a loop process), 'host' (the rest)."""
    tick = os.sysconf('SC_CLK_TCK')
    spent = {'loop': 0.0, 'host': 0.0}
    for entry in os.listdir('/proc'):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f'/proc/{entry}/stat').read_text()
            cmdline = Path(f'/proc/{entry}/cmdline').read_bytes()
        except OSError:
            continue
        fields = stat[stat.rindex(')') + 2:].split()     # after "pid (comm) "
        if int(fields[2]) != pgid:                       # field 5: the process group
            continue
        role = 'loop' if b'loop_process' in cmdline else 'host'
        spent[role] += (int(fields[11]) + int(fields[12])) / tick    # utime, stime
    return spent


def run_light_target(work, port, rate, seconds, stop_pid=None, cpu_of=None):
    """bench/timing_target.py against the loop on `port`; its figures, or None. With
    cpu_of (a process group), the figures add 'cpu': the share of one core each of its
    processes and the target took over the run."""
    out = work / 'target.json'
    cmd = [sys.executable, str(BENCH / 'timing_target.py'), '--port', str(port), '--rate-hz',
           str(rate), '--seconds', str(seconds), '--json', str(out)]
    if stop_pid is not None:
        cmd += ['--stop-pid', str(stop_pid), '--stop-at-s', str(seconds / 2), '--stop-ms', '100']
    before = group_cpu_s(cpu_of) if cpu_of else None
    reaped = resource.getrusage(resource.RUSAGE_CHILDREN)   # the target's, once it is reaped
    start = time.monotonic()
    target = NodeProcess(cmd, work / 'target.log', name='timing_target')
    try:
        target.popen.wait(timeout=2 * seconds + 30)
    except Exception:  # noqa: BLE001 - a target that cannot finish: stop it
        target.stop(timeout=10)
    stats = json.loads(out.read_text()) if out.exists() else None
    if stats is not None and before is not None:
        wall = time.monotonic() - start
        after = group_cpu_s(cpu_of)
        stats['cpu'] = {role: round((after[role] - before[role]) / wall, 3) for role in after}
        usage = resource.getrusage(resource.RUSAGE_CHILDREN)
        stats['cpu']['target'] = round((usage.ru_utime + usage.ru_stime - reaped.ru_utime
                                        - reaped.ru_stime) / wall, 3)
    return stats


def light_figures(stats):
    if stats is None:
        return {'within_period': float('nan'), 'missed': -1, 'watchdog_trips': -1,
                'completed': False}
    return {'within_period': stats['within_period'], 'answered': stats['answered'],
            'missed': stats['missed'], 'watchdog_trips': stats['watchdog'],
            'p50_us': stats['p50_us'], 'p99_us': stats['p99_us'],
            'target_schedule_p50_us': stats['schedule_p50_us'],
            'target_schedule_p99_us': stats['schedule_p99_us'],
            'recovery_samples': stats.get('recovery_samples'),
            **({'cpu': stats['cpu']} if 'cpu' in stats else {})}


def run_in_process_light(work, rate, seconds, busy_poll_s=None, path='in_process_light',
                         slice_s=1e-4):
    params, summary = rig_params(work, rate, busy_poll_s, slice_s, watchdog_samples=20,
                                 **{'loop.process': path != 'thread_light'})
    rig = NodeProcess([executable('iso_daq_bridge', 'iso_rig'), '--ros-args', '--params-file',
                       str(params)], work / 'rig.log', name='iso_rig')
    host_stopped = False
    try:
        port = wait_port(rig)
        time.sleep(1.0)
        if path == 'loop_alone':
            # the ROS host stopped, its loop process left running: what the host's own work
            # (draining, publishing, status) costs the loop and the target on this machine
            os.kill(rig.popen.pid, signal.SIGSTOP)
            host_stopped = True
            stats = run_light_target(work, port, rate, seconds, cpu_of=rig.popen.pid)
        else:
            stats = run_light_target(work, port, rate, seconds, stop_pid=rig.popen.pid,
                                     cpu_of=rig.popen.pid)
    finally:
        if host_stopped:
            os.kill(rig.popen.pid, signal.SIGCONT)
        rig.stop()
    row = {'path': path, 'rate_hz': rate, **light_figures(stats)}
    if summary.exists():
        loop = json.loads(summary.read_text())
        row['loop'] = {k: loop[k] for k in ('samples', 'answered', 'within_period', 'missed',
                                            'faults', 'records_lost')}
    return row


def run_reference(work, rate, seconds, busy_poll_s=None, extra_us=0.0, slice_s=1e-4):
    loop = NodeProcess([sys.executable, str(BENCH / 'reference_loop.py'), '--busy-poll-s',
                        str(busy_poll_s if busy_poll_s is not None else 1.0 / rate),
                        '--extra-us', str(extra_us), '--slice-us', str(slice_s * 1e6)],
                       work / 'reference.log', name='reference_loop')
    try:
        loop.wait_for_output('reference_loop ready', 20)
        port = int(loop.output().split('port ')[1].split()[0])
        stats = run_light_target(work, port, rate, seconds)
    finally:
        loop.stop()
    return {'path': 'reference' if not extra_us else f'reference+{extra_us:g}us',
            'rate_hz': rate, **light_figures(stats)}


#: A neighbour that computes in bursts (--neighbour-burst-ms): a pure-Python spin of B ms
#: every 10 ms, as another program on the rig PC would.
NEIGHBOUR = ('import sys, time\nburst = float(sys.argv[1]) / 1e3\n'
             'while True:\n    t = time.perf_counter()\n'
             '    while time.perf_counter() - t < burst:\n        pass\n'
             '    time.sleep(max(0.0, 0.01 - burst))\n')


def identify_from_bag(bag, rate, period_s):
    from iso_bags import open_bag, read_sensor_frames
    from iso_controller.core.identify import identify_modes, periodic_modal_transmissibility
    from iso_controller.core.mechanism import mechanism_model
    from iso_controller.core.rig import default_rig
    from iso_controller.core.settings import ControllerSettings
    with open_bag(bag) as session:
        frames = read_sensor_frames(session)
    index = np.asarray(frames.sample_index, dtype=np.int64)
    period = int(round(period_s * rate))
    # the last contiguous run of whole periods, aligned to the sweep's start
    breaks = np.flatnonzero(np.diff(index) != 1)
    start = breaks[-1] + 1 if breaks.size else 0
    first = start + (-index[start]) % period
    periods = (len(index) - first) // period - 1        # skip one period of settling
    if periods < 1:
        return None
    keep = slice(len(index) - periods * period, len(index))
    model = mechanism_model(default_rig())
    f, modal = periodic_modal_transmissibility(model, frames.base_accel[keep],
                                               frames.payload_accel[keep], rate, period)
    found = identify_modes(model, f, modal, ControllerSettings(**controller_parameters(rate)),
                           band_hz=(1.0, 20.0))
    return [{'eta': float(m.eta), 'corner_hz': float(m.corner_hz),
             'zeta': float(m.damping_ratio)} for m in found.modes]


def run_topics(work, rate, seconds, excitation):
    latency_log = work / 'bridge_latency.npz'
    bridge = NodeProcess([executable('iso_daq_bridge', 'iso_daq_bridge'), '--ros-args',
                          '-p', f'sample_rate_hz:={float(rate)}', '-p', 'udp_port:=0',
                          '-p', 'publish_standard_topics:=false',
                          '-p', f'bias_window_samples:={int(rate / 10)}',
                          '-p', f'latency_log_file:={latency_log}'],
                         work / 'bridge.log', name='bridge')
    params = work / 'controller.yaml'
    params.write_text(yaml.safe_dump({'iso_controller': {'ros__parameters': {
        **controller_parameters(rate), 'input': 'frame'}}}))
    controller = NodeProcess([executable('iso_controller', 'iso_controller_node'),
                              '--ros-args', '--params-file', str(params)],
                             work / 'controller.log', name='controller')
    try:
        port = wait_port(bridge)
        controller.wait_for_output('isotropic control', 20)
        time.sleep(1.5)
        stats = run_emulator(work, port, rate, seconds, excitation)
    finally:
        controller.stop()
        bridge.stop()
    row = {'path': 'topics', 'rate_hz': rate, **target_figures(stats, rate),
           'p50_us': None, 'p99_us': None}
    if latency_log.exists():
        log = np.load(latency_log)
        arrival = dict(zip(log['sensor_sequence'].tolist(), log['sensor_arrival_ns'].tolist()))
        skip = int(rate)
        lat = [sent - arrival[seq] for seq, sent in
               zip(log['command_sequence'].tolist(), log['command_sent_ns'].tolist())
               if seq in arrival and seq >= skip]
        if lat:
            row['p50_us'], row['p99_us'] = (float(v) / 1e3 for v in np.percentile(lat, [50, 99]))
    return row


def run_lockstep(work, seconds):
    summary = work / 'sim.json'
    params = work / 'sim.yaml'
    params.write_text(yaml.safe_dump({
        'iso_plant_sim': {'ros__parameters': {
            'sample_rate_hz': 10000.0, 'clock_mode': 'lockstep', 'duration_s': float(seconds),
            'excitation.z.kind': 'sweep', 'excitation.z.amplitude': 0.1,
            'loop.summary_file': str(summary)}},
        'iso_controller': {'ros__parameters': {'sample_rate_hz': 10000.0}}}))
    sim = NodeProcess([executable('iso_plant_sim', 'iso_sim_rig'), '--ros-args',
                       '--params-file', str(params)], work / 'sim.log', name='iso_sim_rig')
    sim.popen.wait(timeout=seconds * 20 + 60)
    loop = json.loads(summary.read_text())
    return {'path': 'in_process_lockstep', 'rate_hz': 10000.0,
            'steps_per_s': loop['samples'] / loop['elapsed_s']}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--rates', type=float, nargs='+', default=[1000, 2000, 5000, 10000])
    p.add_argument('--seconds', type=float, default=20.0)
    p.add_argument('--paths', nargs='+', default=['in_process', 'in_process_light', 'reference',
                                                  'topics'],
                   choices=['in_process', 'in_process_light', 'thread_light', 'loop_alone',
                            'reference', 'topics'])
    p.add_argument('--period-s', type=float, default=1.0, help='modal sweep period')
    p.add_argument('--lockstep-seconds', type=float, default=5.0)
    p.add_argument('--json', help='write the figures here')
    p.add_argument('--keep', help='keep the logs and bags in this folder')
    p.add_argument('--busy-poll-s', type=float, default=None,
                   help="iso_rig's loop.busy_poll_s (default: one sample period)")
    p.add_argument('--reference-extra-us', type=float, nargs='*', default=[],
                   help='more reference rows, each with this much more work per answered '
                        'frame (us): what per-frame cost a loop can afford at each rate here')
    p.add_argument('--loop-slice-s', type=float, default=1e-4,
                   help="iso_rig's loop.slice_s (its default, 1e-4), and the same slice for "
                        "the reference loop (0: the kernel's)")
    p.add_argument('--neighbour-burst-ms', type=float, default=0.0,
                   help='run every row beside a process that computes this long '
                        'every 10 ms (0: none)')
    args = p.parse_args(argv)
    root = Path(args.keep or tempfile.mkdtemp(prefix='bench_rig_loop_'))
    root.mkdir(parents=True, exist_ok=True)
    excitation = excitation_file(root / 'excitation.yaml', args.period_s)
    result = {'load_average': [list(os.getloadavg())], 'runs': []}
    print(f"{'path':<20} {'rate':>6} {'within':>8} {'p50 us':>8} {'p99 us':>8} "
          f"{'missed':>7} {'wdog':>5} {'recover':>7} {'tgt p99':>7}  load")
    neighbour = None
    if args.neighbour_burst_ms:
        neighbour = NodeProcess([sys.executable, '-c', NEIGHBOUR, str(args.neighbour_burst_ms)],
                                root / 'neighbour.log', name='neighbour')
        result['neighbour_burst_ms'] = args.neighbour_burst_ms
    try:
        _rows(args, root, excitation, result)
    finally:
        if neighbour is not None:
            neighbour.stop()
    if args.lockstep_seconds:
        work = root / 'lockstep'
        work.mkdir(exist_ok=True)
        row = run_lockstep(work, args.lockstep_seconds)
        result['runs'].append(row)
        print(f"in_process_lockstep 10000 Hz: {row['steps_per_s']:.0f} steps/s")
    result['load_average'].append(list(os.getloadavg()))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1))
    if not args.keep:
        shutil.rmtree(root, ignore_errors=True)


def _rows(args, root, excitation, result) -> None:
    paths = list(args.paths) + [f'reference+{us:g}us' for us in args.reference_extra_us]
    for rate in args.rates:
        for path in paths:
            work = root / f'{path}_{int(rate)}'
            work.mkdir(parents=True, exist_ok=True)
            if path == 'in_process':
                row = run_in_process(work, rate, args.seconds, excitation,
                                     record=rate >= 10000, period_s=args.period_s,
                                     busy_poll_s=args.busy_poll_s, slice_s=args.loop_slice_s)
            elif path in ('in_process_light', 'thread_light', 'loop_alone'):
                row = run_in_process_light(work, rate, args.seconds, args.busy_poll_s, path,
                                           slice_s=args.loop_slice_s)
            elif path == 'reference':
                row = run_reference(work, rate, args.seconds, args.busy_poll_s,
                                    slice_s=args.loop_slice_s)
            elif path.startswith('reference+'):
                row = run_reference(work, rate, args.seconds, args.busy_poll_s,
                                    float(path[len('reference+'):-2]), args.loop_slice_s)
            else:
                row = run_topics(work, rate, args.seconds, excitation)
            row['load_average'] = list(os.getloadavg())
            result['runs'].append(row)
            fmt = (lambda v: f'{v:8.0f}' if v is not None else '       -')
            fmt7 = (lambda v: f'{v:7.0f}' if v is not None else '      -')
            print(f"{path:<20} {rate:6.0f} {row['within_period']:8.4f} {fmt(row.get('p50_us'))} "
                  f"{fmt(row.get('p99_us'))} {row['missed']:7d} {row['watchdog_trips']:5d} "
                  f"{fmt7(row.get('recovery_samples'))} {fmt7(row.get('target_schedule_p99_us'))}"
                  f"  {row['load_average'][0]:.2f}", flush=True)
            if row.get('cpu'):
                print('    cores: ' + ', '.join(f'{k} {v:.2f}' for k, v in row['cpu'].items()))
            if row.get('modes'):
                for i, m in enumerate(row['modes']):
                    print(f"    mode {i + 1}: eta {m['eta']:.3f} corner {m['corner_hz']:.3f} Hz "
                          f"zeta {m['zeta']:.3f}")


if __name__ == '__main__':
    main()
