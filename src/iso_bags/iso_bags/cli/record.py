"""iso_record: record the suite's session topics into a rosbag2 bag (mcap or sqlite3).

Node ``iso_recorder``. Subscribes raw (serialized bytes go straight to the writer, nothing is
deserialized) to the session topics (``topics.SESSION_TOPICS``) or --topics, as they appear:
the graph is re-scanned every --rescan-s. QoS keep-last, depth topics.SAMPLE_QUEUE_DEPTH,
reliable (best effort for a topic whose every publisher is best effort). Bag time of a
message is its receive time (ns since epoch), as rosbag2 records it.

SIGINT or SIGTERM: stop, write the pending messages, close the bag (complete and readable).
SIGKILL: see docs/bags.md. Loss accounting: gaps in SensorFrame/ActuatorCommand sample_index
and in the samples of SensorFrameBatch/ActuatorCommandBatch (a lost batch is all its samples
missing), the largest writer backlog (messages received but not yet written), and with
--executor single the middleware's 'message lost' events (they hang the EventsExecutor).
A per-sample topic whose batch topic (same namespace) brings samples carries every N-th
sample only, by design: its gaps are not losses and are not counted ('thinned').

Backpressure: what has been written is published on ``recorder/progress``
(iso_interfaces/RecorderProgress) as it goes; a lockstep simulator told to wait for
recorders runs no further ahead of it than its recorder_lead_samples, so a lockstep
session is recorded whole whatever the load (docs/bags.md). At close the bag is read back:
the samples it holds must be the samples the recorder counted, or iso_record says so and
exits 1; the counts and losses go into the bag's metadata (custom_data).
"""

from __future__ import annotations

import argparse
import collections
import sys
import time

from iso_controller import topics as contract

from .. import BagWriter, suite_typestore
from ..monitor import BATCH_OF, SAMPLE_SPAN_READERS, IndexGapCounter
from .common import run

PROG = 'iso_record'
QUIET_S = 0.3        # at stop: the middleware is drained until this long without a message
DRAIN_MAX_S = 10.0   # ... but no longer than this


def parse_args(argv=None):
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.split('\n')[0])
    parser.add_argument('output', help='bag directory to create (must not exist)')
    parser.add_argument('--topics', nargs='+', default=None,
                        help='topics to record (default: the session topics of topics.py)')
    parser.add_argument('--storage', choices=('mcap', 'sqlite3'), default='mcap')
    parser.add_argument('--split-size', type=float, default=None, metavar='MB',
                        help='start a new file every MB megabytes (1e6 bytes) of messages')
    parser.add_argument('--split-duration', type=float, default=None, metavar='S',
                        help='start a new file every S seconds')
    parser.add_argument('--rescan-s', type=float, default=0.5,
                        help='interval of the graph re-scan for new topics, s')
    parser.add_argument('--flush-s', type=float, default=1.0,
                        help='interval of writing pending data to disk, s (what survives '
                             'a SIGKILL)')
    parser.add_argument('--progress-s', type=float, default=1.0,
                        help='interval of the progress line, s (0: none)')
    parser.add_argument('--executor', choices=('events', 'single'), default='events',
                        help='rclpy executor of the spin_once loop (default: EventsExecutor)')
    parser.add_argument('--duration', type=float, default=None, metavar='S',
                        help='stop after S seconds')
    args, ros_args = parser.parse_known_args(argv)
    args.ros_args = ros_args
    return args


class Recorder:
    """The recorder's subscriptions and bookkeeping; writing happens in ``drain``."""

    def __init__(self, node, writer: BagWriter, wanted, log=print):
        self.node = node
        self.writer = writer
        self.wanted = list(wanted)
        self.log = log
        self.subscriptions = {}
        self.pending = collections.deque()
        self.gaps = {}
        self.counts = collections.Counter()
        self.lost_events = collections.Counter()
        self.max_backlog = 0
        self.written = 0
        self.skipped_types = {}
        self.lost_events_wanted = True

    def _resolve(self, name: str) -> str:
        try:
            return self.node.resolve_topic_name(name)
        except Exception:  # older rclpy: relative names live in the node's namespace
            ns = self.node.get_namespace().rstrip('/')
            return name if name.startswith('/') else f'{ns}/{name}'

    def rescan(self) -> None:
        """Subscribe to every wanted topic that has appeared in the graph since last time."""
        from rclpy.qos import ReliabilityPolicy
        from rclpy.event_handler import SubscriptionEventCallbacks

        from .ros_common import message_class, sample_qos

        graph = dict(self.node.get_topic_names_and_types())
        for name in self.wanted:
            topic = self._resolve(name)
            if topic in self.subscriptions or topic not in graph:
                continue
            types = graph[topic]
            msgtype = contract.MESSAGE_TYPES.get(name.lstrip('/'), types[0])
            if msgtype not in types:
                if self.skipped_types.get(topic) != types:
                    self.log(f'warning: {topic} has type {types}, the contract says {msgtype}; '
                             'not recorded')
                    self.skipped_types[topic] = types
                continue
            cls = message_class(msgtype)
            if cls is None or msgtype not in suite_typestore().fielddefs:
                if self.skipped_types.get(topic) != types:
                    self.log(f'warning: type {msgtype} of {topic} is unknown here; not recorded')
                    self.skipped_types[topic] = types
                continue
            publishers = self.node.get_publishers_info_by_topic(topic)
            reliable = not publishers or any(
                p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in publishers)
            self.writer.add_topic(topic, msgtype)
            if msgtype in SAMPLE_SPAN_READERS:
                self.gaps[topic] = IndexGapCounter(SAMPLE_SPAN_READERS[msgtype])
            callback = self.callback_for(topic)
            sub = None
            if self.lost_events_wanted:
                events = SubscriptionEventCallbacks(message_lost=self._lost(topic))
                try:
                    sub = self.node.create_subscription(cls, topic, callback,
                                                        sample_qos(reliable), raw=True,
                                                        event_callbacks=events)
                except Exception:   # middleware without the message-lost event
                    sub = None
            if sub is None:
                sub = self.node.create_subscription(cls, topic, callback, sample_qos(reliable),
                                                    raw=True)
            self.subscriptions[topic] = sub
            self.log(f'subscribed {topic} [{msgtype}]'
                     + ('' if reliable else ' (best effort, as its publishers)'))

    def callback_for(self, topic):
        pending = self.pending
        clock = time.time_ns

        def receive(data):
            pending.append((topic, clock(), data))
        return receive

    def _lost(self, topic):
        def lost(info):
            self.lost_events[topic] += int(getattr(info, 'total_count_change', 1))
        return lost

    def drain(self) -> None:
        """Write every pending message (and update the loss accounting)."""
        pending = self.pending
        self.max_backlog = max(self.max_backlog, len(pending))
        write = self.writer.write
        gaps = self.gaps
        counts = self.counts
        while pending:
            topic, stamp, data = pending.popleft()
            write(topic, stamp, data)
            counts[topic] += 1
            counter = gaps.get(topic)
            if counter is not None:
                counter.add_raw(data)
        self.written = sum(counts.values())

    def thinned(self) -> dict[str, str]:
        """Per-sample topic -> the batch topic that carries all its samples: a recorded
        batch topic of the matching type, in the same namespace, that has brought samples."""
        types = self.writer.topics
        out = {}
        for topic in self.gaps:
            batch_type = BATCH_OF.get(types.get(topic))
            namespace = topic.rsplit('/', 1)[0]
            for other, counter in self.gaps.items():
                if types.get(other) == batch_type and counter.received \
                        and other.rsplit('/', 1)[0] == namespace:
                    out[topic] = other
        return out

    def counted(self) -> dict:
        """The gap counters whose gaps are losses (every one but the thinned topics')."""
        thinned = self.thinned()
        return {t: g for t, g in self.gaps.items() if t not in thinned}

    def missing(self) -> int:
        return sum(g.missing for g in self.counted().values())

    def progress(self, message_class):
        """What has been written, as a RecorderProgress message."""
        msg = message_class(recorder=self.node.get_fully_qualified_name())
        msg.header.stamp = self.node.get_clock().now().to_msg()
        # Only topics this recorder has matched a publisher on: a lockstep simulator waits
        # for its topic to be listed before sample 0, so nothing is sent before the match.
        names = sorted(t for t in self.gaps
                       if t in self.subscriptions
                       and self.subscriptions[t].get_publisher_count() > 0)
        msg.topics = names
        msg.last_sample_index = [-1 if self.gaps[t].last is None else int(self.gaps[t].last)
                                 for t in names]
        msg.samples_written = [int(self.gaps[t].received) for t in names]
        msg.missing_samples = int(self.missing())
        return msg

    @staticmethod
    def custom_data(report: dict) -> dict:
        """The recording's counts for the bag's metadata (custom_data, strings): samples
        and missing samples per counted topic, and whether none were missing."""
        import json
        missing = report['missing_samples']
        return {'iso_record.samples': json.dumps(report['samples'], sort_keys=True),
                'iso_record.missing_samples': json.dumps(missing, sort_keys=True),
                'iso_record.complete': 'true' if not any(missing.values()) else 'false'}

    def report(self) -> dict:
        counted = self.counted()
        return {'messages': self.written, 'per_topic': dict(self.counts),
                'samples': {t: g.received for t, g in self.gaps.items()},
                'missing_samples': {t: g.missing for t, g in counted.items()},
                'thinned': self.thinned(),
                'source_restarts': {t: g.restarts for t, g in counted.items()},
                'dds_lost': dict(self.lost_events), 'max_writer_backlog': self.max_backlog}


def main(argv=None) -> int:
    args = parse_args(argv)
    writer = BagWriter(args.output, storage=args.storage,
                       split_size_bytes=None if args.split_size is None
                       else int(args.split_size * 1e6),
                       split_duration_s=args.split_duration)
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.signals import SignalHandlerOptions

    from .ros_common import StopFlag

    stop = StopFlag()
    rclpy.init(args=['--ros-args', *args.ros_args] if args.ros_args else None,
               signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node('iso_recorder')
    if args.executor == 'events':
        executor = EventsExecutor()
    else:
        from rclpy.executors import SingleThreadedExecutor
        executor = SingleThreadedExecutor()
    executor.add_node(node)

    def log(text):
        print(text, flush=True)

    recorder = Recorder(node, writer, args.topics or contract.SESSION_TOPICS, log)
    from iso_interfaces.msg import RecorderProgress
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    progress_pub = node.create_publisher(RecorderProgress, contract.RECORDER_PROGRESS_TOPIC,
                                         QoSProfile(depth=1,
                                                    reliability=ReliabilityPolicy.RELIABLE))
    progress_sent = [None, 0.0]          # (what was last published, when)

    def publish_progress(now):
        state = (recorder.written, len(recorder.gaps),
                 sum(sub.get_publisher_count() for sub in recorder.subscriptions.values()))
        if state != progress_sent[0] or now - progress_sent[1] >= 0.5:
            progress_pub.publish(recorder.progress(RecorderProgress))
            progress_sent[:] = [state, now]

    # The middleware's 'message lost' event hangs rclpy's EventsExecutor (this wheel) in
    # spin_once once messages are lost in a burst: only the SingleThreadedExecutor gets it.
    recorder.lost_events_wanted = args.executor == 'single'
    log(f'{PROG}: recording to {args.output} ({args.storage}); topics: '
        f'{" ".join(recorder.wanted)}')
    start = time.monotonic()
    next_scan = next_flush = start
    next_progress = start + (args.progress_s or float('inf'))
    last_count, last_time = 0, start
    try:
        recorder.rescan()
        while not stop:
            executor.spin_once(timeout_sec=0.01)
            if recorder.pending:
                recorder.drain()
            now = time.monotonic()
            publish_progress(now)
            if now >= next_scan:
                recorder.rescan()
                next_scan = now + args.rescan_s
            if now >= next_flush:
                writer.flush()
                next_flush = now + args.flush_s
            if now >= next_progress:
                rate = (recorder.written - last_count) / (now - last_time)
                last_count, last_time = recorder.written, now
                log(f'recording: {recorder.written} messages ({rate:.0f}/s), '
                    f'{len(recorder.subscriptions)} topics, missing samples '
                    f'{recorder.missing()}, writer backlog max {recorder.max_backlog}')
                next_progress = now + args.progress_s
            if args.duration is not None and now - start >= args.duration:
                break
    finally:
        # Take what the middleware has already received: spin until nothing new has come
        # for QUIET_S (at most DRAIN_MAX_S), so the bag ends with the last message sent.
        quiet_until = time.monotonic() + QUIET_S
        give_up = time.monotonic() + DRAIN_MAX_S
        while time.monotonic() < min(quiet_until, give_up):
            before = recorder.written + len(recorder.pending)
            executor.spin_once(timeout_sec=0.01)
            recorder.drain()
            if recorder.written > before:
                quiet_until = time.monotonic() + QUIET_S
        recorder.drain()
        report = recorder.report()
        for key, value in recorder.custom_data(report).items():
            writer.set_custom_data(key, value)
        writer.close()
        thinned = (f'; thinned (every sample in a batch topic, gaps not counted) '
                   f'{report["thinned"]}' if report['thinned'] else '')
        log(f'{PROG}: closed {args.output}: {report["messages"]} messages; per topic '
            f'{report["per_topic"]}; samples {report["samples"]}; missing samples '
            f'{report["missing_samples"]}{thinned}; DDS lost {report["dds_lost"]}; '
            f'writer backlog max {report["max_writer_backlog"]}')
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    disagreement = verify_bag(args.output, recorder)
    if disagreement:
        log(f'{PROG}: error: the bag does not hold what was recorded: {disagreement}')
        return 1
    return 0


def verify_bag(path, recorder: Recorder) -> str:
    """Read the closed bag back: '' if it holds exactly the samples the recorder counted per
    topic, else what differs."""
    from .. import open_bag

    counters = {topic: IndexGapCounter(counter.span_reader)
                for topic, counter in recorder.gaps.items()}
    with open_bag(path) as bag:
        for topic, _type, _stamp, data in bag.raw_messages(list(counters)):
            counters[topic].add_raw(data)
    differ = [f'{topic}: {counters[topic].received} samples in the bag, '
              f'{counter.received} recorded'
              for topic, counter in recorder.gaps.items()
              if counters[topic].received != counter.received]
    return '; '.join(differ)


def entry(argv=None) -> int:
    sys.exit(run(PROG, main, argv))
