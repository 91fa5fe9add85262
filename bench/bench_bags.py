"""Benchmarks of the bag tools: recording throughput and analysis time. Prints, asserts nothing.

    source env.sh && export ROS_DOMAIN_ID=<yours> && python bench/bench_bags.py [--quick]

1. Recording, on the same pre-serialized SensorFrame messages:
   a. the raw rosbags writer (BagWriter.write in a loop), mcap and sqlite3;
   b. the recorder's write path (iso_record's Recorder.drain: writer + loss accounting),
      in this process, no DDS;
   c. end to end: this process publishes the bytes as fast as it can over DDS to an
      iso_record subprocess; throughput = messages in the bag / their receive-time span.
   Ratio = recorder / raw writer (target >= 0.8), medians of --repeats runs.
2. Analysis of a 60 s session at 10 kHz (core closed loop, lifted): write the bag, read the
   sensor frames, the H1/identification, the figures; seconds each.
"""
import argparse
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from iso_controller import topics as contract
from iso_bags import (SENSOR_FRAME_TYPE, BagWriter, encode_sensor_frame, open_bag,
                      read_sensor_frames, write_session)


def messages(count):
    rng = np.random.default_rng(0)
    rows = rng.standard_normal((count, 18))
    return [encode_sensor_frame(contract.sample_stamp_ns(n, 10000.0), n, r[:6], r[6:12], r[12:])
            for n, r in enumerate(rows)]


def raw_writer(tmp, data, storage):
    path = Path(tempfile.mkdtemp(dir=tmp)) / 'bag'
    t0 = time.perf_counter()
    with BagWriter(path, storage=storage) as writer:
        writer.add_topic('/sensor_frame', SENSOR_FRAME_TYPE)
        for n, raw in enumerate(data):
            writer.write('/sensor_frame', n * 100_000, raw)
    return len(data) / (time.perf_counter() - t0)


class _FakeNode:   # the write path needs no graph
    pass


def recorder_path(tmp, data, storage):
    from iso_bags.monitor import IndexGapCounter
    from iso_bags.cli.record import Recorder

    path = Path(tempfile.mkdtemp(dir=tmp)) / 'bag'
    writer = BagWriter(path, storage=storage)
    writer.add_topic('/sensor_frame', SENSOR_FRAME_TYPE)
    rec = Recorder(_FakeNode(), writer, ['sensor_frame'], log=lambda *_: None)
    rec.gaps['/sensor_frame'] = IndexGapCounter()
    receive = rec.callback_for('/sensor_frame')
    t0 = time.perf_counter()
    for raw in data:            # what the subscription callback does, then the drain
        receive(raw)
        if len(rec.pending) >= 64:
            rec.drain()
    rec.drain()
    writer.close()
    return len(data) / (time.perf_counter() - t0)


def end_to_end(tmp, data, storage):
    import rclpy
    from iso_interfaces.msg import SensorFrame
    from iso_bags.cli.ros_common import sample_qos

    path = Path(tempfile.mkdtemp(dir=tmp)) / 'bag'
    proc = subprocess.Popen(['iso_record', str(path), '--storage', storage, '--topics',
                             'sensor_frame', '--rescan-s', '0.2', '--progress-s', '0'],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('bench_source', context=context)
    pub = node.create_publisher(SensorFrame, contract.SENSOR_FRAME_TOPIC, sample_qos())
    deadline = time.monotonic() + 20
    while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)
    t0 = time.perf_counter()
    for raw in data:
        pub.publish(raw)
    publish_rate = len(data) / (time.perf_counter() - t0)
    time.sleep(1.0)
    os.killpg(proc.pid, signal.SIGINT)
    proc.wait(timeout=30)
    node.destroy_node()
    rclpy.shutdown(context=context)
    with open_bag(path) as bag:
        times = [stamp for _, _, stamp, _ in bag.raw_messages()]
    span = (times[-1] - times[0]) / 1e9 if len(times) > 1 else float('nan')
    return len(times) / span, len(data) - len(times), publish_rate


def bench_recording(tmp, count, repeats):
    data = messages(count)
    print(f'\n1. recording {count} pre-serialized SensorFrame messages ({len(data[0])} bytes), '
          f'median of {repeats}')
    raw_writer(tmp, data[:1000], 'mcap')          # warm-up: typestore, imports
    recorder_path(tmp, data[:1000], 'mcap')
    for storage in ('mcap', 'sqlite3'):
        raw = statistics.median(raw_writer(tmp, data, storage) for _ in range(repeats))
        path = statistics.median(recorder_path(tmp, data, storage) for _ in range(repeats))
        print(f'   {storage:7s} raw rosbags writer {raw:10.0f} msg/s | recorder write path '
              f'{path:10.0f} msg/s (ratio {path / raw:.2f})')
        runs = [end_to_end(tmp, data, storage) for _ in range(repeats)]
        rate = statistics.median(r[0] for r in runs)
        lost = statistics.median(r[1] for r in runs)
        pub = statistics.median(r[2] for r in runs)
        print(f'   {storage:7s} end to end over DDS: {rate:10.0f} msg/s recorded (ratio to raw '
              f'writer {rate / raw:.2f}); publisher offered {pub:.0f} msg/s; median lost '
              f'{lost:.0f} of {count}')


def bench_analysis(tmp, seconds):
    from iso_controller.core.mechanism import mechanism_model
    from iso_controller.core.plant import DiscretePlant
    from iso_controller.core.rig import default_rig
    from iso_controller.core.settings import ControllerSettings, build_controller
    from iso_controller.core.simulate import simulate
    from iso_bags.analysis import analyse_session
    from iso_bags.cli.analyze import plot_payload, plot_transmissibility

    fs = 10000.0
    count = int(seconds * fs)
    model = mechanism_model(default_rig())
    settings = ControllerSettings(sample_rate_hz=fs)
    rng = np.random.default_rng(1)
    import scipy.signal
    from iso_controller.core.control_law import filter_response

    b, a = scipy.signal.butter(2, 300.0, fs=fs)     # base motion below 300 Hz
    base = scipy.signal.lfilter(b, a, rng.standard_normal((count, 6)), axis=0)
    t0 = time.perf_counter()
    r = simulate(DiscretePlant(model, fs), build_controller(model, settings), base)
    t_sim = time.perf_counter() - t0
    path = Path(tmp) / 'session60'
    t0 = time.perf_counter()
    write_session(path, fs, r.sensor_force, r.base_accel, r.payload_accel, r.command)
    t_write = time.perf_counter() - t0
    t0 = time.perf_counter()
    with open_bag(path) as bag:
        frames = read_sensor_frames(bag)
    t_read = time.perf_counter() - t0
    t0 = time.perf_counter()
    spec = settings.filters()
    session = analyse_session(frames.base_accel, frames.payload_accel, fs, model,
                              loop_filter=lambda f: filter_response(spec, 2j * np.pi * f))
    t_an = time.perf_counter() - t0
    t0 = time.perf_counter()
    plot_transmissibility(Path(tmp) / 't.png', session, model.c_over_k)
    plot_payload(Path(tmp) / 'p.png', session)
    t_plot = time.perf_counter() - t0
    corners = [m.corner_hz for m in session.modes]
    print(f'\n2. analysis of {seconds:g} s at 10 kHz ({count} samples; bag of '
          f'{2 * count} messages, {sum(f.stat().st_size for f in path.iterdir()) / 1e6:.0f} MB)')
    print(f'   simulate {t_sim:.2f} s (not part of the analysis) | write bag {t_write:.2f} s | '
          f'read sensor frames {t_read:.2f} s | H1 + identification {t_an:.2f} s | '
          f'figures {t_plot:.2f} s | read+analyse total {t_read + t_an:.2f} s')
    print(f'   corners identified (design 5 Hz): {", ".join(f"{c:.2f}" for c in corners)} Hz')


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--count', type=int, default=50000)
    parser.add_argument('--repeats', type=int, default=3)
    parser.add_argument('--seconds', type=float, default=60.0)
    parser.add_argument('--quick', action='store_true', help='fewer messages, 10 s session')
    args = parser.parse_args()
    if args.quick:
        args.count, args.repeats, args.seconds = 10000, 1, 10.0
    if 'ROS_DOMAIN_ID' not in os.environ:
        sys.exit('set ROS_DOMAIN_ID (and source env.sh) first')
    tmp = tempfile.mkdtemp(prefix='bench_bags_')
    try:
        bench_recording(tmp, args.count, args.repeats)
        bench_analysis(tmp, args.seconds)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == '__main__':
    main()
