"""Echo node for test_interfaces.py: a second process on real DDS.

Republishes every ActuatorCommand from --in-topic unchanged on --out-topic, and
serves SetPayload on --service, answering with values derived from the request
(so the test can check every response field):
  success = True, message = 'mass=<repr(mass)>',
  natural_frequencies_hz = mass * [1..6], g_p = inertia[0:6], g_i = inertia[3:9],
  g_ii = [x, y, z, -x, -y, -z] of center_of_mass, psi_condition_number = mass + z.
Prints READY once its endpoints exist. Exits 0 on SIGINT.
"""
import argparse

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from iso_interfaces.msg import ActuatorCommand
from iso_interfaces.srv import SetPayload

READY = 'READY'


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--in-topic', required=True)
    parser.add_argument('--out-topic', required=True)
    parser.add_argument('--service', required=True)
    args = parser.parse_args()

    rclpy.init()
    node = rclpy.create_node('iso_test_echo')
    qos = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                     reliability=ReliabilityPolicy.RELIABLE)
    publisher = node.create_publisher(ActuatorCommand, args.out_topic, qos)
    node.create_subscription(ActuatorCommand, args.in_topic, publisher.publish, qos)

    def set_payload(request, response):
        com = request.center_of_mass
        response.success = True
        response.message = f'mass={request.mass!r}'
        response.natural_frequencies_hz = [request.mass * i for i in range(1, 7)]
        response.g_p = list(request.inertia[0:6])
        response.g_i = list(request.inertia[3:9])
        response.g_ii = [com.x, com.y, com.z, -com.x, -com.y, -com.z]
        response.psi_condition_number = request.mass + com.z
        return response

    node.create_service(SetPayload, args.service, set_payload)
    print(READY, flush=True)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
