"""Watchdog over the whole rig path: emulator (realtime) <-> bridge <-> a command publisher
in this process. Stop the commands mid-run: the emulator's outputs go to zero within the
watchdog's N samples; resume them: the loop runs again."""
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.experimental import EventsExecutor
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from iso_controller import topics
from iso_interfaces.msg import ActuatorCommand, BridgeStatus, SensorFrame

from conftest import installed_executable, start_udp_bridge

QOS = QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST,
                 reliability=ReliabilityPolicy.RELIABLE)
N = 10            # watchdog_samples
FS = 500.0
FORCE = 24.0      # N per leg -> 0.1 V at the DAQ output


def test_watchdog_zeroes_outputs_and_the_loop_resumes(ros_process, rclpy_context, tmp_path):
    bridge, port = start_udp_bridge(ros_process,
                                    '-p', f'watchdog_samples:={N}', '-p', f'sample_rate_hz:={FS}',
                                    '-p', 'bias_window_samples:=50', '-p', 'status_rate_hz:=10.0',
                                    '-p', 'publish_standard_topics:=false')
    log = tmp_path / 'em.npz'
    emulator = ros_process([installed_executable('iso_daq_bridge', 'iso_rig_emulator'),
                            '--mode', 'realtime', '--rate-hz', str(FS),
                            '--bridge-port', str(port), '--log', str(log)])
    emulator.wait_for_output('iso_rig_emulator: realtime')

    node = rclpy.create_node('watchdog_test', context=rclpy_context)
    executor = EventsExecutor(context=rclpy_context)
    executor.add_node(node)
    state = {'answer': True, 'answered': []}
    statuses, diags = [], []
    pub = node.create_publisher(ActuatorCommand, topics.ACTUATOR_COMMAND_TOPIC, QOS)

    def on_frame(msg):
        if not state['answer']:
            return
        cmd = ActuatorCommand()
        cmd.header.stamp = msg.header.stamp
        cmd.sample_index = msg.sample_index
        cmd.force = [FORCE] * 6
        pub.publish(cmd)
        state['answered'].append(msg.sample_index)

    node.create_subscription(SensorFrame, topics.SENSOR_FRAME_TOPIC, on_frame, QOS)
    node.create_subscription(BridgeStatus, 'bridge/status', statuses.append, 10)
    node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS_TOPIC, diags.append, 10)

    def spin(seconds, until=lambda: False):
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline and not until():
            executor.spin_once(timeout_sec=0.005)

    try:
        spin(20.0, lambda: len(state['answered']) > 300)       # ~0.6 s of running loop
        assert len(state['answered']) > 300, 'the loop did not start'
        state['answer'] = False
        last = state['answered'][-1]
        spin(1.0)
        tripped = [s for s in statuses if s.watchdog_active]
        assert tripped and tripped[-1].state == 'watchdog' and tripped[-1].watchdog_trips >= 1
        assert any(st.name == 'iso_daq_bridge: actuator output'
                   and st.level == DiagnosticStatus.ERROR and 'watchdog' in st.message
                   for d in diags for st in d.status)
        state['answer'] = True
        count = len(state['answered'])
        spin(10.0, lambda: len(state['answered']) > count + 400)
        spin(0.3)
        assert statuses[-1].watchdog_active is False and statuses[-1].state == 'running'
    finally:
        executor.shutdown()
        node.destroy_node()
    assert emulator.stop() == 0
    rec = np.load(log)
    seq, volts = rec['sequence'], rec['applied_v']
    on = np.all(np.abs(volts - FORCE / 240.0) < 1e-6, axis=1)
    off = np.all(volts == 0.0, axis=1)
    # How many answers arrive in time to be applied depends on the load (353 of ~700 in one
    # run beside two CPU hogs); these bounds only say the loop ran before the stop.
    assert np.count_nonzero(on & (seq <= last)) > 100, 'few commands applied before the stop'
    # the first sample after the last answered one from which the outputs are zero
    zero_from = next(n for n in seq if n > last and off[n])
    # The bridge answers sample last + N + 1 with zero (its bound, in the target's samples:
    # test_protocol_rules.py); the emulator holds it from its next tick (+ 1); + 1 sample
    # of margin for that answer's round trip on a loaded machine at 500 Hz
    assert zero_from <= last + N + 3, (last, zero_from)
    assert np.all(off[zero_from:zero_from + 20])             # and they stay zero
    resumed = np.flatnonzero(on & (seq > zero_from + 20))
    assert resumed.size > 100, 'the loop did not resume after the commands came back'
