"""A test-side node that watches the loop: every SensorFrame and ActuatorCommand by sample.

Runs in the test process on its own EventsExecutor (spin_once loop, as the nodes do), and
offers blocking helpers to wait for samples, call services and set parameters while it
keeps receiving.
"""
from __future__ import annotations

import time

import numpy as np
import rclpy
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.experimental import EventsExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy

from iso_controller import topics
from iso_interfaces.msg import ActuatorCommand, ControllerStatus, SensorFrame


class LoopProbe:
    def __init__(self, context, capacity: int, name: str = 'loop_probe'):
        self.node = rclpy.create_node(name, context=context)
        self.executor = EventsExecutor(context=context)
        self.executor.add_node(self.node)
        self.capacity = capacity
        self.leg_force = np.full((capacity, 6), np.nan)
        self.base_accel = np.full((capacity, 6), np.nan)
        self.payload_accel = np.full((capacity, 6), np.nan)
        self.command = np.full((capacity, 6), np.nan)
        self.frame_stamp_ns = np.zeros(capacity, dtype=np.int64)
        self.command_stamp_ns = {}
        self.frames = 0
        self.commands = 0
        self.last_index = -1
        self.status = None
        qos = QoSProfile(depth=topics.SAMPLE_QUEUE_DEPTH, reliability=ReliabilityPolicy.RELIABLE)
        self.node.create_subscription(SensorFrame, topics.SENSOR_FRAME_TOPIC, self._on_frame, qos)
        self.node.create_subscription(ActuatorCommand, topics.ACTUATOR_COMMAND_TOPIC,
                                      self._on_command, qos)
        self.node.create_subscription(ControllerStatus, topics.CONTROLLER_STATUS_TOPIC,
                                      self._on_status, 10)
        self._stamp_to_index = {}

    def _on_frame(self, msg: SensorFrame) -> None:
        i = msg.sample_index
        if i >= self.capacity:
            return
        self.leg_force[i] = msg.leg_force
        self.base_accel[i] = msg.base_accel
        self.payload_accel[i] = msg.payload_accel
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        self.frame_stamp_ns[i] = stamp
        self._stamp_to_index[stamp] = i
        self.frames += 1
        self.last_index = max(self.last_index, i)

    def _on_command(self, msg: ActuatorCommand) -> None:
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        i = self._stamp_to_index.get(stamp)
        if i is not None:
            self.command[i] = msg.force
        self.commands += 1

    def _on_status(self, msg: ControllerStatus) -> None:
        self.status = msg

    # -- waiting ------------------------------------------------------------------------
    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)

    def spin_until(self, predicate, timeout: float, what: str) -> None:
        end = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > end:
                raise AssertionError(f'timed out after {timeout} s waiting for {what}')
            self.executor.spin_once(timeout_sec=0.01)

    def wait_for_sample(self, index: int, timeout: float = 120.0) -> None:
        self.spin_until(lambda: self.last_index >= index, timeout, f'sample {index} '
                        f'(last seen {self.last_index})')

    def wait_for_publisher(self, topic: str, timeout: float = 20.0) -> None:
        self.spin_until(lambda: self.node.count_publishers(topic) > 0, timeout,
                        f'a publisher on {topic}')
        self.spin_for(0.5)

    def call(self, client, request, timeout: float = 20.0):
        self.spin_until(lambda: client.service_is_ready(), timeout,
                        f'service {client.srv_name}')
        future = client.call_async(request)
        self.spin_until(future.done, timeout, f'reply of {client.srv_name}')
        return future.result()

    # -- parameters of another node ----------------------------------------------------
    def set_parameters(self, node_name: str, **values):
        client = self.node.create_client(SetParameters, f'/{node_name}/set_parameters')
        request = SetParameters.Request()
        request.parameters = [Parameter(k, value=v).to_parameter_msg()
                              for k, v in values.items()]
        results = self.call(client, request).results
        self.node.destroy_client(client)
        return results

    def get_parameters(self, node_name: str, *names):
        client = self.node.create_client(GetParameters, f'/{node_name}/get_parameters')
        request = GetParameters.Request(names=list(names))
        values = self.call(client, request).values
        self.node.destroy_client(client)
        return [Parameter.from_parameter_msg(ParameterMsg(name=n, value=v)).value
                for n, v in zip(names, values)]

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
