"""iso_daq_bridge node: the DAQ backend <-> the suite's sensor and actuator topics.

Two threads, one lock around the BridgeEngine and the backend's writes:
  * acquisition (a thread): blocks on the backend (select on the UDP socket, or the DAQ's
    sample clock), hands every frame to the engine, writes its immediate answers and
    publishes the sample (sensor_frame first, then the standard topics). It wakes on the
    datagram itself, so a sample waits for nothing else the bridge does.
  * ROS (the main thread; the EventsExecutor only works from a spin_once loop there):
    spin_once with a timeout of at most 10 ms, so a command is handled as soon as the
    executor has it (callback: engine -> backend write), then the lockstep hold timeout and
    status and /diagnostics at status_rate_hz.
The previous single loop (select for poll_timeout_s, then spin_once(0)) added one select
timeout to a command and one spin_once (~0.1 ms even when idle) to a sample, and handled
one command per iteration, so commands queued up from 2 kHz on (docs/performance.md).
See docs/daq_bridge.md for the parameters.
"""

from __future__ import annotations

import contextlib
import re
import sys
import threading
import time
from pathlib import Path

import numpy as np
import rclpy.exceptions
from diagnostic_msgs.msg import DiagnosticArray
from iso_interfaces.msg import ActuatorCommand, BridgeStatus, SensorFrame
from iso_controller.parameters import ParameterSpec, declare_parameters
from iso_controller.rig_info import announce_rig
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from iso_controller import topics
from iso_controller.loop_publisher import StandardTopics
from iso_controller.node_main import help_text, node_main

from .backends import BACKENDS, BackendError, OutputSender
from .bridge_core import BridgeConfig, BridgeEngine
from .calibration import CalibrationError, load_calibration

#: The bridge's ready line (both kinds) names the UDP port it bound: what a caller that
#: started it with udp_port 0 reads to find it.
READY_LINE = re.compile(r'iso_daq_bridge ready(?: \((?:in-process loop|loop process)\))?: '
                        r'udp [^\s:]+:(\d+),')

_ENGINE = BridgeConfig()        # the engine's defaults: written once, in BridgeConfig

def _fixed(default, description, bounds=None) -> ParameterSpec:
    """Read once at start, so read-only: a change from the graph would be accepted and
    silently ignored otherwise."""
    return ParameterSpec(default, description, bounds, read_only=True)


#: The bridge's parameters: name -> ParameterSpec; the engine's defaults come from
#: BridgeConfig.
PARAMETERS = {
    'backend': _fixed('udp', f'DAQ backend: one of {", ".join(BACKENDS)}'),
    'calibration_file': _fixed('', "calibration YAML ('': the installed "
                               'calibration_default.yaml)'),
    'rig_name': _fixed('', "the rig's name, as its rig file names it: a controller for "
                       "another rig refuses to command this one ('': not checked)"),
    'sample_rate_hz': _fixed(_ENGINE.sample_rate_hz, 'nominal sample rate, Hz (sequence '
                             'stamps, slew limit per sample); the controller must run at the '
                             'same rate', (1.0, 1.0e5)),
    'watchdog_samples': _fixed(_ENGINE.watchdog_samples, 'samples without a fresh command '
                               'before the outputs go to zero', (1, 1000000)),
    'slew_limit_v_per_s': _fixed(_ENGINE.slew_limit_v_per_s, 'output slew limit, V/s (0: '
                                 'none)', (0.0, 1.0e9)),
    'late_threshold_s': _fixed(_ENGINE.late_threshold_s, 'a frame this far behind the target '
                               'clock is late, s (0: off)', (0.0, 60.0)),
    'command_timeout_s': _fixed(_ENGINE.command_timeout_s, 'a lockstep frame unanswered this '
                                'long gets a HOLD answer, s', (0.0, 60.0)),
    'stamp_source': _fixed(_ENGINE.stamp_source, 'target (timestamp field) or sequence '
                           '(sample_stamp_ns of the sequence)'),
    'stamp_offset_ns': _fixed(_ENGINE.stamp_offset_ns, 'ns added to every stamp'),
    'sequence_jump_samples': _fixed(_ENGINE.sequence_jump_samples, 'a frame this many '
                                    'samples ahead of the newest is dropped as a wild '
                                    'sequence unless the next one continues from it',
                                    (1, 2**62)),
    'bias_window_samples': _fixed(-1, "start-up bias window, samples (-1: the calibration's)",
                                  (-1, 10000000)),
    'publish_standard_topics': _fixed(True, 'the six WrenchStamped and two Imu beside '
                                      'sensor_frame'),
    'standard_topics_every': _fixed(1, 'publish the standard topics for every N-th sample',
                                    (1, 1000000)),
    'status_rate_hz': _fixed(5.0, 'bridge/status and /diagnostics, Hz', (0.1, 100.0)),
    'poll_timeout_s': _fixed(0.05, 'how long the acquisition thread waits on the backend per '
                             'call, s (the shutdown check)', (0.001, 10.0)),
    'latency_log_file': _fixed('', "per-sample timestamps (.npz) written at shutdown ('': "
                               'off)'),
    'realtime_priority': _fixed(0, '0: normal scheduling; 1..99: SCHED_FIFO for all threads',
                                (0, 99)),
    'udp_bind_address': _fixed('127.0.0.1', 'udp: address to bind'),
    'udp_port': _fixed(47100, 'udp: port to bind (0: any; the ready line names it)',
                       (0, 65535)),
    'udp_target_address': _fixed('', "udp: where commands go ('': the sender of the frames)"),
    'udp_target_port': _fixed(0, 'udp: target port (with udp_target_address)', (0, 65535)),
    'nidaqmx_terminal_config': _fixed('RSE', 'nidaqmx: RSE, NRSE, DIFF, DEFAULT or '
                                      'PSEUDO_DIFF'),
    'nidaqmx_ao_channels_per_device': _fixed(4, 'nidaqmx: analog outputs per board (PCI-6229: '
                                             '4)', (1, 64)),
}


#: A target silent for longer than this is an ERROR on /diagnostics (a WARN from the
#: watchdog's bound on), s.
SILENT_ERROR_S = 1.0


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


def set_realtime_priority(priority: int) -> int:
    """SCHED_FIFO at `priority` (1..99) for every thread of this process (the acquisition
    thread, the executor's, the DDS threads that deliver the commands). Returns the number
    of threads changed; BackendError if the system refuses (needs CAP_SYS_NICE or an
    rtprio limit, e.g. in /etc/security/limits.conf)."""
    import os
    if not 1 <= priority <= 99:
        raise BackendError(f'parameter realtime_priority: 0 (off) or 1..99, got {priority}')
    param = os.sched_param(priority)
    changed = 0
    for task in sorted(os.listdir('/proc/self/task')):
        try:
            os.sched_setscheduler(int(task), os.SCHED_FIFO, param)
            changed += 1
        except ProcessLookupError:
            continue
        except PermissionError:
            raise BackendError(f'realtime_priority {priority}: SCHED_FIFO not permitted '
                               '(needs CAP_SYS_NICE or an rtprio limit); use 0') from None
    return changed


class _LatencyLog:
    """Per-sample timestamps (CLOCK_REALTIME ns, the clock of the kernel's receive stamps)
    for latency_log_file, written at shutdown (.npz): sensor_sequence, sensor_arrival_ns
    (kernel stamp), sensor_start_ns (the bridge starts on the frame), sensor_frame_ns
    (sensor_frame published), sensor_done_ns (every topic published); command_sequence
    (answered), command_callback_ns (callback entry), command_sent_ns (UDP frame sent). At
    most `capacity` of each."""

    def __init__(self, capacity: int = 500_000):
        self.sensor = np.zeros((capacity, 5), dtype=np.int64)
        self.command = np.zeros((capacity, 3), dtype=np.int64)
        self.sensors = 0
        self.commands = 0

    def add_sensor(self, sequence, arrival_ns, start_ns, frame_ns, done_ns):
        if self.sensors < len(self.sensor):
            self.sensor[self.sensors] = (sequence, arrival_ns, start_ns, frame_ns, done_ns)
            self.sensors += 1

    def add_command(self, sequence, callback_ns, sent_ns):
        if self.commands < len(self.command):
            self.command[self.commands] = (sequence, callback_ns, sent_ns)
            self.commands += 1

    def save(self, path):
        s, c = self.sensor[:self.sensors], self.command[:self.commands]
        np.savez(path, sensor_sequence=s[:, 0], sensor_arrival_ns=s[:, 1],
                 sensor_start_ns=s[:, 2], sensor_frame_ns=s[:, 3], sensor_done_ns=s[:, 4],
                 command_sequence=c[:, 0],
                 command_callback_ns=c[:, 1], command_sent_ns=c[:, 2])


class BridgeNode(Node):
    """The bridge's ROS side. in_process=False (iso_daq_bridge): publishes the samples and
    takes actuator_command from a controller process. in_process=True (iso_rig): the
    engine and backend serve the in-process loop (loop_io.BridgeLoopIO); this node only
    reports status and diagnostics, and takes no command from the graph."""

    def __init__(self, context=None, args=None, in_process: bool = False):
        """in_process: also the loop's parameters (loop_host.py). With loop.process the
        loop runs in a process of its own (core/loop_process.py), which makes its own
        engine; this node then opens the backend only if an open one can cross (the UDP
        socket: a busy port is refused here, at start) and reports the status the loop
        process sends (status_source)."""
        super().__init__('iso_daq_bridge', context=context, cli_args=args)
        self.params = p = declare_parameters(self, PARAMETERS)
        loop_process = False
        if in_process:
            from iso_controller.loop_host import (LOOP_PROCESS_PARAMETERS,
                                                  declare_loop_parameters)
            declare_loop_parameters(self)
            declare_parameters(self, LOOP_PROCESS_PARAMETERS)
            loop_process = bool(self.get_parameter('loop.process').value)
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
            sequence_jump_samples=int(p['sequence_jump_samples']),
            bias_window=None if int(p['bias_window_samples']) < 0
            else int(p['bias_window_samples']))
        try:
            self.engine = BridgeEngine(self.calibration, config, by_stamp=not in_process)
        except ValueError as exc:
            raise BackendError(f'parameters: {exc}') from None
        self.backend = self._make_backend(p)
        self.backend_open = not loop_process or getattr(self.backend, 'crosses_open', False)
        if self.backend_open:
            self.backend.open()
        self.sender = OutputSender(self.backend)
        self.in_process = in_process
        self.loop_process = loop_process
        #: () -> the engine's status dict; the loop process's last report when it has one
        self.status_source = lambda: self.engine.status(time.monotonic())
        self.status_pub = self.create_publisher(BridgeStatus, 'bridge/status', 10)
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS_TOPIC, 10)
        self._status_cls = BridgeStatus
        self.sensor_latency = _Latency()
        self.command_latency = _Latency()
        self._last_report = {}
        self.last_state = None
        if in_process:
            # The loop alone drives the engine (its thread here, or the loop process's own
            # engine); reports read its counters as they are (plain ints under the GIL, or
            # the loop process's last report), so nothing here can make the loop wait.
            self.lock = contextlib.nullcontext()
            self.latency_log = None
            # said by announce_ready() once the loop runs (iso_rig): a target may start then
            where = 'loop process' if loop_process else 'in-process loop'
            self.ready_line = (
                f"iso_daq_bridge ready ({where}): {self.backend.describe()}, calibration "
                f"{self.calibration.name}, bias window {self.engine.bias.window} samples, "
                f"watchdog {config.watchdog_samples} samples")
            # what this rig is and samples at, on the graph as on the topic path (the
            # controller in this process is checked against it directly)
            self.rig_announcement = announce_rig(self, p['rig_name'], config.sample_rate_hz)
            return

        qos = QoSProfile(depth=topics.SAMPLE_QUEUE_DEPTH, history=HistoryPolicy.KEEP_LAST,
                         reliability=ReliabilityPolicy.RELIABLE)
        self.publish_standard = bool(p['publish_standard_topics'])
        self.standard_every = int(p['standard_topics_every'])
        if self.standard_every < 1:
            raise BackendError('parameter standard_topics_every: must be >= 1, got '
                               f'{self.standard_every}')
        self.frame_pub = self.create_publisher(SensorFrame, topics.SENSOR_FRAME_TOPIC, qos)
        self.standard = StandardTopics(self, qos, self.calibration.plates['base'].frame,
                                       self.calibration.plates['payload'].frame)
        self.create_subscription(ActuatorCommand, topics.ACTUATOR_COMMAND_TOPIC,
                                 self._on_command, qos)
        self._frame_msg = SensorFrame()
        self._frame_msg.header.frame_id = topics.RIG_FRAME
        self.rig_announcement = announce_rig(self, p['rig_name'], config.sample_rate_hz)
        self.lock = threading.Lock()
        self.latency_log = _LatencyLog() if p['latency_log_file'] else None
        self.get_logger().info(
            f"iso_daq_bridge ready: {self.backend.describe()}, calibration "
            f"{self.calibration.name} ({self.calibration.channel_count} inputs, "
            f"{self.calibration.output_count} outputs), bias window "
            f"{self.engine.bias.window} samples, watchdog {config.watchdog_samples} samples")

    def announce_ready(self) -> None:
        """(in_process) Say that the rig is ready: the loop that answers it runs."""
        self.get_logger().info(self.ready_line)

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
    def write_outputs(self, outputs):
        """Send outputs to the backend; call with self.lock held."""
        self.sender.send(outputs)

    def _on_command(self, msg):
        start = time.time_ns()
        stamp = topics.stamp_to_ns(msg.header.stamp)
        with self.lock:
            outputs = self.engine.on_command(stamp, msg.force, msg.safe_state,
                                             time.monotonic())
            if outputs:
                self.write_outputs(outputs)
        if outputs:
            sent = time.time_ns()
            self.command_latency.add((sent - start) / 1000.0)
            if self.latency_log is not None:
                self.latency_log.add_command(outputs[-1].answered_sequence, start, sent)

    def _publish(self, sample):
        sec, nsec = divmod(sample.stamp_ns, 1_000_000_000)
        msg = self._frame_msg
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nsec
        msg.sample_index = sample.sequence
        msg.leg_force = sample.leg_force
        msg.applied_force = sample.applied_force
        msg.base_accel = sample.base_accel
        msg.payload_accel = sample.payload_accel
        self.frame_pub.publish(msg)
        frame_ns = time.time_ns()
        if not self.publish_standard or sample.sequence % self.standard_every:
            return frame_ns
        self.standard.publish(sample.stamp_ns, sample.leg_force, sample.base_accel,
                              sample.payload_accel)
        return frame_ns

    def handle_frames(self, items):
        """Frames from the backend: engine, immediate answers, then publish (no lock held)."""
        now = time.monotonic()
        engine = self.engine
        for item, arrival_ns in items:
            start = time.time_ns()
            with self.lock:
                if isinstance(item, str):
                    engine.reject(item)
                    continue
                sample, outputs = engine.on_sensor(item, arrival_ns, now)
                if outputs:
                    self.write_outputs(outputs)
            if sample is not None:
                frame_ns = self._publish(sample)
                done = time.time_ns()
                self.sensor_latency.add((done - arrival_ns) / 1000.0)
                if self.latency_log is not None:
                    self.latency_log.add_sensor(sample.sequence, arrival_ns, start, frame_ns,
                                                done)

    # -- reporting ------------------------------------------------------------------------
    def report(self):
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

        with self.lock:
            s = self.status_source()
        if not s:
            return                              # the loop process has not reported yet
        now = self.get_clock().now().to_msg()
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
        with self.lock:
            sensor, command = self.sensor_latency.take(), self.command_latency.take()
        msg.sensor_latency_median_us, msg.sensor_latency_p99_us = sensor
        msg.command_latency_median_us, msg.command_latency_p99_us = command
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
        stream_keys = ['state', 'silent_s', 'frames_received', 'samples_published', 'rejected',
                       *[k for k in s if k.startswith('rejected_')], 'duplicate_frames',
                       'out_of_order_frames', 'missing_samples', 'sequence_gaps',
                       'late_frames', 'session_restarts', 'samples_republished',
                       'sequence_jumps_dropped', 'sequence_jumps', 'bias_restarts',
                       'protocol_version', 'readback_samples', 'last_sequence']
        bad = {k: delta.get(k, 0) for k in ('rejected', 'duplicate_frames',
                                             'out_of_order_frames', 'missing_samples',
                                             'late_frames', 'session_restarts',
                                             'sequence_jumps_dropped', 'sequence_jumps')}
        bad = {k: v for k, v in bad.items() if v}
        if s['state'] == 'waiting':
            status('sensor stream', warn, 'no sensor frame yet', stream_keys)
        elif bad:
            status('sensor stream', warn, 'since last report: ' + ', '.join(
                f'{k} +{v}' for k, v in bad.items()), stream_keys)
        else:
            status('sensor stream', ok, f"{s['state']}, {s['samples_published']} samples",
                   stream_keys)
        # The target itself: WARN once silent past the watchdog's bound, ERROR past
        # SILENT_ERROR_S (the outputs are then its own watchdog's business, and nothing
        # reaches the graph), OK while frames come.
        if s['state'] == 'silent':
            status('target', error if s['silent_s'] > SILENT_ERROR_S else warn,
                   f"the target is silent: no sensor frame for {s['silent_s']:.2f} s "
                   f"(watchdog bound {self.engine.silence_bound_s * 1e3:.0f} ms)",
                   ['state', 'silent_s', 'last_sequence'])
        elif s['state'] != 'waiting':
            status('target', ok, f"sending: the last frame {s['silent_s'] * 1e3:.0f} ms ago",
                   ['state', 'silent_s', 'last_sequence'])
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

    def spin_timeout(self, next_report: float) -> float:
        """How long the main thread may wait in spin_once: until the next report, the hold
        deadline of an unanswered lockstep frame, at most 10 ms (shutdown, watchdog)."""
        now = time.monotonic()
        wait = min(0.01, next_report - now)
        deadline = self.engine.hold_deadline()
        if deadline is not None:
            wait = min(wait, deadline - now)
        return max(wait, 0.0)

    def destroy_node(self):
        """Leave the outputs at zero (SAFE) if there is a target to tell, close the
        backend, write the latency log, then destroy the node."""
        if not self.loop_process:          # else the loop process sent it, knowing the stream
            try:
                self.sender.send(self.engine.safe_outputs())
            except Exception:  # noqa: BLE001 - closing: the target's watchdog is the backstop
                pass
        self.backend.close()
        if self.latency_log is not None:
            try:
                self.latency_log.save(self.params['latency_log_file'])
            except OSError as exc:
                print(f'iso_daq_bridge: latency log not written: {exc}', file=sys.stderr)
        super().destroy_node()


def serve(bridge: 'BridgeNode', stop) -> int:
    """The topic-path bridge until a stop signal: the acquisition thread on the sensor
    path, this thread on commands, the lockstep hold timeout and the reports. Returns 0, or
    3 when the backend failed (said in one line)."""
    from rclpy.experimental import EventsExecutor
    executor = EventsExecutor(context=bridge.context)
    executor.add_node(bridge)
    acquisition = Acquisition(bridge, float(bridge.params['poll_timeout_s']))
    acquisition.start()
    try:
        priority = int(bridge.params['realtime_priority'])
        if priority:
            try:
                threads = set_realtime_priority(priority)
            except BackendError as exc:
                print(f'iso_daq_bridge: cannot start: {exc}', file=sys.stderr, flush=True)
                return 2
            bridge.get_logger().info(f'SCHED_FIFO priority {priority} for {threads} threads')
        period = 1.0 / max(float(bridge.params['status_rate_hz']), 0.1)
        next_report = time.monotonic() + period
        engine = bridge.engine
        while bridge.context.ok() and not stop and acquisition.is_alive():
            executor.spin_once(timeout_sec=bridge.spin_timeout(next_report))
            now = time.monotonic()
            with bridge.lock:
                ticks = engine.on_tick(now)
                if ticks:
                    bridge.write_outputs(ticks)
            if now >= next_report or engine.watchdog.tripped != bridge.last_state:
                bridge.last_state = engine.watchdog.tripped
                next_report = now + period
                bridge.report()
    finally:
        acquisition.stop()
        executor.shutdown()
    if acquisition.error is not None:
        print(f'iso_daq_bridge: stopped: {acquisition.error}', file=sys.stderr, flush=True)
        return 3
    return 0


#: What a bad start-up raises: reported in one line (node_main), never a traceback. A value
#: outside a parameter's range is refused by rclpy at declaration.
START_ERRORS = (BackendError, CalibrationError, ValueError,
                rclpy.exceptions.InvalidParameterValueException,
                rclpy.exceptions.InvalidParameterTypeException)


def main(argv=None):
    return node_main('iso_daq_bridge', lambda context: BridgeNode(context),
                     serve, START_ERRORS, argv,
                     help=lambda: help_text('iso_daq_bridge', __doc__.split('\n\n')[0], PARAMETERS))


class Acquisition(threading.Thread):
    """The sensor path in its own thread: backend.poll -> BridgeNode.handle_frames, until stop()."""

    def __init__(self, bridge: 'BridgeNode', poll_timeout_s: float):
        super().__init__(name='iso_daq_bridge acquisition', daemon=True)
        self.bridge = bridge
        self.poll_timeout_s = max(float(poll_timeout_s), 1e-4)
        self.error = None
        self._stopping = False

    def run(self):
        backend, handle = self.bridge.backend, self.bridge.handle_frames
        context = self.bridge.context
        try:
            while not self._stopping:
                items = backend.poll(self.poll_timeout_s)
                if items:
                    handle(items)
        except BackendError as exc:
            self.error = exc
        except Exception as exc:          # noqa: BLE001 - reported by the main thread
            if self._stopping or not context.ok():
                return                    # a publish cut short by SIGINT's shutdown
            self.error = BackendError(f'acquisition thread failed: {exc!r}')

    def stop(self):
        self._stopping = True
        self.join(timeout=max(1.0, 4 * self.poll_timeout_s))


if __name__ == '__main__':
    sys.exit(main())
