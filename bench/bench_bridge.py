"""Bridge throughput and added latency at 1, 2, 5 kHz (run after `source env.sh`).

Starts iso_daq_bridge (udp backend, loopback, sensor_frame only unless --standard), then
this process is both the target and the controller: it sends sensor frames at the rate,
answers each sensor_frame message with an ActuatorCommand and receives the command frames.

Reports per rate: samples published / sent, and
  * bridge-internal added latency (from bridge/status): datagram arrival (kernel stamp) ->
    topics published, and command callback entry -> UDP frame sent;
  * end to end as seen here: UDP frame sent -> sensor_frame received (includes DDS), and
    ActuatorCommand published -> command frame received (includes DDS).
Medians and p99 in microseconds. Nothing asserted: a benchmark, not a test.

    python bench/bench_bridge.py [--rates 1000 2000 5000] [--seconds 3] [--standard]
"""
import argparse
import os
import select
import socket
import subprocess
import sys
import time

import numpy as np


def main():
    p = argparse.ArgumentParser()
    p.add_argument('--rates', type=float, nargs='+', default=[1000.0, 2000.0, 5000.0])
    p.add_argument('--seconds', type=float, default=3.0)
    p.add_argument('--standard', action='store_true', help='also the 8 standard topics')
    args = p.parse_args()
    os.environ.setdefault('ROS_DOMAIN_ID', '41')
    import rclpy
    from rclpy.context import Context
    from rclpy.experimental import EventsExecutor
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from iso_controller import topics
    from iso_daq_bridge import protocol
    from iso_interfaces.msg import ActuatorCommand, BridgeStatus, SensorFrame

    qos = QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST,
                     reliability=ReliabilityPolicy.RELIABLE)
    print(f'ROS_DOMAIN_ID={os.environ["ROS_DOMAIN_ID"]}, standard topics: {args.standard}')
    for rate in args.rates:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(('127.0.0.1', 0))
            port = s.getsockname()[1]
        bridge = subprocess.Popen(
            ['iso_daq_bridge', '--ros-args', '-p', f'udp_port:={port}',
             '-p', 'bias_window_samples:=0', '-p', f'sample_rate_hz:={rate}',
             '-p', f'watchdog_samples:={int(rate)}', '-p', 'command_timeout_s:=0.0',
             '-p', f'publish_standard_topics:={str(args.standard).lower()}',
             '-p', 'status_rate_hz:=0.5'],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        context = Context()
        rclpy.init(context=context)
        node = rclpy.create_node('bench_bridge', context=context)
        executor = EventsExecutor(context=context)
        executor.add_node(node)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(('127.0.0.1', 0))
        sock.setblocking(False)
        sent_at, frame_lat, cmd_at, cmd_lat, statuses = {}, [], {}, [], []
        pub = node.create_publisher(ActuatorCommand, topics.ACTUATOR_COMMAND_TOPIC, qos)

        def on_frame(msg):
            now = time.perf_counter_ns()
            t = sent_at.pop(msg.sample_index, None)
            if t is not None:
                frame_lat.append((now - t) / 1000.0)
            cmd = ActuatorCommand()
            cmd.header.stamp = msg.header.stamp
            cmd.force = [1.0] * 6
            cmd_at[msg.sample_index] = time.perf_counter_ns()
            pub.publish(cmd)

        node.create_subscription(SensorFrame, topics.SENSOR_FRAME_TOPIC, on_frame, qos)
        node.create_subscription(BridgeStatus, 'bridge/status', statuses.append, 10)
        raw = np.zeros(18)
        period_ns = int(1e9 / rate)

        def run(seconds, measure):
            start = time.perf_counter_ns()
            n0 = run.n
            while time.perf_counter_ns() - start < seconds * 1e9:
                now = time.perf_counter_ns()
                if now >= start + (run.n - n0) * period_ns:
                    n = run.n
                    data = protocol.encode_sensor(n, n * period_ns, raw, 7)
                    if measure:
                        sent_at[n] = time.perf_counter_ns()
                    sock.sendto(data, ('127.0.0.1', port))
                    run.n += 1
                ready, _, _ = select.select([sock], [], [], 0)
                if ready:
                    while True:
                        try:
                            f = protocol.decode_command(sock.recv(65535), 6)
                        except BlockingIOError:
                            break
                        t = cmd_at.pop(f.answered_sequence, None)
                        if t is not None and measure:
                            cmd_lat.append((time.perf_counter_ns() - t) / 1000.0)
                executor.spin_once(timeout_sec=0)
        run.n = 0
        run(1.5, False)                               # discovery, warm-up
        frame_lat.clear(), cmd_lat.clear(), statuses.clear()
        first = run.n
        run(args.seconds, True)
        sent = run.n - first
        got = len(frame_lat)
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline and len(statuses) < 2:
            executor.spin_once(timeout_sec=0.01)
        bridge.terminate()
        bridge.wait(timeout=10)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)

        def q(v):
            return (f'{np.median(v):7.0f} / {np.percentile(v, 99):7.0f}' if len(v)
                    else '      - /       -')
        st = statuses[-1] if statuses else None
        print(f'{rate:6.0f} Hz: published {got}/{sent} ({100.0 * got / max(sent, 1):.1f} %), '
              f'commands back {len(cmd_lat)}')
        if st is not None:
            print(f'   bridge added, sensor (arrival -> published)   median/p99 us '
                  f'{st.sensor_latency_median_us:7.0f} / {st.sensor_latency_p99_us:7.0f}')
            print(f'   bridge added, command (callback -> UDP sent)  median/p99 us '
                  f'{st.command_latency_median_us:7.0f} / {st.command_latency_p99_us:7.0f}')
        print(f'   end to end, UDP frame -> sensor_frame here    median/p99 us {q(frame_lat)}')
        print(f'   end to end, command published -> UDP frame    median/p99 us {q(cmd_lat)}')
        sys.stdout.flush()


if __name__ == '__main__':
    main()
