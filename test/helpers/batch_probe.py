"""The test side of an in-process loop: collects every sample of the batch topics over DDS
and calls the controller's parameters and services while it keeps receiving."""
from __future__ import annotations

import time

import numpy as np
import rclpy
from iso_controller import topics
from iso_interfaces.msg import ActuatorCommandBatch, SensorFrameBatch
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy


class BatchProbe:
    def __init__(self, context, name='batch_probe'):
        self.node = rclpy.create_node(name, context=context)
        qos = QoSProfile(depth=500, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.RELIABLE)
        self.frames, self.commands = [], []
        self.command_arrivals = []          # time.monotonic() at each command batch, s
        self.node.create_subscription(SensorFrameBatch, topics.SENSOR_FRAME_BATCH_TOPIC,
                                      self.frames.append, qos)
        self.node.create_subscription(ActuatorCommandBatch,
                                      topics.ACTUATOR_COMMAND_BATCH_TOPIC,
                                      self._on_commands, qos)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)

    def _on_commands(self, msg):
        self.commands.append(msg)
        self.command_arrivals.append(time.monotonic())

    def spin(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.02)

    def spin_until(self, predicate, timeout, what):
        end = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > end:
                raise AssertionError(f'timed out after {timeout} s waiting for {what}')
            self.executor.spin_once(timeout_sec=0.02)

    def wait_for_publisher(self, timeout=20.0):
        self.spin_until(lambda: self.node.count_publishers(
            topics.ACTUATOR_COMMAND_BATCH_TOPIC) > 0, timeout, 'the batch publisher')
        self.spin(1.0)                       # matching completes after the count

    def samples(self) -> int:
        return sum(m.count for m in self.commands)

    def arrays(self):
        """index, leg_force (N, 6), payload_accel, base_accel, command (N, 6), action,
        safe_state."""
        index = np.concatenate([m.first_sample_index + np.arange(m.count)
                                for m in self.commands]) if self.commands else np.zeros(0)
        command = np.concatenate([np.asarray(m.force).reshape(-1, 6) for m in self.commands])
        action = np.concatenate([np.frombuffer(bytes(m.action), np.uint8)
                                 for m in self.commands])
        safe_state = np.concatenate([np.asarray(m.safe_state, dtype=bool)
                                     for m in self.commands])
        frame_index = np.concatenate([m.first_sample_index + np.arange(m.count)
                                      for m in self.frames])
        leg = np.concatenate([np.asarray(m.leg_force).reshape(-1, 6) for m in self.frames])
        payload = np.concatenate([np.asarray(m.payload_accel).reshape(-1, 6)
                                  for m in self.frames])
        base = np.concatenate([np.asarray(m.base_accel).reshape(-1, 6) for m in self.frames])
        return dict(index=index.astype(np.int64), command=command, action=action,
                    safe_state=safe_state,
                    frame_index=frame_index.astype(np.int64), leg_force=leg,
                    payload_accel=payload, base_accel=base)

    def set_parameters(self, target, timeout=10.0, **values):
        client = self.node.create_client(SetParameters, f'/{target}/set_parameters')
        self.spin_until(client.service_is_ready, timeout, f'{target} parameters')
        request = SetParameters.Request(parameters=[
            Parameter(name, value=value).to_parameter_msg() for name, value in values.items()])
        future = client.call_async(request)
        self.spin_until(future.done, timeout, 'the parameter reply')
        return future.result().results

    def call(self, srv_type, name, request, timeout=10.0):
        client = self.node.create_client(srv_type, name)
        self.spin_until(client.service_is_ready, timeout, name)
        future = client.call_async(request)
        self.spin_until(future.done, timeout, f'{name} reply')
        return future.result()

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()


__all__ = ['BatchProbe', 'ParameterMsg']
