"""iso_replay's timing over DDS: how closely the published pace follows the bag. Prints,
asserts nothing (the test asserts order, completeness and never-ahead; how far behind a
loaded machine falls is this figure).

    source env.sh && export ROS_DOMAIN_ID=<a free domain>
    python bench/bench_replay.py [--count 4000] [--rates 1 2 4] [--repeats 3]

A bag of --count sensor frames at 1 kHz is replayed by the installed iso_replay at each
--rate; this process subscribes (transient-local, single-threaded executor) and stamps each
arrival. Per run:
  pace      slope of the earliest arrival in each of 40 windows over the index, over the
            nominal interval (1.000: the bag's pace; a stall of a few windows does not move it)
  late_p50, late_p99  arrival after the schedule that pace and the earliest arrivals fix, ms
  received  messages that arrived, of --count
Medians over --repeats runs; the load average is printed beside them.
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from iso_bags import SENSOR_FRAME_TYPE, BagWriter, encode_sensor_frame
from iso_bags.monitor import raw_sample_index
from iso_controller import topics as contract
from iso_controller.timing import schedule_pace

RATE_HZ = 1000.0


def write_bag(path: Path, count: int) -> None:
    start = 1_765_000_000 * 10**9
    with BagWriter(path) as writer:
        writer.add_topic(contract.SENSOR_FRAME_TOPIC, SENSOR_FRAME_TYPE)
        for n in range(count):
            stamp = contract.sample_stamp_ns(n, RATE_HZ, start)
            writer.write(contract.SENSOR_FRAME_TOPIC, stamp,
                         encode_sensor_frame(stamp, n, [n] * 6, [0] * 6, [0] * 6))


def replay_executable() -> str:
    from ament_index_python.packages import get_package_prefix
    return str(Path(get_package_prefix('iso_bags')) / 'lib' / 'iso_bags' / 'iso_replay')


def one_run(bag: Path, count: int, rate: float) -> dict:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    from iso_interfaces.msg import SensorFrame
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('bench_replay_sink', context=context)
    arrivals = []
    qos = QoSProfile(depth=contract.SAMPLE_QUEUE_DEPTH, history=HistoryPolicy.KEEP_LAST,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
    node.create_subscription(SensorFrame, contract.SENSOR_FRAME_TOPIC,
                             lambda data: arrivals.append((time.perf_counter_ns(),
                                                           raw_sample_index(data))),
                             qos, raw=True)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    proc = subprocess.Popen([replay_executable(), str(bag), '--rate', str(rate), '--wait-s',
                             '0.5', '--wait-for-subscribers', '--progress-s', '0'],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 30.0 + count / RATE_HZ / rate
    while len(arrivals) < count and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    proc.wait(timeout=30)
    executor.shutdown()
    node.destroy_node()
    rclpy.shutdown(context=context)
    arrivals.sort(key=lambda pair: pair[1])
    times = np.array([t for t, _ in arrivals], dtype=float) / 1e6
    k = np.array([i for _, i in arrivals])
    nominal = 1e3 / RATE_HZ / rate
    slope, earliest = schedule_pace(times, k, nominal)
    lateness = times - k * slope
    lateness -= np.min(lateness[earliest])
    return {'pace': slope / nominal, 'late_p50': float(np.percentile(lateness, 50)),
            'late_p99': float(np.percentile(lateness, 99)), 'received': len(arrivals)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--count', type=int, default=4000)
    parser.add_argument('--rates', type=float, nargs='+', default=[1.0, 2.0, 4.0])
    parser.add_argument('--repeats', type=int, default=3)
    args = parser.parse_args(argv)
    if 'ROS_DOMAIN_ID' not in os.environ:
        sys.exit('bench_replay: set ROS_DOMAIN_ID (a domain nobody else uses)')
    print(f'bench_replay: {args.count} frames at 1 kHz, '
          f'ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}, load average {os.getloadavg()[0]:.2f}')
    print(f'{"rate":>5} {"pace":>7} {"late_p50_ms":>12} {"late_p99_ms":>12} {"received":>9}')
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / 'bag'
        write_bag(bag, args.count)
        for rate in args.rates:
            runs = [one_run(bag, args.count, rate) for _ in range(args.repeats)]
            med = {key: statistics.median(r[key] for r in runs) for key in runs[0]}
            print(f'{rate:5g} {med["pace"]:7.4f} {med["late_p50"]:12.3f} {med["late_p99"]:12.3f} '
                  f'{int(med["received"]):9d}/{args.count}')
    print(f'load average after: {os.getloadavg()[0]:.2f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
