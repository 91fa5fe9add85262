"""iso_daq_bridge as a process: UDP frames in (this test is the target), topics out, and the
command path back, over real DDS on loopback and real UDP on 127.0.0.1.

Malformed datagrams (truncated, garbage, wrong magic/version/length/channel count, NaN,
duplicate, out of order) are sent between valid ones: each must be counted on the bridge's
status, none may reach a topic, and the bridge must keep running.
"""
import math
import socket
import time

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from rclpy.experimental import EventsExecutor
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu

from iso_controller import topics
from iso_daq_bridge import protocol
from iso_interfaces.msg import ActuatorCommand, BridgeStatus, SensorFrame

from conftest import start_udp_bridge

QOS = QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST,
                 reliability=ReliabilityPolicy.RELIABLE)
TIMEOUT = 20.0
CHANNELS = 18


class Harness:
    """The test's side: a UDP target socket and a ROS node listening to the bridge."""

    def __init__(self, context, port):
        self.node = rclpy.create_node('bridge_test', context=context)
        self.executor = EventsExecutor(context=context)
        self.executor.add_node(self.node)
        self.frames, self.legs, self.imus, self.status, self.diags = [], [], [], [], []
        n = self.node
        n.create_subscription(SensorFrame, topics.SENSOR_FRAME_TOPIC, self.frames.append, QOS)
        n.create_subscription(WrenchStamped, topics.LEG_FORCE_TOPICS[0], self.legs.append, QOS)
        n.create_subscription(Imu, topics.PAYLOAD_IMU_TOPIC, self.imus.append, QOS)
        n.create_subscription(BridgeStatus, 'bridge/status', self.status.append, 10)
        n.create_subscription(DiagnosticArray, topics.DIAGNOSTICS_TOPIC, self.diags.append, 10)
        self.command_pub = n.create_publisher(ActuatorCommand, topics.ACTUATOR_COMMAND_TOPIC,
                                              QOS)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(('127.0.0.1', 0))
        self.sock.settimeout(0.0)
        self.bridge = ('127.0.0.1', port)

    def spin_until(self, cond, timeout=TIMEOUT):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if cond():
                return True
            self.executor.spin_once(timeout_sec=0.01)
        return cond()

    def send(self, data):
        self.sock.sendto(data, self.bridge)

    def frame(self, seq, raw=None, session=1):
        raw = np.zeros(CHANNELS) if raw is None else raw
        return protocol.encode_sensor(seq, seq * 1_000_000, raw, session)

    def commands(self, wait=0.3, expect=0):
        """Command frames received within `wait` s (spinning ROS meanwhile); with `expect`,
        first until that many came (TIMEOUT at most: a loaded machine may take long), then
        `wait` s more for any that should not come."""
        got = []
        deadline = time.monotonic() + (TIMEOUT if expect else wait)
        while time.monotonic() < deadline:
            if expect and len(got) >= expect:
                deadline, expect = time.monotonic() + wait, 0
            try:
                got.append(protocol.decode_command(self.sock.recv(65535), 6))
                continue
            except BlockingIOError:
                pass
            self.executor.spin_once(timeout_sec=0.005)
        return got

    def command(self, stamp_ns, force, safe=False):
        msg = ActuatorCommand()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
        msg.force = [float(f) for f in force]
        msg.safe_state = safe
        self.command_pub.publish(msg)

    def warm_up(self):
        """Send fresh frames until one comes back on sensor_frame: DDS is matched."""
        seq = 0
        deadline = time.monotonic() + TIMEOUT
        while not self.frames and time.monotonic() < deadline:
            self.send(self.frame(seq))
            seq += 1
            self.spin_until(lambda: bool(self.frames), 0.1)
        assert self.frames, 'the bridge published nothing'
        # the command publisher must be matched too: the bridge answers a known stamp
        self.spin_until(lambda: False, 0.3)
        self.frames.clear(), self.legs.clear(), self.imus.clear()
        return seq - 1

    def close(self):
        self.sock.close()
        self.executor.shutdown()
        self.node.destroy_node()


@pytest.fixture
def bridge(ros_process, rclpy_context):
    proc, port = start_udp_bridge(ros_process, '-p', 'bias_window_samples:=0',
                                  '-p', 'status_rate_hz:=20.0', '-p', 'command_timeout_s:=0.0')
    harness = Harness(rclpy_context, port)
    yield proc, harness
    harness.close()


def latest_status(h, cond=lambda s: True):
    h.status.clear()
    assert h.spin_until(lambda: any(cond(s) for s in h.status)), 'no matching status'
    return [s for s in h.status if cond(s)][-1]


def test_malformed_frames_are_counted_and_dropped(bridge):
    proc, h = bridge
    w = h.warm_up()
    raw = np.zeros(CHANNELS)
    raw[0] = 0.2                              # leg 1: 50 N/V -> 10 N
    payload_z = [j for j in range(12, 18) if j % 2 == 0]   # vertical payload sensors
    raw[payload_z] = 0.05                     # 1000 mV/g -> az = 0.05 g
    for k in range(1, 6):
        h.send(h.frame(w + k, raw))
    good = h.frame(w + 6, raw)
    rng = np.random.default_rng(1)
    garbage = b'\x00JNK' + rng.bytes(60)
    bad = [good[:20], garbage, b'XXXX' + good[4:],
           good[:4] + (3).to_bytes(2, 'little') + good[6:],     # version 3
           good[:-4],                                            # wrong length
           protocol.encode_sensor(w + 6, 0, np.zeros(17), 1),    # 17 channels
           protocol.encode_sensor(w + 6, 0, np.full(CHANNELS, math.nan), 1),
           h.frame(w + 5, raw),                                  # duplicate
           h.frame(w + 3, raw)]                                  # out of order
    for data in bad:
        h.send(data)
    h.send(good)
    h.send(h.frame(w + 9, raw))                                  # gap: w+7, w+8 missing
    assert h.spin_until(lambda: len(h.frames) >= 7 and len(h.legs) >= 7 and len(h.imus) >= 7)
    h.spin_until(lambda: False, 0.3)                             # anything extra would show
    assert [f.sample_index for f in h.frames] == [w + k for k in (1, 2, 3, 4, 5, 6, 9)]
    for f in h.frames:
        np.testing.assert_allclose(f.leg_force, [10, 0, 0, 0, 0, 0], atol=1e-5)
        np.testing.assert_allclose(f.payload_accel, [0, 0, 0.05 * 9.80665, 0, 0, 0],
                                   atol=1e-6)
        np.testing.assert_allclose(f.base_accel, 0.0, atol=1e-9)
        assert f.header.frame_id == topics.RIG_FRAME
        assert f.header.stamp.sec * 10**9 + f.header.stamp.nanosec == f.sample_index * 10**6
    assert [round(m.wrench.force.z, 4) for m in h.legs] == [10.0] * 7
    assert all(m.header.frame_id == 'leg_1' for m in h.legs)
    assert all(m.header.frame_id == 'payload_plate' and m.orientation_covariance[0] == -1
               for m in h.imus)
    np.testing.assert_allclose([m.linear_acceleration.z for m in h.imus], 0.05 * 9.80665,
                               atol=1e-6)
    s = latest_status(h, lambda s: s.samples_published >= w + 8)
    assert (s.rejected_truncated, s.rejected_bad_magic, s.rejected_wrong_version,
            s.rejected_wrong_length, s.rejected_wrong_channel_count,
            s.rejected_non_finite) == (1, 2, 1, 1, 1, 1)
    assert s.rejected_frames == 7
    assert (s.duplicate_frames, s.out_of_order_frames, s.missing_samples) == (1, 1, 2)
    assert s.samples_published == w + 8 and s.last_sequence == w + 9
    # the test's target stopped sending after its last frame: past the watchdog's bound the
    # bridge calls it silent (test_target_side.py has the levels)
    assert s.state in ('running', 'silent') and s.backend == 'udp'
    warned = [st for d in h.diags for st in d.status
              if st.name == 'iso_daq_bridge: sensor stream' and st.level == DiagnosticStatus.WARN
              and 'rejected +' in st.message]
    assert warned, 'no WARN on /diagnostics for the rejected frames'
    assert proc.poll() is None, 'the bridge died'


def test_command_path_volts_refusals_and_clipping(bridge):
    proc, h = bridge
    w = h.warm_up()
    h.commands(0.2)                                           # drop anything pending
    h.send(h.frame(w + 1))
    assert h.spin_until(lambda: len(h.frames) >= 1)
    stamp = (w + 1) * 1_000_000
    h.command(stamp, [240.0, math.nan, 0, 0, 0, 0])          # refused: NaN
    assert h.commands(0.5) == []
    h.command(12_345, [1.0] * 6)                             # no such sample
    assert h.commands(0.3) == []
    h.command(stamp, [240.0, -120.0, 0.0, 24.0, 480.0, -2400.0])
    got = h.commands(0.3, expect=1)
    assert len(got) == 1 and got[0].answered_sequence == w + 1 and got[0].session == 1
    np.testing.assert_allclose(got[0].values, [1.0, -0.5, 0.0, 0.1, 2.0, -10.0], rtol=1e-6)
    assert got[0].flags == 0
    h.send(h.frame(w + 2))
    assert h.spin_until(lambda: len(h.frames) >= 2)
    h.command((w + 2) * 1_000_000, [5000.0, -5000.0, 0, 0, 0, 0])
    got = h.commands(0.3, expect=1)
    assert len(got) == 1
    np.testing.assert_allclose(got[0].values, [10.0, -10.0, 0, 0, 0, 0])   # clipped
    assert got[0].flags == 0
    # a duplicate of an answered frame: the same answer again, nothing published
    h.send(h.frame(w + 2))
    again = h.commands(0.3, expect=1)
    assert len(again) == 1 and again[0].answered_sequence == w + 2
    assert len(h.frames) == 2
    # SAFE means zero at the outputs, whatever forces come with the controller's safe_state
    h.send(h.frame(w + 3))
    assert h.spin_until(lambda: len(h.frames) >= 3)
    h.command((w + 3) * 1_000_000, [240.0, -120.0, 0, 0, 0, 0], safe=True)
    got = h.commands(0.3, expect=1)
    assert len(got) == 1 and got[0].flags == protocol.FLAG_SAFE
    np.testing.assert_array_equal(got[0].values, np.zeros(6))
    s = latest_status(h, lambda s: s.commands_received >= 5)
    assert (s.commands_refused, s.commands_unmatched, s.commands_applied) == (1, 1, 3)
    assert s.outputs_clipped == 1
    np.testing.assert_allclose(s.last_output_v, np.zeros(6))
    refused = [st for d in h.diags for st in d.status
               if st.name == 'iso_daq_bridge: actuator output'
               and st.level == DiagnosticStatus.ERROR and 'non-finite' in st.message]
    assert refused, 'the refused command is not on /diagnostics'
    assert proc.poll() is None


def test_unanswered_lockstep_frame_resent_is_published_again(bridge):
    """A lockstep target resends a frame it got no answer to. If the controller never saw
    the sample (DDS not matched yet when it was published), only publishing it again lets
    the loop go on; before, the resend was dropped as a duplicate and lockstep stalled
    (or, with command_timeout_s > 0, went on with the bridge's HOLD answers instead of the
    controller's). A non-lockstep duplicate is still only counted (the malformed test)."""
    proc, h = bridge
    w = h.warm_up()
    h.commands(0.2)
    lockstep = protocol.FLAG_LOCKSTEP
    raw = np.zeros(CHANNELS)
    raw[0] = 0.2                                              # leg 1: 10 N
    data = protocol.encode_sensor(w + 1, (w + 1) * 1_000_000, raw, 1, lockstep)
    h.send(data)
    assert h.spin_until(lambda: len(h.frames) >= 1)
    h.send(data)                                              # unanswered: resent
    h.send(data)
    assert h.spin_until(lambda: len(h.frames) >= 3)
    assert [f.sample_index for f in h.frames] == [w + 1] * 3
    for f in h.frames:
        np.testing.assert_allclose(f.leg_force, [10, 0, 0, 0, 0, 0], atol=1e-5)
    assert h.commands(0.3) == []                              # the bridge made no answer
    h.command((w + 1) * 1_000_000, [24.0] * 6)
    got = h.commands(0.3, expect=1)
    assert [c.answered_sequence for c in got] == [w + 1]
    # once answered, a resend gets the same answer again and is not published
    h.frames.clear()
    h.send(data)
    again = h.commands(0.3, expect=1)
    assert [c.answered_sequence for c in again] == [w + 1]
    np.testing.assert_allclose(again[0].values, got[0].values)
    assert h.frames == []
    s = latest_status(h, lambda s: s.commands_applied >= 1)
    assert s.duplicate_frames == 3 and s.samples_published == w + 2
    assert proc.poll() is None
