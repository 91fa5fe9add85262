"""A node that keeps every SensorFrame and ActuatorCommand of a run, indexed by sample.

For the demo and the tests: it runs on its own EventsExecutor in the caller's process and
fills preallocated arrays; lockstep stamps start at 0, so a stamp gives its sample index
(a command may arrive before its frame: they travel on different topics).

It reports what it has received on recorder/progress as iso_record does, so a lockstep
simulator that waits for its subscribers (wait_for_subscribers) never runs further ahead of
it than its queues hold: on a loaded machine the probe holds the simulation back instead
of losing frames.
"""

from __future__ import annotations

import time

import numpy as np
import rclpy
from iso_controller import topics
from iso_controller.topics import stamp_to_ns
from iso_interfaces.msg import ActuatorCommand, RecorderProgress, SensorFrame
from rclpy.experimental import EventsExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy


class FrameCollector:
    """Arrays leg_force, base_accel, payload_accel, command: (capacity, 6), NaN until seen."""

    def __init__(self, context, capacity: int, sample_rate_hz: float,
                 name: str = 'iso_frame_collector'):
        self.node = rclpy.create_node(name, context=context)
        self.executor = EventsExecutor(context=context)
        self.executor.add_node(self.node)
        self.capacity = int(capacity)
        self.sample_rate_hz = float(sample_rate_hz)
        shape = (self.capacity, 6)
        self.leg_force = np.full(shape, np.nan)
        self.base_accel = np.full(shape, np.nan)
        self.payload_accel = np.full(shape, np.nan)
        self.command = np.full(shape, np.nan)
        self.frame_stamp_ns = np.zeros(self.capacity, dtype=np.int64)
        self.frames = 0
        self.commands = 0
        self.last_index = -1
        self.last_command_index = -1
        qos = QoSProfile(depth=topics.SAMPLE_QUEUE_DEPTH, reliability=ReliabilityPolicy.RELIABLE)
        self._progress_pub = self.node.create_publisher(
            RecorderProgress, topics.RECORDER_PROGRESS_TOPIC,
            QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE))
        self._progress_sent = (None, 0.0)
        self.node.create_subscription(SensorFrame, topics.SENSOR_FRAME_TOPIC, self._on_frame,
                                      qos)
        self.node.create_subscription(ActuatorCommand, topics.ACTUATOR_COMMAND_TOPIC,
                                      self._on_command, qos)

    def _on_frame(self, msg: SensorFrame) -> None:
        i = msg.sample_index
        if i > self.last_index:          # also beyond capacity: the progress it reports
            self.last_index = i
        if i >= self.capacity:
            return
        self.leg_force[i] = msg.leg_force
        self.base_accel[i] = msg.base_accel
        self.payload_accel[i] = msg.payload_accel
        self.frame_stamp_ns[i] = stamp_to_ns(msg.header.stamp)
        self.frames += 1

    def _on_command(self, msg: ActuatorCommand) -> None:
        i = round(stamp_to_ns(msg.header.stamp) * self.sample_rate_hz / 1e9)
        if 0 <= i < self.capacity:
            self.command[i] = msg.force
        self.commands += 1
        if i > self.last_command_index:   # also beyond capacity
            self.last_command_index = i

    def _spin_once(self) -> None:
        self.executor.spin_once(timeout_sec=0.01)
        state = (self.last_index, self.last_command_index)
        now = time.monotonic()
        if state != self._progress_sent[0] or now - self._progress_sent[1] >= 0.5:
            msg = RecorderProgress(recorder=self.node.get_fully_qualified_name(),
                                   topics=['/' + topics.SENSOR_FRAME_TOPIC,
                                           '/' + topics.ACTUATOR_COMMAND_TOPIC],
                                   last_sample_index=[int(v) for v in state],
                                   samples_written=[self.frames, self.commands])
            self._progress_pub.publish(msg)
            self._progress_sent = (state, now)

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self._spin_once()

    def spin_until(self, predicate, timeout: float, what: str) -> None:
        """Spin until predicate() holds; TimeoutError naming `what` otherwise."""
        end = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > end:
                raise TimeoutError(f'timed out after {timeout:g} s waiting for {what}')
            self._spin_once()

    def wait_for_sample(self, index: int, timeout: float = 120.0) -> None:
        self.spin_until(lambda: self.last_index >= index, timeout,
                        f'sample {index} (last seen {self.last_index})')

    def wait_for_publisher(self, topic: str, timeout: float = 20.0) -> None:
        self.spin_until(lambda: self.node.count_publishers(topic) > 0, timeout,
                        f'a publisher on {topic}')
        self.spin_for(0.5)          # matching completes a little after discovery

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
