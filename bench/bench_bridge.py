"""Bridge added latency and throughput at 1, 2, 5 kHz (run after `source env.sh`).

Three processes besides this one, so that no peer shares the bridge's interpreter:
  * iso_daq_bridge (udp backend on 127.0.0.1, publish_standard_topics as --standard says,
    latency_log_file: per-sample timestamps, written at shutdown);
  * a target (this file, --role target): sends sensor frames at the rate on its own
    absolute schedule (not lockstep, like a real-time target), receives the command
    frames with the kernel's receive stamps;
  * a controller stand-in (this file, --role echo): answers every sensor_frame with an
    ActuatorCommand at once.
All stamps are CLOCK_REALTIME ns (the kernel's SO_TIMESTAMPNS clock), so they compare
across the processes. Per sample n (only samples of the measured window):
  bridge, sensor   kernel arrival of frame n at the bridge -> sensor_frame published
                   (and -> every topic published, with --standard); split into the wait
                   until the bridge starts on the frame and the handling itself
  bridge, command  command callback entry in the bridge -> UDP frame sent (sendto
                   returned in the bridge), and -> its kernel arrival stamp at the target
                   (the frame is out; sendto's return may wait for the GIL)
  echo -> UDP out  the echo's publish of command n returned -> the bridge's UDP frame sent:
                   DDS delivery + the bridge's wait to pick the command up + the command path
  DDS one-way      sensor_frame published by the bridge -> echo callback entry
  round trip       target send -> command frame arrival at the target (kernel stamp)
Medians and p99 in microseconds, and the fraction of frames answered. The machine is
shared: run it more than once (--repeats) and compare medians. Nothing asserted.

    python bench/bench_bridge.py [--rates 1000 2000 5000] [--seconds 5] [--standard]
                                 [--repeats 1] [--rt-priority N]
    python bench/bench_bridge.py --role publish-floor    # DDS alone, no bridge
"""
import argparse
import os
import select
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

_SO_TIMESTAMPNS = getattr(socket, 'SO_TIMESTAMPNS', 35)
_TIMESPEC = struct.Struct('@ll')


# -- the target: frames out on a schedule, command frames in ------------------------------
def run_target(args):
    from iso_daq_bridge import protocol
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(('127.0.0.1', 0))
    sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
    sock.setblocking(False)
    bridge = ('127.0.0.1', args.port)
    period_ns = int(round(1e9 / args.rate))
    total = int(round((args.warmup + args.seconds) * args.rate))
    sent = np.zeros(total, dtype=np.int64)
    back = np.zeros(total, dtype=np.int64)
    raw = np.zeros(18)
    session = 7
    frames = [protocol.encode_sensor(n, n * period_ns, raw, session) for n in range(total)]
    start = time.time_ns() + 50_000_000
    n = 0
    late = 0
    while n < total or time.time_ns() < start + (total + 200) * period_ns:
        due = start + n * period_ns
        now = time.time_ns()
        if n < total and now >= due:
            if now - due > period_ns:
                late += 1
            sent[n] = time.time_ns()
            sock.sendto(frames[n], bridge)
            n += 1
            continue
        wait = (due - now) / 1e9 if n < total else 0.01
        ready, _, _ = select.select([sock], [], [], max(0.0, wait))
        if not ready:
            continue
        while True:
            try:
                data, anc, _flags, _addr = sock.recvmsg(2048, 64)
            except BlockingIOError:
                break
            stamp = time.time_ns()
            for level, kind, payload in anc:
                if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS:
                    sec, nsec = _TIMESPEC.unpack_from(payload)
                    stamp = sec * 1_000_000_000 + nsec
            k = struct.unpack_from('<Q', data, 16)[0]
            if 0 <= k < total and not back[k]:
                back[k] = stamp
    np.savez(args.log, sent_ns=sent, back_ns=back, late_sends=late)


# -- the controller stand-in ----------------------------------------------------------------
def run_echo(args):
    import rclpy
    from rclpy.context import Context
    from rclpy.experimental import EventsExecutor
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from iso_controller import topics
    from iso_interfaces.msg import ActuatorCommand, SensorFrame

    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node('bench_echo', context=context)
    qos = QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST,
                     reliability=ReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(ActuatorCommand, topics.ACTUATOR_COMMAND_TOPIC, qos)
    capacity = 1_000_000
    rows = np.zeros((capacity, 3), dtype=np.int64)   # sequence, callback entry, published
    count = [0]
    cmd = ActuatorCommand()
    cmd.force = [1.0] * 6

    def on_frame(msg):
        entry = time.time_ns()
        cmd.header.stamp = msg.header.stamp
        pub.publish(cmd)
        if count[0] < capacity:
            rows[count[0]] = (msg.sample_index, entry, time.time_ns())
            count[0] += 1

    node.create_subscription(SensorFrame, topics.SENSOR_FRAME_TOPIC, on_frame, qos)
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    executor = EventsExecutor(context=context)
    executor.add_node(node)
    ready = False
    while not stop:
        executor.spin_once(timeout_sec=0.01)
        if not ready and pub.get_subscription_count() and \
                node.count_publishers(topics.SENSOR_FRAME_TOPIC):
            ready = True
            print('echo ready', flush=True)
    r = rows[:count[0]]
    np.savez(args.log, sequence=r[:, 0], callback_ns=r[:, 1], published_ns=r[:, 2])
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown(context=context)


# -- the DDS floor: one paced SensorFrame publish to a subscriber in another process -------
def run_publish_floor(args):
    import rclpy
    from rclpy.context import Context
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from iso_controller import topics
    from iso_interfaces.msg import SensorFrame

    me = [sys.executable, os.path.abspath(__file__)]
    with tempfile.TemporaryDirectory(prefix='bench_bridge_') as tmp:
        out_path = Path(tmp) / 'echo.log'
        with open(out_path, 'w') as out:
            echo = subprocess.Popen(me + ['--role', 'echo', '--log', str(Path(tmp) / 'e.npz')],
                                    stdout=out, stderr=subprocess.STDOUT)
        context = Context()
        rclpy.init(context=context)
        node = rclpy.create_node('bench_floor', context=context)
        pub = node.create_publisher(SensorFrame, topics.SENSOR_FRAME_TOPIC, QoSProfile(
            depth=1000, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE))
        try:
            deadline = time.monotonic() + 30
            while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
                time.sleep(0.05)
            time.sleep(1.0)
            msg = SensorFrame()
            for rate in args.rates + [0.0]:
                took = []
                start = time.perf_counter_ns()
                for n in range(int(args.seconds * (rate or 1000.0))):
                    if rate:
                        due = start + int(n * 1e9 / rate)
                        while time.perf_counter_ns() < due:
                            time.sleep(0.00005)
                    msg.sample_index = n
                    a = time.perf_counter_ns()
                    pub.publish(msg)
                    took.append((time.perf_counter_ns() - a) / 1000.0)
                print(f'{rate or "back-to-back":>12} Hz: SensorFrame publish median / p99 us '
                      f'{np.median(took):6.0f} / {np.percentile(took, 99):6.0f}', flush=True)
        finally:
            stop(echo)
            node.destroy_node()
            rclpy.try_shutdown(context=context)


# -- orchestration and figures ------------------------------------------------------------
def free_port():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def wait_for(path, text, proc, timeout=30.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if text in Path(path).read_text(errors='replace'):
            return
        if proc.poll() is not None:
            break
        time.sleep(0.05)
    raise RuntimeError(f'{text!r} not in {path}:\n{Path(path).read_text(errors="replace")}')


def stop(proc):
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def one_run(rate, args, tmp):
    me = [sys.executable, os.path.abspath(__file__)]
    port = free_port()
    files = {k: tmp / f'{k}-{rate:g}.{ext}' for k, ext in
             (('bridge', 'npz'), ('echo', 'npz'), ('target', 'npz'), ('bridge_out', 'log'),
              ('echo_out', 'log'))}
    with open(files['bridge_out'], 'w') as out:
        bridge = subprocess.Popen(
            ['iso_daq_bridge', '--ros-args', '-p', f'udp_port:={port}',
             '-p', 'bias_window_samples:=0', '-p', f'sample_rate_hz:={rate}',
             '-p', f'watchdog_samples:={int(rate)}', '-p', 'command_timeout_s:=0.0',
             '-p', f'publish_standard_topics:={str(args.standard).lower()}',
             '-p', f'latency_log_file:={files["bridge"]}',
             '-p', f'realtime_priority:={args.rt_priority}'],
            stdout=out, stderr=subprocess.STDOUT)
    with open(files['echo_out'], 'w') as out:
        echo = subprocess.Popen(me + ['--role', 'echo', '--log', str(files['echo'])],
                                stdout=out, stderr=subprocess.STDOUT)
    try:
        wait_for(files['bridge_out'], 'iso_daq_bridge ready', bridge)
        wait_for(files['echo_out'], 'echo ready', echo)
        time.sleep(1.0)                                # matching completes after the count
        subprocess.run(me + ['--role', 'target', '--port', str(port), '--rate', str(rate),
                             '--seconds', str(args.seconds), '--warmup', str(args.warmup),
                             '--log', str(files['target'])], check=True,
                       timeout=args.warmup + args.seconds + 30)
    finally:
        stop(echo)
        stop(bridge)
    return ({k: v for k, v in np.load(files['bridge']).items()},
            {k: v for k, v in np.load(files['echo']).items()},
            {k: v for k, v in np.load(files['target']).items()})


def figures(rate, bridge, echo, target, warmup):
    first = int(round(warmup * rate))          # samples before this are warm-up
    total = len(target['sent_ns'])
    measured = np.arange(first, total)
    out = {}

    def by_sequence(seq, values):
        table = np.zeros(total, dtype=np.int64)
        ok = (seq >= 0) & (seq < total)
        table[seq[ok]] = values[ok]
        return table

    arrival = by_sequence(bridge['sensor_sequence'], bridge['sensor_arrival_ns'])
    start = by_sequence(bridge['sensor_sequence'], bridge['sensor_start_ns'])
    frame = by_sequence(bridge['sensor_sequence'], bridge['sensor_frame_ns'])
    done = by_sequence(bridge['sensor_sequence'], bridge['sensor_done_ns'])
    cb = by_sequence(bridge['command_sequence'], bridge['command_callback_ns'])
    sent = by_sequence(bridge['command_sequence'], bridge['command_sent_ns'])
    echo_entry = by_sequence(echo['sequence'], echo['callback_ns'])
    echo_pub = by_sequence(echo['sequence'], echo['published_ns'])
    m = measured

    def lat(a, b):
        ok = (a[m] > 0) & (b[m] > 0)
        return (b[m][ok] - a[m][ok]) / 1000.0

    out['bridge, sensor: arrival -> handling starts'] = lat(arrival, start)
    out['bridge, sensor: handling -> sensor_frame out'] = lat(start, frame)
    out['bridge, sensor: arrival -> sensor_frame out'] = lat(arrival, frame)
    out['bridge, sensor: arrival -> all topics out'] = lat(arrival, done)
    out['bridge, command: callback -> UDP sent'] = lat(cb, sent)
    out['bridge, command: callback -> frame at target'] = lat(cb, target['back_ns'])
    out['echo publish -> bridge UDP sent'] = lat(echo_pub, sent)
    out['DDS one-way: sensor_frame out -> echo callback'] = lat(frame, echo_entry)
    out['round trip at the target'] = lat(target['sent_ns'], target['back_ns'])
    published = np.count_nonzero(frame[m])
    answered = np.count_nonzero(target['back_ns'][m])
    return out, published / len(m), answered / len(m), int(target['late_sends'])


def main():
    p = argparse.ArgumentParser()
    p.add_argument('--role', choices=('main', 'target', 'echo', 'publish-floor'),
                   default='main', help='publish-floor: only the cost of one paced publish '
                   'to the echo in another process (no bridge), at --rates')
    p.add_argument('--rates', type=float, nargs='+', default=[1000.0, 2000.0, 5000.0])
    p.add_argument('--seconds', type=float, default=5.0, help='measured time per rate')
    p.add_argument('--warmup', type=float, default=1.0, help='unmeasured time first')
    p.add_argument('--repeats', type=int, default=1)
    p.add_argument('--standard', action='store_true', help='also the 8 standard topics')
    p.add_argument('--rt-priority', type=int, default=0,
                   help="the bridge's realtime_priority (SCHED_FIFO; 0: normal scheduling)")
    p.add_argument('--port', type=int)
    p.add_argument('--rate', type=float)
    p.add_argument('--log')
    args = p.parse_args()
    if args.role == 'target':
        return run_target(args)
    if args.role == 'echo':
        return run_echo(args)
    if 'ROS_DOMAIN_ID' not in os.environ:
        sys.exit('bench_bridge: set ROS_DOMAIN_ID (a domain nobody else uses)')
    if args.role == 'publish-floor':
        return run_publish_floor(args)
    print(f'ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}, standard topics: {args.standard}, '
          f'bridge realtime_priority {args.rt_priority}, '
          f'{args.seconds:g} s per run, {args.repeats} run(s) per rate; '
          'median / p99 us (worst run of the repeats for p99)')
    with tempfile.TemporaryDirectory(prefix='bench_bridge_') as tmp:
        for rate in args.rates:
            runs = [figures(rate, *one_run(rate, args, Path(tmp)), args.warmup)
                    for _ in range(args.repeats)]
            print(f'{rate:6.0f} Hz: published ' + ', '.join(f'{r[1] * 100:.1f} %' for r in runs)
                  + '; answered ' + ', '.join(f'{r[2] * 100:.1f} %' for r in runs)
                  + '; target sends > 1 period late ' + ', '.join(str(r[3]) for r in runs))
            for name in runs[0][0]:
                med = [np.median(r[0][name]) if len(r[0][name]) else np.nan for r in runs]
                p99 = [np.percentile(r[0][name], 99) if len(r[0][name]) else np.nan
                       for r in runs]
                print(f'   {name:48s} {np.median(med):8.0f} / {np.max(p99):8.0f}   '
                      f'(medians {", ".join(f"{v:.0f}" for v in med)})')
            sys.stdout.flush()


if __name__ == '__main__':
    main()
