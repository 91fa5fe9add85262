"""The test-side loop observer: FrameCollector (frame_collector.py beside it) plus
nodes' services and parameters while it keeps receiving.
"""
from __future__ import annotations

from iso_controller import topics
from iso_interfaces.msg import ControllerStatus
from frame_collector import FrameCollector
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.parameter import Parameter


class LoopProbe(FrameCollector):
    def __init__(self, context, capacity: int, name: str = 'loop_probe',
                 sample_rate_hz: float = 10000.0):
        super().__init__(context, capacity, sample_rate_hz, name)
        self.status = None
        self.node.create_subscription(ControllerStatus, topics.CONTROLLER_STATUS_TOPIC,
                                      self._on_status, 10)

    def _on_status(self, msg: ControllerStatus) -> None:
        self.status = msg

    def spin_until(self, predicate, timeout: float, what: str) -> None:
        try:
            super().spin_until(predicate, timeout, what)
        except TimeoutError as error:
            raise AssertionError(str(error)) from None

    def call(self, client, request, timeout: float = 20.0):
        self.spin_until(lambda: client.service_is_ready(), timeout,
                        f'service {client.srv_name}')
        future = client.call_async(request)
        self.spin_until(future.done, timeout, f'reply of {client.srv_name}')
        return future.result()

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
