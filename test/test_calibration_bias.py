"""Start-up bias removal over the rig path: the emulator's sensors have offsets the bridge's
calibration file does not know; after the bias window the bridge uses offsets equal to the
emulator's within the noise, and publishes unbiased forces."""
import time
from pathlib import Path

import numpy as np
import rclpy
import yaml
from rclpy.experimental import EventsExecutor
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from iso_controller import topics
from iso_interfaces.msg import BridgeStatus, SensorFrame

from conftest import installed_executable, start_udp_bridge

DEFAULT = Path(__file__).resolve().parent.parent / 'config' / 'calibration_default.yaml'
QOS = QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST,
                 reliability=ReliabilityPolicy.RELIABLE)


def test_bias_window_converges_to_the_true_offsets(ros_process, rclpy_context, tmp_path):
    true = np.round(np.linspace(-0.08, 0.08, 18), 4)
    data = yaml.safe_load(DEFAULT.read_text())
    for entry, off in zip(data['inputs'], true):
        entry['offset_v'] = float(off)
    cal = tmp_path / 'true_calibration.yaml'
    cal.write_text(yaml.safe_dump(data))
    window = 400
    bridge, port = start_udp_bridge(ros_process, '-p', f'bias_window_samples:={window}',
                                    '-p', 'status_rate_hz:=10.0', '-p', 'command_timeout_s:=0.001',
                                    '-p', 'publish_standard_topics:=false')
    node = rclpy.create_node('bias_test', context=rclpy_context)
    executor = EventsExecutor(context=rclpy_context)
    executor.add_node(node)
    frames, statuses = [], []
    node.create_subscription(SensorFrame, topics.SENSOR_FRAME_TOPIC, frames.append, QOS)
    node.create_subscription(BridgeStatus, 'bridge/status', statuses.append, 10)
    # let DDS match before the first published sample
    deadline = time.monotonic() + 1.0
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.01)
    ros_process([installed_executable('iso_daq_bridge', 'iso_rig_emulator'),
                 '--mode', 'lockstep', '--rate-hz', '1000', '--calibration', str(cal),
                 '--noise-v', '0.002', '--samples', str(window + 200),
                 '--bridge-port', str(port)])
    try:
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline and len(frames) < 150:
            executor.spin_once(timeout_sec=0.01)
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline and not (statuses and statuses[-1].bias_done):
            executor.spin_once(timeout_sec=0.01)
    finally:
        executor.shutdown()
        node.destroy_node()
    assert statuses and statuses[-1].bias_done and statuses[-1].bias_samples == window
    offsets = np.array(statuses[-1].channel_offsets_v)
    # mean of 400 samples of 2 mV noise: sigma 0.1 mV; 0.5 mV is 5 sigma
    np.testing.assert_allclose(offsets, true, atol=5e-4)
    assert len(frames) >= 150
    assert frames[0].sample_index == window             # the window is not published
    forces = np.array([f.leg_force for f in frames])
    # without removal the offsets would read 50 N/V * offset = up to 4 N
    assert np.max(np.abs(forces.mean(axis=0))) < 0.05
