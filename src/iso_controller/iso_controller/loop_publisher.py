"""Publishing an in-process loop's records: every sample in batches, every N-th on the
per-sample topics. Runs in the ROS thread, off the loop (core/loop.py's SampleRecords).

  sensor_frame_batch, actuator_command_batch   every sample (SensorFrameBatch,
                                               ActuatorCommandBatch), one message per drain
  sensor_frame, actuator_command, legs/leg_<i>/force, base/imu, payload/imu
                                               every `every`-th sample (live views), with
                                               the same stamps and values as the rig's
                                               topic path publishes

The per-sample messages are made once and refilled (allocation is much of their cost), and
the standard WrenchStamped/Imu are filled by StandardTopics, the one place that knows how
the suite's samples map onto the standard messages.
"""

from __future__ import annotations

import array
import dataclasses

import numpy as np
from geometry_msgs.msg import WrenchStamped
from iso_interfaces.msg import (ActuatorCommand, ActuatorCommandBatch, SensorFrame,
                                SensorFrameBatch)
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu

from . import topics
from .core.loop import RecordBatch, SampleRecords
from .topics import set_stamp

__all__ = ['LoopPublisher', 'StandardTopics', 'sample_qos', 'batch_qos']


def sample_qos() -> QoSProfile:
    """The per-sample topics' QoS (reliable, keep last SAMPLE_QUEUE_DEPTH)."""
    return QoSProfile(depth=topics.SAMPLE_QUEUE_DEPTH, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE)


def batch_qos() -> QoSProfile:
    """The batch topics' QoS: reliable, a few seconds of batches kept for a slow reader."""
    return QoSProfile(depth=500, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE)


class StandardTopics:
    """The six leg WrenchStamped and the two plate Imu of one sample, prefilled once: the
    one place that maps the suite's samples onto the standard messages (the simulator, the
    bridge and the in-process loop's publisher all publish through it).

    legs, imu: which of the two groups to publish (both by default)."""

    def __init__(self, node, qos, base_frame: str = topics.BASE_FRAME,
                 payload_frame: str = topics.PAYLOAD_FRAME, legs: bool = True,
                 imu: bool = True):
        self.leg_pubs = [node.create_publisher(WrenchStamped, t, qos)
                         for t in topics.LEG_FORCE_TOPICS] if legs else []
        self.imu_pubs = [node.create_publisher(Imu, t, qos)
                         for t in (topics.BASE_IMU_TOPIC, topics.PAYLOAD_IMU_TOPIC)] \
            if imu else []
        self._legs = []
        for frame in topics.LEG_FRAMES:
            msg = WrenchStamped()
            msg.header.frame_id = frame
            self._legs.append(msg)
        self._imus = []
        for frame in (base_frame, payload_frame):
            msg = Imu()
            msg.header.frame_id = frame
            msg.orientation_covariance[0] = -1.0        # not measured (the message's rule)
            msg.angular_velocity_covariance[0] = -1.0
            self._imus.append(msg)

    def publish(self, stamp_ns: int, leg_force, base_accel, payload_accel,
                skip_legs=()) -> None:
        """Publish one sample; legs in skip_legs (0-based) are left out (a cut sensor)."""
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        for leg, (pub, msg) in enumerate(zip(self.leg_pubs, self._legs)):
            if leg in skip_legs:
                continue
            msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nsec
            msg.wrench.force.z = float(leg_force[leg])
            pub.publish(msg)
        for pub, msg, accel in zip(self.imu_pubs, self._imus, (base_accel, payload_accel)):
            msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nsec
            a = msg.linear_acceleration
            a.x, a.y, a.z = float(accel[0]), float(accel[1]), float(accel[2])
            pub.publish(msg)


def _doubles(values: np.ndarray) -> array.array:
    out = array.array('d')
    out.frombytes(np.ascontiguousarray(values, dtype=np.float64).tobytes())
    return out


def _int64s(values: np.ndarray) -> array.array:
    out = array.array('q')
    out.frombytes(np.ascontiguousarray(values, dtype=np.int64).tobytes())
    return out


class LoopPublisher:
    """Drains a SampleRecords ring into the session topics. Call drain() from the node's
    thread (a timer); it never blocks the loop.

    Args:
        node: the node that owns the publishers.
        records: the loop's ring.
        every: publish every `every`-th sample on the per-sample topics (0: none).
        standard: also the leg WrenchStamped and plate Imu topics at that decimation.
        max_batch: samples per batch message at most.

    min_batch: a batch waits until this many samples are recorded (1: none; see
    carry_lead).
    """

    def __init__(self, node, records: SampleRecords, every: int = 100, standard: bool = True,
                 max_batch: int = 2000, base_frame: str = topics.BASE_FRAME,
                 payload_frame: str = topics.PAYLOAD_FRAME):
        if every < 0:
            raise ValueError(f'every must be >= 0, got {every}')
        self.records = records
        self.every = int(every)
        self.max_batch = int(max_batch)
        qos, bqos = sample_qos(), batch_qos()
        self.frame_batch_pub = node.create_publisher(SensorFrameBatch,
                                                     topics.SENSOR_FRAME_BATCH_TOPIC, bqos)
        self.command_batch_pub = node.create_publisher(
            ActuatorCommandBatch, topics.ACTUATOR_COMMAND_BATCH_TOPIC, bqos)
        self.frame_pub = node.create_publisher(SensorFrame, topics.SENSOR_FRAME_TOPIC, qos)
        self.command_pub = node.create_publisher(ActuatorCommand,
                                                 topics.ACTUATOR_COMMAND_TOPIC, qos)
        self.standard = StandardTopics(node, qos, base_frame, payload_frame) \
            if standard and self.every else None
        self._frame = SensorFrame()
        self._frame.header.frame_id = topics.RIG_FRAME
        self._command = ActuatorCommand()
        self._command.header.frame_id = topics.RIG_FRAME
        self.published_samples = 0
        self.batches = 0
        self.min_batch = 1

    def carry_lead(self, lead_samples: int) -> None:
        """Batch so that `lead_samples` unacknowledged samples (a lockstep source's
        recorder_lead_samples) fit in half the batch topics' history. That history holds
        batches, not samples, and a drain racing a lockstep loop publishes batches of a few
        samples each: 500 batches of 6 to 30 samples held 3 000 to 15 000 samples, not the
        lead's 20 000, so a frozen recorder lost the rest."""
        self.min_batch = max(1, -(-int(lead_samples) // (batch_qos().depth // 2)))

    def drain(self) -> int:
        """Publish what was recorded up to this call, in batches of at least min_batch
        samples (the rest waits for the next call); returns the samples published.

        One pass up to the rows written when it starts: a drain that went on while a
        lockstep loop kept writing chased it with batches of a few samples each (about 300
        batch messages a second, not the one per call that docs/loop.md promises)."""
        total = 0
        records = self.records
        end = records.written
        while end - records.read >= self.min_batch:
            batch = records.drain(min(self.max_batch, end - records.read))
            if batch is None:
                return total
            # A batch message's rows are consecutive samples (row k answers
            # first_sample_index + k): a sequence jump at the target starts a new message.
            for run in _consecutive_runs(batch):
                self._publish_batch(run)
            if self.every:
                self._publish_samples(batch)
            total += batch.count
            self.published_samples += batch.count
        return total

    def _publish_batch(self, b: RecordBatch) -> None:
        first_stamp = int(b.stamp_ns[0])
        frames = SensorFrameBatch()
        set_stamp(frames.header.stamp, first_stamp)
        frames.header.frame_id = topics.RIG_FRAME
        frames.first_sample_index = int(b.index[0])
        frames.count = b.count
        frames.stamp_ns = _int64s(b.stamp_ns)
        frames.leg_force = _doubles(b.leg_force)
        frames.applied_force = _doubles(b.applied_force)
        frames.base_accel = _doubles(b.base_accel)
        frames.payload_accel = _doubles(b.payload_accel)
        commands = ActuatorCommandBatch()
        set_stamp(commands.header.stamp, first_stamp)
        commands.header.frame_id = topics.RIG_FRAME
        commands.first_sample_index = int(b.index[0])
        commands.count = b.count
        commands.stamp_ns = frames.stamp_ns
        commands.force = _doubles(b.command)
        commands.safe_state = b.safe_state.tolist()
        commands.action = array.array('B', b.action.tobytes())
        commands.within_period = b.within_period.tolist()
        commands.latency_ns = _int64s(b.latency_ns)
        self.frame_batch_pub.publish(frames)
        self.command_batch_pub.publish(commands)
        self.batches += 1

    def _publish_samples(self, b: RecordBatch) -> None:
        rows = np.flatnonzero(b.index % self.every == 0)
        frame, command = self._frame, self._command
        for k in rows:
            stamp = int(b.stamp_ns[k])
            set_stamp(frame.header.stamp, stamp)
            frame.sample_index = int(b.index[k])
            frame.leg_force = b.leg_force[k]
            frame.applied_force = b.applied_force[k]
            frame.base_accel = b.base_accel[k]
            frame.payload_accel = b.payload_accel[k]
            self.frame_pub.publish(frame)
            set_stamp(command.header.stamp, stamp)
            command.sample_index = int(b.index[k])
            command.force = b.command[k]
            command.safe_state = bool(b.safe_state[k])
            self.command_pub.publish(command)
            if self.standard is not None:
                self.standard.publish(stamp, b.leg_force[k], b.base_accel[k],
                                      b.payload_accel[k])


def _consecutive_runs(batch: RecordBatch):
    """The batch cut where its sample indices are not consecutive."""
    cuts = np.flatnonzero(np.diff(batch.index) != 1) + 1
    if not cuts.size:
        yield batch
        return
    for rows in np.split(np.arange(batch.count), cuts):
        yield RecordBatch(**{f.name: getattr(batch, f.name)[rows]
                             for f in dataclasses.fields(RecordBatch)})
