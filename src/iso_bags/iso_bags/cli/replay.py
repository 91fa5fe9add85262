"""iso_replay: publish a bag's messages with their original timing.

Node ``iso_replay``. Message n is published at start + (t_n - t_0) / rate, t_n being its bag
time (receive time at recording); each wait is a sleep to --spin-wait-s before the
deadline, then a busy wait, so the publish instant is within tens of microseconds of the
deadline on an idle machine. Messages are published as the recorded bytes (no
deserialization), on the recorded topic names, QoS reliable, depth topics.SAMPLE_QUEUE_DEPTH,
transient-local: discovery is not symmetric, and a subscriber whose side matches after the
replay has started loses the first messages if volatile; one that asks for transient-local
gets them (up to the depth) when it matches. A volatile subscriber is served as before.
"""

from __future__ import annotations

import argparse
import sys
import time

from .. import BagError, open_bag
from .common import run

PROG = 'iso_replay'


def parse_args(argv=None):
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.split('\n')[0])
    parser.add_argument('bag', help='bag directory')
    parser.add_argument('--rate', type=float, default=1.0, help='speed factor (2: twice as fast)')
    parser.add_argument('--loop', action='store_true', help='start over at the end')
    parser.add_argument('--topics', nargs='+', default=None, help='topics to publish (default all)')
    parser.add_argument('--start-offset', type=float, default=0.0, metavar='S',
                        help='skip the first S seconds of the bag')
    parser.add_argument('--wait-s', type=float, default=1.0,
                        help='time to let subscribers discover the publishers first, s')
    parser.add_argument('--wait-for-subscribers', action='store_true',
                        help='after --wait-s, also wait (up to 30 s) until every topic has a '
                             'matched subscriber')
    parser.add_argument('--spin-wait-s', type=float, default=0.0003,
                        help='busy-wait this long before each deadline, s')
    parser.add_argument('--progress-s', type=float, default=1.0, help='0: no progress line')
    args, ros_args = parser.parse_known_args(argv)
    if not args.rate > 0:
        parser.error('--rate must be positive')
    args.ros_args = ros_args
    return args


def wait_until(deadline_ns: int, spin_wait_ns: int) -> None:
    """Sleep until spin_wait_ns before deadline_ns (perf_counter_ns), then busy-wait."""
    remaining = deadline_ns - time.perf_counter_ns()
    if remaining > spin_wait_ns:
        time.sleep((remaining - spin_wait_ns) / 1e9)
    while time.perf_counter_ns() < deadline_ns:
        pass


def main(argv=None) -> int:
    args = parse_args(argv)
    bag = open_bag(args.bag)
    topics = list(bag.info.topics) if args.topics is None else \
        [bag.topic(t) for t in args.topics]
    start_ns = bag.info.start_ns + int(args.start_offset * 1e9)
    if start_ns > bag.info.end_ns:
        raise BagError(f'{args.bag}: --start-offset {args.start_offset} s is past the bag\'s end '
                       f'({bag.info.duration_s:.3f} s)')
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from .ros_common import StopFlag, message_class, sample_qos

    stop = StopFlag()
    rclpy.init(args=['--ros-args', *args.ros_args] if args.ros_args else None,
               signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node('iso_replay')
    publishers = {}
    for topic in topics:
        cls = message_class(bag.info.topics[topic])
        if cls is None:
            print(f'warning: no message package for {bag.info.topics[topic]}; {topic} skipped',
                  file=sys.stderr)
            continue
        publishers[topic] = node.create_publisher(cls, topic,
                                                  sample_qos(keep_for_late_joiners=True))
    total = sum(bag.info.counts[t] for t in publishers)
    print(f'{PROG}: {args.bag}: {total} messages on {len(publishers)} topics, '
          f'{bag.info.duration_s:.3f} s, rate {args.rate:g}', flush=True)
    time.sleep(args.wait_s)
    if args.wait_for_subscribers:
        give_up = time.monotonic() + 30.0
        while not stop and time.monotonic() < give_up and any(
                p.get_subscription_count() < 1 for p in publishers.values()):
            time.sleep(0.05)
        # The count comes when our side has matched; the subscriber's side may match a
        # little later, and drops what comes before (0.2 s lost a topic's first 200 ms on a
        # loaded machine): the simulators' settle, 1 s.
        time.sleep(1.0)
    spin_wait_ns = int(args.spin_wait_s * 1e9)
    published = 0
    lateness_max = 0
    lateness = []          # ns, publish instant after the deadline (up to 1e6 kept)
    passes = 0
    try:
        while not stop:
            passes += 1
            t0_bag = None
            t0_wall = time.perf_counter_ns()
            # the schedule's origin on the machine's monotonic clock, to line the replay up
            # with other logs: message k is published no earlier than this + its bag offset
            print(f'{PROG}: pass {passes}: schedule from CLOCK_MONOTONIC {t0_wall} ns',
                  flush=True)
            next_progress = time.monotonic() + (args.progress_s or float('inf'))
            for topic, _, stamp, data in bag.raw_messages(list(publishers), start_ns=start_ns):
                if stop:
                    break
                if t0_bag is None:
                    t0_bag = stamp
                deadline = t0_wall + int((stamp - t0_bag) / args.rate)
                wait_until(deadline, spin_wait_ns)
                publishers[topic].publish(bytes(data))
                late = time.perf_counter_ns() - deadline
                lateness_max = max(lateness_max, late)
                if len(lateness) < 1_000_000:
                    lateness.append(late)
                published += 1
                if time.monotonic() >= next_progress:
                    print(f'replay: {published} messages, bag time '
                          f'{(stamp - bag.info.start_ns) / 1e9:.2f} s, '
                          f'max lateness {lateness_max / 1e6:.3f} ms', flush=True)
                    next_progress = time.monotonic() + args.progress_s
            if not args.loop:
                break
    finally:
        ordered = sorted(lateness) or [0]
        p50, p99 = ordered[len(ordered) // 2], ordered[int(0.99 * (len(ordered) - 1))]
        print(f'{PROG}: done: {published} messages in {passes} pass(es), publish lateness '
              f'median {p50 / 1e6:.3f} ms, p99 {p99 / 1e6:.3f} ms, max {lateness_max / 1e6:.3f} ms',
              flush=True)
        # Let the reliable writers deliver the last messages (a fixed 0.2 s was not enough
        # for a loaded machine's subscriber): until every subscriber acknowledged, 5 s at most.
        from rclpy.duration import Duration
        for publisher in publishers.values():
            publisher.wait_for_all_acked(Duration(seconds=5.0))
        node.destroy_node()
        rclpy.try_shutdown()
        bag.close()
    return 0


def entry(argv=None) -> int:
    sys.exit(run(PROG, main, argv))
