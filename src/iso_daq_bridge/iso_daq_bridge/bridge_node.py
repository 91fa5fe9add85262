"""iso_daq_bridge node: the DAQ backend <-> the suite's sensor and actuator topics.

One loop in the main thread: wait on the backend (select on the UDP socket) for at most
poll_timeout_s, hand what arrived to the BridgeEngine, publish the samples, write the
outputs, then spin the ROS side once (EventsExecutor, timeout 0). Status and /diagnostics
at status_rate_hz. See docs/daq_bridge.md for the parameters.
"""

from __future__ import annotations

import signal
import sys
import time
from pathlib import Path

import numpy as np

from iso_controller import topics

from . import protocol
from .backends import BACKENDS, BackendError
from .bridge_core import BridgeConfig, BridgeEngine
from .calibration import CalibrationError, load_calibration

PARAMETERS = {
    'backend': 'udp',
    'calibration_file': '',
    'sample_rate_hz': 1000.0,
    'watchdog_samples': 20,
    'slew_limit_v_per_s': 0.0,
    'late_threshold_s': 0.0,
    'command_timeout_s': 0.05,
    'stamp_source': 'target',
    'stamp_offset_ns': 0,
    'bias_window_samples': -1,
    'publish_standard_topics': True,
    'status_rate_hz': 5.0,
    'poll_timeout_s': 0.0002,
    'udp_bind_address': '127.0.0.1',
    'udp_port': 47100,
    'udp_target_address': '',
    'udp_target_port': 0,
    'nidaqmx_terminal_config': 'RSE',
    'nidaqmx_ao_channels_per_device': 4,
}


def default_calibration_path() -> str:
    from ament_index_python.packages import get_package_share_directory
    return str(Path(get_package_share_directory('iso_daq_bridge')) / 'config'
               / 'calibration_default.yaml')


class _Latency:
    """Recent latencies, us; median and p99 over what came in since the last report."""

    def __init__(self):
        self.values = []

    def add(self, us: float):
        if len(self.values) < 100000:
            self.values.append(us)

    def take(self):
        if not self.values:
            return 0.0, 0.0
        arr = np.asarray(self.values)
        self.values = []
        return float(np.median(arr)), float(np.percentile(arr, 99))


class BridgeNode:
    def __init__(self, context, args=None):
        import rclpy
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import WrenchStamped
        from sensor_msgs.msg import Imu
        from iso_interfaces.msg import ActuatorCommand, BridgeStatus, SensorFrame

        self.node = rclpy.create_node('iso_daq_bridge', context=context, cli_args=args)
        node = self.node
        p = {name: node.declare_parameter(name, default).value
             for name, default in PARAMETERS.items()}
        self.params = p
        if p['backend'] not in BACKENDS:
            raise BackendError(f"parameter backend: must be one of {list(BACKENDS)}, got "
                               f"{p['backend']!r}")
        path = p['calibration_file'] or default_calibration_path()
        self.calibration = load_calibration(path)
        config = BridgeConfig(
            sample_rate_hz=float(p['sample_rate_hz']),
            watchdog_samples=int(p['watchdog_samples']),
            slew_limit_v_per_s=float(p['slew_limit_v_per_s']),
            late_threshold_s=float(p['late_threshold_s']),
            command_timeout_s=float(p['command_timeout_s']),
            stamp_source=str(p['stamp_source']),
            stamp_offset_ns=int(p['stamp_offset_ns']),
            bias_window=None if int(p['bias_window_samples']) < 0
            else int(p['bias_window_samples']))
        try:
            self.engine = BridgeEngine(self.calibration, config)
        except ValueError as exc:
            raise BackendError(f'parameters: {exc}') from None
        self.backend = self._make_backend(p)
        self.backend.open()

        qos = QoSProfile(depth=topics.SAMPLE_QUEUE_DEPTH, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.RELIABLE)
        self.publish_standard = bool(p['publish_standard_topics'])
        self.frame_pub = node.create_publisher(SensorFrame, topics.SENSOR_FRAME_TOPIC, qos)
        self.leg_pubs = [node.create_publisher(WrenchStamped, t, qos)
                         for t in topics.LEG_FORCE_TOPICS]
        self.base_pub = node.create_publisher(Imu, topics.BASE_IMU_TOPIC, qos)
        self.payload_pub = node.create_publisher(Imu, topics.PAYLOAD_IMU_TOPIC, qos)
        self.status_pub = node.create_publisher(BridgeStatus, 'bridge/status', 10)
        self.diag_pub = node.create_publisher(DiagnosticArray, topics.DIAGNOSTICS_TOPIC, 10)
        node.create_subscription(ActuatorCommand, topics.ACTUATOR_COMMAND_TOPIC,
                                 self._on_command, qos)
        self._frame_msg = SensorFrame()
        self._frame_msg.header.frame_id = topics.RIG_FRAME
        self._wrenches = []
        for frame in topics.LEG_FRAMES:
            msg = WrenchStamped()
            msg.header.frame_id = frame
            self._wrenches.append(msg)
        self._imus = []
        for frame in (self.calibration.plates['base'].frame,
                      self.calibration.plates['payload'].frame):
            msg = Imu()
            msg.header.frame_id = frame
            msg.orientation_covariance[0] = -1.0
            msg.angular_velocity_covariance[0] = -1.0
            self._imus.append(msg)
        self._status_cls = BridgeStatus
        self._counter = 0
        self.sensor_latency = _Latency()
        self.command_latency = _Latency()
        self._last_report = {}
        self._last_state = None
        node.get_logger().info(
            f"iso_daq_bridge ready: {self.backend.describe()}, calibration "
            f"{self.calibration.name} ({self.calibration.channel_count} inputs, "
            f"{self.calibration.output_count} outputs), bias window "
            f"{self.engine.bias.window} samples, watchdog {config.watchdog_samples} samples")

    def _make_backend(self, p):
        if p['backend'] == 'udp':
            from .backends.udp import UdpBackend
            return UdpBackend(self.calibration.channel_count, str(p['udp_bind_address']),
                              int(p['udp_port']), str(p['udp_target_address']),
                              int(p['udp_target_port']))
        from .backends.ni_daqmx import NiDaqmxBackend
        return NiDaqmxBackend(self.calibration, float(p['sample_rate_hz']),
                              str(p['nidaqmx_terminal_config']),
                              int(p['nidaqmx_ao_channels_per_device']))

    # -- paths ----------------------------------------------------------------------------
    def _write(self, outputs):
        for out in outputs:
            if self.backend.write(out, self._counter):
                self._counter += 1

    def _on_command(self, msg):
        start = time.perf_counter_ns()
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        outputs = self.engine.on_command(stamp, msg.force, msg.safe_state, time.monotonic())
        if outputs:
            self._write(outputs)
            self.command_latency.add((time.perf_counter_ns() - start) / 1000.0)

    def _publish(self, sample):
        sec, nsec = divmod(sample.stamp_ns, 1_000_000_000)
        msg = self._frame_msg
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nsec
        msg.sample_index = sample.sequence
        msg.leg_force = sample.leg_force
        msg.base_accel = sample.base_accel
        msg.payload_accel = sample.payload_accel
        self.frame_pub.publish(msg)
        if not self.publish_standard:
            return
        for i, (pub, w) in enumerate(zip(self.leg_pubs, self._wrenches)):
            w.header.stamp.sec, w.header.stamp.nanosec = sec, nsec
            w.wrench.force.z = float(sample.leg_force[i])
            pub.publish(w)
        for pub, imu, acc in ((self.base_pub, self._imus[0], sample.base_accel),
                              (self.payload_pub, self._imus[1], sample.payload_accel)):
            imu.header.stamp.sec, imu.header.stamp.nanosec = sec, nsec
            a = imu.linear_acceleration
            a.x, a.y, a.z = float(acc[0]), float(acc[1]), float(acc[2])
            pub.publish(imu)

    def handle(self, items):
        now = time.monotonic()
        engine = self.engine
        for item, arrival_ns in items:
            if isinstance(item, str):
                engine.reject(item)
                continue
            sample, outputs = engine.on_sensor(item, arrival_ns, now)
            if outputs:
                self._write(outputs)
            if sample is not None:
                self._publish(sample)
                self.sensor_latency.add((time.time_ns() - arrival_ns) / 1000.0)

    # -- reporting ------------------------------------------------------------------------
    def report(self):
        from builtin_interfaces.msg import Time
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

        s = self.engine.status()
        now = self.node.get_clock().now().to_msg()
        msg = self._status_cls()
        msg.header.stamp = now
        msg.backend = self.params['backend']
        msg.sample_rate_hz = float(self.params['sample_rate_hz'])
        mapping = {'rejected_frames': 'rejected'}
        for field in msg.get_fields_and_field_types():
            key = mapping.get(field, field)
            if field in ('header', 'backend', 'sample_rate_hz') or key not in s:
                continue
            value = s[key]
            setattr(msg, field, value if not isinstance(value, (int, np.integer))
                    or isinstance(value, bool) else max(0, int(value)))
        msg.sensor_latency_median_us, msg.sensor_latency_p99_us = self.sensor_latency.take()
        msg.command_latency_median_us, msg.command_latency_p99_us = self.command_latency.take()
        self.status_pub.publish(msg)

        prev = self._last_report
        delta = {k: v - prev.get(k, 0) for k, v in s.items() if isinstance(v, int)
                 and not isinstance(v, bool)}
        self._last_report = s
        hw = f"{self.params['backend']}"
        statuses = []

        def status(name, level, message, keys):
            st = DiagnosticStatus(level=level, name=f'iso_daq_bridge: {name}', message=message,
                                  hardware_id=hw)
            st.values = [KeyValue(key=k, value=str(s[k])) for k in keys]
            statuses.append(st)

        ok, warn, error = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR
        stream_keys = ['state', 'frames_received', 'samples_published', 'rejected',
                       *[k for k in s if k.startswith('rejected_')], 'duplicate_frames',
                       'out_of_order_frames', 'missing_samples', 'sequence_gaps',
                       'late_frames', 'session_restarts', 'samples_republished',
                       'last_sequence']
        bad = {k: delta.get(k, 0) for k in ('rejected', 'duplicate_frames',
                                             'out_of_order_frames', 'missing_samples',
                                             'late_frames', 'session_restarts')}
        bad = {k: v for k, v in bad.items() if v}
        if s['state'] == 'waiting':
            status('sensor stream', warn, 'no sensor frame yet', stream_keys)
        elif bad:
            status('sensor stream', warn, 'since last report: ' + ', '.join(
                f'{k} +{v}' for k, v in bad.items()), stream_keys)
        else:
            status('sensor stream', ok, f"{s['state']}, {s['samples_published']} samples",
                   stream_keys)
        sat = delta.get('saturated_samples', 0)
        status('sensors', warn if sat else ok,
               f"saturated: {', '.join(s['saturated_channels'])}" if sat else 'no saturation',
               ['saturated_samples', 'saturated_channels'])
        out_keys = ['watchdog_active', 'watchdog_trips', 'samples_since_command',
                    'commands_received', 'commands_applied', 'commands_refused',
                    'commands_unmatched', 'commands_stale', 'commands_late',
                    'commands_missed', 'commands_resent', 'commands_sent',
                    'outputs_clipped', 'outputs_slew_limited', 'last_output_v',
                    'last_refusal']
        if s['watchdog_active']:
            status('actuator output', error,
                   f"watchdog: no fresh command for {s['samples_since_command']} samples "
                   f"(limit {self.engine.watchdog.limit}): outputs at zero", out_keys)
        elif delta.get('commands_refused', 0):
            status('actuator output', error, 'refused commands: ' + s['last_refusal'],
                   out_keys)
        elif delta.get('outputs_clipped', 0) or delta.get('outputs_slew_limited', 0):
            status('actuator output', warn, 'outputs clipped or slew-limited', out_keys)
        else:
            status('actuator output', ok, 'commands applied', out_keys)
        status('calibration', ok if s['bias_done'] else warn,
               f"{self.calibration.name}: " + ('bias removed' if s['bias_done'] else
                                               f"bias window {s['bias_samples']}/"
                                               f"{self.engine.bias.window}"),
               ['bias_done', 'bias_samples', 'channel_offsets_v'])
        self.diag_pub.publish(DiagnosticArray(header=msg.header, status=statuses))

    def close(self):
        # Leave the outputs at zero if there is a target to tell.
        try:
            if self.engine.newest is not None:
                self._write([self.engine._answer(self.engine.newest[0], self.engine.newest[1],
                                                 self.engine.limiter.zero(),
                                                 protocol.FLAG_SAFE)])
        except Exception:
            pass
        self.backend.close()
        self.node.destroy_node()


def main(argv=None):
    import rclpy
    from rclpy.context import Context
    from rclpy.experimental import EventsExecutor

    argv = sys.argv if argv is None else argv
    context = Context()
    rclpy.init(args=argv, context=context)
    bridge = None
    try:
        try:
            bridge = BridgeNode(context)
        except (BackendError, CalibrationError) as exc:
            print(f'iso_daq_bridge: cannot start: {exc}', file=sys.stderr, flush=True)
            return 2
        stop = []
        signal.signal(signal.SIGTERM, lambda *_: stop.append(True))
        executor = EventsExecutor(context=context)
        executor.add_node(bridge.node)
        poll = float(bridge.params['poll_timeout_s'])
        period = 1.0 / max(float(bridge.params['status_rate_hz']), 0.1)
        next_report = time.monotonic() + period
        backend, engine = bridge.backend, bridge.engine
        while context.ok() and not stop:
            items = backend.poll(poll)
            if items:
                bridge.handle(items)
            executor.spin_once(timeout_sec=0)
            now = time.monotonic()
            ticks = engine.on_tick(now)
            if ticks:
                bridge._write(ticks)
            if now >= next_report or engine.watchdog.tripped != bridge._last_state:
                bridge._last_state = engine.watchdog.tripped
                next_report = now + period
                bridge.report()
    except KeyboardInterrupt:
        pass
    except BackendError as exc:
        print(f'iso_daq_bridge: stopped: {exc}', file=sys.stderr, flush=True)
        return 3
    finally:
        if bridge is not None:
            bridge.close()
        rclpy.try_shutdown(context=context)
    return 0


if __name__ == '__main__':
    sys.exit(main())
