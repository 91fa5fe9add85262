"""iso_interfaces over real DDS, between two processes, on loopback only.

An echo node (test/helpers/echo_node.py, run with this venv's python) republishes
ActuatorCommand and serves SetPayload; this process publishes, calls, and checks
every field. Fails (does not skip) if iso_interfaces is not built: its import is
at the top of the module.
"""
import math
import os
import sys
import time
import uuid
from pathlib import Path

import pytest
import rclpy
from geometry_msgs.msg import Point
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from iso_interfaces.msg import ActuatorCommand, ControllerStatus
from iso_interfaces.srv import SetPayload

from conftest import RosProcess, inet_sockets

ECHO_NODE = Path(__file__).resolve().parent / 'helpers' / 'echo_node.py'
TIMEOUT = 20.0  # s; discovery takes ~0.5 s here, the rest is margin for a loaded machine
QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST,
                 reliability=ReliabilityPolicy.RELIABLE)


def test_interface_definitions():
    """The fields of the three interfaces, by name and type, exactly."""
    assert ActuatorCommand.get_fields_and_field_types() == {
        'header': 'std_msgs/Header',
        'sample_index': 'uint64',
        'force': 'double[6]',
        'safe_state': 'boolean',
    }
    six = 'double[6]'
    assert ControllerStatus.get_fields_and_field_types() == {
        'header': 'std_msgs/Header',
        'mode': 'string',
        'eta': 'double',
        'corner_frequency_hz': 'double',
        'damping_ratio': 'double',
        'sample_rate_hz': 'double',
        'natural_frequencies_hz': six,
        'g_p': six,
        'g_i': six,
        'g_ii': six,
        'psi_condition_number': 'double',
        'samples': 'uint64',
        'late_samples': 'uint64',
        'missing_samples': 'uint64',
        'dropped_messages': 'uint64',
        'compute_time_median_us': 'double',
        'compute_time_max_us': 'double',
        'loop_delay_samples': 'double',
        'safe_state': 'boolean',
        'fault': 'string',
    }
    assert SetPayload.Request.get_fields_and_field_types() == {
        'mass': 'double',
        'center_of_mass': 'geometry_msgs/Point',
        'inertia': 'double[9]',
    }
    assert SetPayload.Response.get_fields_and_field_types() == {
        'success': 'boolean',
        'message': 'string',
        'natural_frequencies_hz': six,
        'g_p': six,
        'g_i': six,
        'g_ii': six,
        'psi_condition_number': 'double',
    }


@pytest.fixture(scope='module')
def names():
    tag = uuid.uuid4().hex[:8]
    return {
        'in_topic': f'/iso_test_{tag}/command_in',
        'out_topic': f'/iso_test_{tag}/command_out',
        'service': f'/iso_test_{tag}/set_payload',
    }


@pytest.fixture(scope='module')
def echo_node(names, ros_env, tmp_path_factory):
    proc = RosProcess(
        [sys.executable, ECHO_NODE, '--in-topic', names['in_topic'],
         '--out-topic', names['out_topic'], '--service', names['service']],
        name='echo_node', env=ros_env,
        log_path=tmp_path_factory.mktemp('echo') / 'echo_node.log')
    try:
        proc.wait_for_output('READY', timeout=TIMEOUT)
        yield proc
    finally:
        proc.stop()


@pytest.fixture(scope='module')
def local(ros_domain_id):
    """This process's side: one context, one node, one executor for the module."""
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context, domain_id=ros_domain_id)
    node = rclpy.create_node('iso_test_interfaces', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        yield node, executor
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def make_command():
    msg = ActuatorCommand()
    msg.header.stamp.sec = 1_700_000_123
    msg.header.stamp.nanosec = 987_654_321
    msg.header.frame_id = 'iso_rig_base'
    msg.sample_index = 2**64 - 3  # near the top of uint64: no truncation on the way
    msg.force = [1.5, -2.25, 3.0e-9, -4.0e6, 0.0, math.pi]
    msg.safe_state = True
    return msg


def test_actuator_command_round_trip(echo_node, local, names):
    node, executor = local
    received = []
    sub = node.create_subscription(ActuatorCommand, names['out_topic'], received.append, QOS)
    pub = node.create_publisher(ActuatorCommand, names['in_topic'], QOS)
    sent = make_command()
    try:
        # Publish until the echo comes back: discovery has no reliable "ready"
        # signal (get_subscription_count() lags behind matching).
        deadline = time.monotonic() + TIMEOUT
        next_publish = 0.0
        while not received and time.monotonic() < deadline:
            assert echo_node.poll() is None, f'echo node died:\n{echo_node.output()}'
            if time.monotonic() >= next_publish:
                pub.publish(sent)
                next_publish = time.monotonic() + 0.1
            executor.spin_once(timeout_sec=0.05)
        assert received, f'no echo in {TIMEOUT} s; echo node output:\n{echo_node.output()}'
    finally:
        node.destroy_subscription(sub)
        node.destroy_publisher(pub)

    echo = received[0]
    assert echo.header.stamp.sec == sent.header.stamp.sec
    assert echo.header.stamp.nanosec == sent.header.stamp.nanosec
    assert echo.header.frame_id == sent.header.frame_id
    assert echo.sample_index == sent.sample_index
    assert len(echo.force) == 6
    assert [float(f) for f in echo.force] == [float(f) for f in sent.force]  # bit-exact doubles
    assert echo.safe_state is True


def test_set_payload_service(echo_node, local, names):
    node, executor = local
    client = node.create_client(SetPayload, names['service'])
    try:
        assert client.wait_for_service(timeout_sec=TIMEOUT), (
            f'service not available in {TIMEOUT} s; echo node output:\n{echo_node.output()}')
        request = SetPayload.Request()
        request.mass = 14.25
        request.center_of_mass = Point(x=0.001, y=-0.002, z=0.05)
        request.inertia = [0.2577, 0.0, 0.001, 0.0, 0.2577, 0.0, 0.001, 0.0, 0.5141]
        future = client.call_async(request)
        executor.spin_until_future_complete(future, timeout_sec=TIMEOUT)
        assert future.done(), f'no response in {TIMEOUT} s; echo node output:\n{echo_node.output()}'
        response = future.result()
    finally:
        node.destroy_client(client)

    assert response.success is True
    assert response.message == 'mass=14.25'
    assert list(response.natural_frequencies_hz) == [14.25 * i for i in range(1, 7)]
    assert list(response.g_p) == list(request.inertia[0:6])
    assert list(response.g_i) == list(request.inertia[3:9])
    assert list(response.g_ii) == [0.001, -0.002, 0.05, -0.001, 0.002, -0.05]
    assert response.psi_condition_number == 14.25 + 0.05


def test_dds_sockets_stay_on_loopback(echo_node, local):
    """Both participants (this process and the echo node) bind only 127.0.0.1.

    Run after the round trips above, so discovery and data sockets all exist.
    Multicast discovery sockets, or send sockets bound to 0.0.0.0 or another
    interface, would show up here.
    """
    for label, pid in (('test process', os.getpid()), ('echo node', echo_node.pid)):
        sockets = inet_sockets(pid)
        assert sockets, f'{label}: no inet sockets found, DDS over UDP expected'
        outside = [s for s in sockets if s[1] != '127.0.0.1']
        assert not outside, f'{label} has sockets outside loopback: {outside}'


def test_echo_node_stops_cleanly_on_sigint(echo_node):
    """ros_process-style shutdown: SIGINT to the group ends the node with exit 0."""
    assert echo_node.poll() is None
    assert echo_node.stop() == 0, echo_node.output()
