"""ROS side of test_lab_network.py, run inside a network namespace (ip netns exec).

--mode present: find the controller node --node over DDS, as a workstation would:
    wait for its controller/status, get corner_frequency_hz, set it to --set-corner,
    try a refused value (-1), get it again, wait until a status message carries the new
    value and until --wait-topic is in the graph.
--mode absent: wait until node --beacon is seen (proof that discovery works from here),
    then keep looking for --node for --window seconds more; report what was seen.
--mode beacon: a node named --beacon that publishes std_msgs/String on 'lab_beacon'
    until SIGINT; prints READY.
present and absent print one line 'RESULT <json>' and exit 0 whatever they found: the
test decides. Waits end at --timeout (generous: no timing is asserted).
"""
import argparse
import json
import os
import sys
import time
from pathlib import Path

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from std_msgs.msg import String

from iso_interfaces.msg import ControllerStatus

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from conftest import inet_sockets  # noqa: E402  (test/conftest.py: sockets from /proc)

PARAM = 'corner_frequency_hz'


class Client:

    def __init__(self, target, timeout):
        self.node = rclpy.create_node('iso_lab_client')
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.target = target
        self.timeout = timeout
        self.status = []
        self.node.create_subscription(ControllerStatus, 'controller/status',
                                      self.status.append, 10)
        self.params = AsyncParameterClient(self.node, target)

    def spin_until(self, done, timeout=None):
        deadline = time.monotonic() + (self.timeout if timeout is None else timeout)
        while not done() and time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)
        return bool(done())

    def call(self, future):
        self.executor.spin_until_future_complete(future, timeout_sec=self.timeout)
        return future.result() if future.done() else None

    def get(self):
        response = self.call(self.params.get_parameters([PARAM]))
        return None if response is None else response.values[0].double_value

    def set(self, value):
        response = self.call(self.params.set_parameters(
            [Parameter(PARAM, Parameter.Type.DOUBLE, value)]))
        if response is None:
            return None, 'no answer'
        return response.results[0].successful, response.results[0].reason

    def nodes(self):
        return sorted(ns.rstrip('/') + '/' + name
                      for name, ns in self.node.get_node_names_and_namespaces())

    def topics(self):
        return sorted(name for name, _ in self.node.get_topic_names_and_types())


def present(client, args):
    result = {'status_seen': client.spin_until(lambda: client.status)}
    result['first_corner'] = client.status[0].corner_frequency_hz if client.status else None
    result['services_ready'] = client.params.wait_for_services(timeout_sec=args.timeout)
    if result['services_ready']:
        result['got'] = client.get()
        if args.set_corner is not None:
            result['set_ok'], result['set_reason'] = client.set(args.set_corner)
            result['refused_ok'], result['refused_reason'] = client.set(-1.0)
            result['after'] = client.get()
            result['status_after'] = client.spin_until(
                lambda: client.status and client.status[-1].corner_frequency_hz == args.set_corner)
    if args.wait_topic:
        client.spin_until(lambda: args.wait_topic in client.topics())
    result['nodes'] = client.nodes()
    result['topics'] = client.topics()
    return result


def absent(client, args):
    result = {'beacon_seen': client.spin_until(lambda: args.beacon in client.nodes())}
    client.spin_until(lambda: False, timeout=args.window)    # look for --node meanwhile
    result['status_count'] = len(client.status)
    result['services_ready'] = client.params.services_are_ready()
    result['nodes'] = client.nodes()
    result['topics'] = client.topics()
    return result


def beacon(name):
    node = rclpy.create_node(name.lstrip('/'))
    publisher = node.create_publisher(String, 'lab_beacon', 10)
    node.create_timer(0.2, lambda: publisher.publish(String(data=name)))
    print('READY', flush=True)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    node.destroy_node()


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--mode', choices=('present', 'absent', 'beacon'), required=True)
    parser.add_argument('--node', default='/iso_controller')
    parser.add_argument('--beacon', default='/iso_lab_beacon')
    parser.add_argument('--set-corner', type=float)
    parser.add_argument('--wait-topic')
    parser.add_argument('--timeout', type=float, default=60.0)
    parser.add_argument('--window', type=float, default=10.0)
    args = parser.parse_args()

    rclpy.init()
    try:
        if args.mode == 'beacon':
            beacon(args.beacon)
            return 0
        client = Client(args.node, args.timeout)
        result = present(client, args) if args.mode == 'present' else absent(client, args)
        result['sockets'] = sorted({addr for _, addr, _ in inet_sockets(os.getpid())})
        print('RESULT ' + json.dumps(result), flush=True)
        client.node.destroy_node()
        return 0
    finally:
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())
