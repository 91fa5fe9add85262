"""iso_plant_sim node: the simulated rig on the suite's topics, in place of the hardware.

Publishes per sample what the rig publishes (iso_controller/topics.py): six leg
WrenchStamped, base and payload Imu, the compact SensorFrame, all stamped with the sample
time; subscribes to actuator_command and zero-order holds it.

Clock modes (parameter clock_mode, fixed at start):
  lockstep  sample n+1 is computed only once the command answering sample n has arrived;
            sample time is published on /clock. Deterministic at any rate and CPU load. A
            sample with no answer within resend_timeout_s is published again (a controller
            that starts late, or a lost message).
  realtime  a loop at the sample rate against the wall clock, like hardware: at each tick
            the latest command is applied; commands that come after their tick are `late`,
            samples never answered in time `missing`. The command answering sample n acts
            from sample n+1 on, so the controller's loop_delay_samples should be 1.

Services: ~/set_true_payload (iso_interfaces/SetPayload) changes the simulated payload
without telling the controller.
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from iso_controller import topics
from iso_controller.timing import RecentTimes
from iso_controller.topics import set_stamp, stamp_to_ns
from iso_controller.core.excitation import (AXES, KINDS, AxisExcitation, BaseExcitation,
                                            ExcitationError)
from iso_controller.core.rig import RigError, default_rig_path, load_rig
from iso_interfaces.msg import ActuatorCommand, SensorFrame
from iso_interfaces.srv import SetPayload
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from iso_controller.core.mechanism import mechanism_model
from iso_controller.loop_publisher import StandardTopics
from iso_controller.node_main import help_text, node_main
from iso_controller.parameters import ParameterSpec, declare_parameters
from iso_controller.rig_info import announce_rig

from .recorder_gate import recorder_gate, wait_for_progress, wait_until_recorded
from iso_controller.core.simulated_rig import SensorErrors, SimulatedRig


_AXIS_FIELDS = {   # parameter excitation.<axis>.<field>: description
    'kind': f'one of {", ".join(KINDS)}',
    'amplitude': 'amplitude, m/s^2 (x, y, z) or rad/s^2 (rx, ry, rz)',
    'frequency_hz': 'sine frequency, Hz',
    'start_hz': 'sweep start / random band low edge, Hz',
    'end_hz': 'sweep end / random band high edge, Hz',
    'duration_s': 'sweep period, s',
    'step_time_s': 'step time, s',
    'seed': 'random generator seed',
}

_ERROR_PARAMETERS = ('force_noise_std_n', 'force_bias_n', 'accel_noise_std', 'noise_seed')

#: The simulator's parameters (iso_plant_sim and iso_sim_rig): name -> ParameterSpec.
SIM_PARAMETERS = {
    'rig_file': ParameterSpec('', 'true rig YAML (empty: the default rig)', read_only=True),
    'sample_rate_hz': ParameterSpec(10000.0, 'sample rate, Hz', (1.0, 1.0e5), read_only=True),
    'clock_mode': ParameterSpec('lockstep', 'lockstep or realtime', read_only=True),
    'duration_s': ParameterSpec(0.0, 'simulated time to run, s; 0 runs until stopped. At the '
                                'end the node holds zero force and exits', (0.0, 1.0e7),
                                read_only=True),
    'resend_timeout_s': ParameterSpec(0.25, 'lockstep: publish an unanswered sample again '
                                      'after this wall time, s', (0.001, 60.0)),
    'actuator_force_limit_n': ParameterSpec(0.0, 'actuator saturation, N (0: none)',
                                            (0.0, 1.0e5)),
    'extra_delay_samples': ParameterSpec(0, 'extra whole samples before a command reaches the '
                                         'actuators', (0, 100), read_only=True),
    'force_noise_std_n': ParameterSpec(0.0, 'force sensor noise, standard deviation, N',
                                       (0.0, 1.0e3)),
    'force_bias_n': ParameterSpec([0.0] * 6, 'force sensor bias per leg, N (six values)'),
    'accel_noise_std': ParameterSpec(0.0, 'accelerometer noise, standard deviation, m/s^2 or '
                                     'rad/s^2', (0.0, 1.0e3)),
    'noise_seed': ParameterSpec(0, 'noise seed'),
    'publish_legs': ParameterSpec(True, 'publish the six leg WrenchStamped topics',
                                  read_only=True),
    'publish_imu': ParameterSpec(True, 'publish the base and payload Imu topics',
                                 read_only=True),
    'publish_frame': ParameterSpec(True, 'publish the compact sensor_frame topic',
                                   read_only=True),
    'wait_for_subscribers': ParameterSpec(0, 'before the first sample, wait until '
                                          'sensor_frame has this many subscribers (a recorder '
                                          'that must not miss sample 0)', (0, 100),
                                          read_only=True),
    'recorder_lead_samples': ParameterSpec(20000, 'lockstep, with '
                                           'wait_for_subscribers: run at most this many '
                                           "samples ahead of the slowest recorder's written "
                                           'ones (recorder/progress), so a recording that '
                                           'falls behind holds the simulation instead of '
                                           'losing samples (0: no backpressure)',
                                           (0, 1000000000), read_only=True),
    'command_watchdog_samples': ParameterSpec(20, 'realtime: no fresh command for this many '
                                              'samples drives the actuators to zero (0: '
                                              'never), as the rig bridge does', (0, 1000000)),
    'drop_legs': ParameterSpec([0], 'legs (1..6) whose force sensor is cut: their topic stops '
                               'and their sensor_frame value is NaN; [0] = none. Settable live '
                               '(fault tests)'),
    'summary_file': ParameterSpec('', 'write a JSON run summary here when duration_s has run '
                                  '(empty: none)', read_only=True),
    'clock_every': ParameterSpec(1, 'lockstep: publish /clock every this many samples (0: '
                                 'never)', (0, 100000), read_only=True),
    **{f'excitation.{axis}.{field}': ParameterSpec(getattr(AxisExcitation(), field),
                                                   f'{axis}: {text}')
       for axis in AXES for field, text in _AXIS_FIELDS.items()},
}


def latency_summary(latency: RecentTimes) -> dict:
    """The sample-to-command latency for diagnostics and the done line, ms."""
    if not latency.count:
        return {'latency_count': 0}
    p50, p99 = latency.percentiles(50, 99)
    return {'latency_count': latency.count, 'latency_p50_ms': f'{p50 * 1e3:.3f}',
            'latency_p99_ms': f'{p99 * 1e3:.3f}', 'latency_max_ms': f'{latency.maximum * 1e3:.3f}'}


class PlantSimNode(Node):
    """The simulated rig's ROS side. On its own (iso_plant_sim) it publishes every sample
    and takes actuator_command over DDS. With in_process=True (iso_sim_rig) the rig is
    stepped by the in-process loop (sim_io.SimLoopIO): this node keeps its parameters and
    ~/set_true_payload, hands every change to the loop through `submit`, and publishes
    nothing per sample (the loop's records are published by the controller node)."""

    def __init__(self, in_process: bool = False, **kwargs):
        super().__init__('iso_plant_sim', **kwargs)
        self.in_process = in_process
        self.stop = False                        # node_main's StopSignals, once serving
        self.submit = lambda change: change()   # in-process: replaced by the loop's hand-off
        self.sim_io = None                       # in-process: the SimLoopIO
        self.recorder_gate = None                # lockstep with recorders: the RecorderGate
        declare_parameters(self, SIM_PARAMETERS)

        self.sample_rate_hz = self.get_parameter('sample_rate_hz').value
        self.clock_mode = self.get_parameter('clock_mode').value
        if self.clock_mode not in ('lockstep', 'realtime'):
            raise ValueError(f"clock_mode must be 'lockstep' or 'realtime', "
                             f"got {self.clock_mode!r}")
        rig_file = self.get_parameter('rig_file').value
        rig = load_rig(rig_file or default_rig_path())
        limit = self.get_parameter('actuator_force_limit_n').value
        self.rig = SimulatedRig(
            rig, self.sample_rate_hz, self._excitation_from({}),
            force_limit_n=limit or None,
            extra_delay_samples=self.get_parameter('extra_delay_samples').value,
            sensor_errors=self._sensor_errors_from({}))
        duration = self.get_parameter('duration_s').value
        self.max_samples = int(round(duration * self.sample_rate_hz)) if duration else None
        self.done = False

        qos = QoSProfile(depth=topics.SAMPLE_QUEUE_DEPTH,
                         reliability=ReliabilityPolicy.RELIABLE)
        gp = self.get_parameter
        if in_process:
            self._init_in_process()
            self.get_logger().info(
                f'{self.clock_mode} simulation of {rig.name!r} at {self.sample_rate_hz:g} Hz, '
                'in-process loop; modes ' + ', '.join(
                    f'{f:.2f}' for f in self.rig.plant.model.natural_frequencies_hz) + ' Hz')
            return
        self._standard = StandardTopics(self, qos, legs=gp('publish_legs').value,
                                        imu=gp('publish_imu').value)
        self._frame_pub = self.create_publisher(SensorFrame, topics.SENSOR_FRAME_TOPIC, qos) \
            if gp('publish_frame').value else None
        self._clock_every = gp('clock_every').value if self.clock_mode == 'lockstep' else 0
        self._clock_pub = self.create_publisher(Clock, topics.CLOCK_TOPIC, 10) \
            if self._clock_every else None
        self._diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS_TOPIC, 10)
        # Only the rate: the simulated (true) rig may differ from the controller's model on
        # purpose (model-error studies, ~/set_true_payload), so its name is not checked.
        self._rig_announcement = announce_rig(self, '', self.sample_rate_hz)
        self.create_subscription(ActuatorCommand, topics.ACTUATOR_COMMAND_TOPIC,
                                 self._on_command, qos)
        self.create_service(SetPayload, '~/set_true_payload', self._on_set_true_payload)
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self.create_timer(1.0, self.publish_diagnostics)
        self._pending_changes = None

        self._make_messages()
        self.start_ns = 0 if self.clock_mode == 'lockstep' else time.time_ns()
        self.latest_command = None       # the newest ActuatorCommand received
        self.latency = RecentTimes(20000)   # publish of a sample to its answer, s
        self._sent_at = {}               # stamp ns -> perf_counter when published
        self._latency_window = int(min(max(self.sample_rate_hz, 64), 20000))
        self.watchdog_tripped = False
        self._dropped_legs = self._legs_to_drop(self.get_parameter('drop_legs').value)
        self.stats = dict(published=0, resent=0, late=0, missing=0, bad_commands=0,
                          stale_commands=0, watchdog_trips=0)
        self.get_logger().info(
            f'{self.clock_mode} simulation of {rig.name!r} at {self.sample_rate_hz:g} Hz; '
            'modes ' + ', '.join(f'{f:.2f}' for f in self.rig.plant.model.natural_frequencies_hz)
            + ' Hz')

    def run_summary(self) -> dict:
        """The run as plain data: samples, simulated seconds, the counters, the latency."""
        gate = self.recorder_gate
        summary = {'samples': self.rig.index,
                   'seconds': self.rig.index / self.sample_rate_hz,
                   'clock_mode': self.clock_mode, **self.stats,
                   'saturated_samples': self.rig.saturated_samples,
                   'recorder_backpressure': bool(gate and gate.active),
                   'recorder_waits': gate.refusals if gate else 0}
        for key, value in latency_summary(self.latency).items():
            summary[key] = float(value) if isinstance(value, str) else value
        return summary

    def write_summary(self) -> None:
        """run_summary() as JSON to summary_file, if one is set (tools read this, not the
        log line)."""
        path = self.get_parameter('summary_file').value
        if path:
            import json
            with open(path, 'w') as f:
                json.dump(self.run_summary(), f, indent=1)

    def running(self) -> bool:
        """The context is up and no stop was asked for (SIGINT, SIGTERM: node_main)."""
        return rclpy.ok(context=self.context) and not self.stop

    @property
    def frame_publisher(self):
        """The sensor_frame publisher (None when not publishing, or in-process)."""
        return getattr(self, '_frame_pub', None)

    @property
    def dropped_legs(self) -> frozenset:
        """Legs (0-based) whose force sensor is cut (drop_legs)."""
        return self._dropped_legs

    def _init_in_process(self) -> None:
        """What the in-process simulator keeps: parameters, the payload service, diagnostics."""
        self._diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS_TOPIC, 10)
        # the rate, as on the topic path (only the rate: see __init__)
        self._rig_announcement = announce_rig(self, '', self.sample_rate_hz)
        self.create_service(SetPayload, '~/set_true_payload', self._on_set_true_payload)
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self.create_timer(1.0, self.publish_diagnostics)
        self._pending_changes = None
        self.latency = RecentTimes(1)
        self.watchdog_tripped = False
        self._dropped_legs = self._legs_to_drop(self.get_parameter('drop_legs').value)
        self.stats = dict(late=0, missing=0, bad_commands=0)

    # -- parameters ---------------------------------------------------------------------
    def _excitation_from(self, changes: dict) -> BaseExcitation:
        axes = {}
        for axis in AXES:
            values = {}
            for field in _AXIS_FIELDS:
                name = f'excitation.{axis}.{field}'
                values[field] = changes.get(name, self.get_parameter(name).value)
            axes[axis] = AxisExcitation(**values)
        return BaseExcitation(axes, self.sample_rate_hz)

    def _sensor_errors_from(self, changes: dict) -> SensorErrors:
        def value(name):
            return changes.get(name, self.get_parameter(name).value)
        return SensorErrors(force_noise_std_n=value('force_noise_std_n'),
                            force_bias_n=tuple(value('force_bias_n')),
                            accel_noise_std=value('accel_noise_std'),
                            seed=value('noise_seed'))

    def _validate_parameters(self, parameters) -> SetParametersResult:
        changes = {p.name: p.value for p in parameters}
        try:
            for name, value in changes.items():
                if isinstance(value, float) and not math.isfinite(value):
                    raise ValueError(f'{name} must be finite, got {value}')
            if 'drop_legs' in changes:
                self._legs_to_drop(changes['drop_legs'])
            excitation = self._excitation_from(changes) \
                if any(n.startswith('excitation.') for n in changes) else None
            errors = self._sensor_errors_from(changes) \
                if any(n in _ERROR_PARAMETERS for n in changes) else None
        except (ExcitationError, ValueError, TypeError) as error:
            return SetParametersResult(successful=False, reason=str(error))
        self._pending_changes = (changes, excitation, errors)
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters) -> None:
        if self._pending_changes is None:
            return
        changes, excitation, errors = self._pending_changes
        self._pending_changes = None
        rig = self.rig
        dropped = self._legs_to_drop(changes['drop_legs']) if 'drop_legs' in changes else None

        def change(*_):
            if excitation is not None:
                rig.set_excitation(excitation)
            if errors is not None:
                rig.sensor_errors = errors
            if 'actuator_force_limit_n' in changes:
                rig.force_limit_n = changes['actuator_force_limit_n'] or None
            if dropped is not None and self.sim_io is not None:
                self.sim_io.dropped_legs = dropped

        if dropped is not None:
            self._dropped_legs = dropped
        self.submit(change)

    @staticmethod
    def _legs_to_drop(values) -> frozenset:
        legs = frozenset(int(v) for v in values if int(v) != 0)
        if not legs <= set(range(1, 7)):
            raise ValueError(f'drop_legs must name legs 1..6 (or [0] for none), got {list(values)}')
        return frozenset(leg - 1 for leg in legs)

    # -- messages -----------------------------------------------------------------------------
    def _make_messages(self) -> None:
        """Message objects reused every sample (allocation is a large part of the cost)."""
        self._frame_msg = SensorFrame()
        self._frame_msg.header.frame_id = topics.RIG_FRAME
        self._clock_msg = Clock()

    def stamp_ns(self, index: int) -> int:
        return topics.sample_stamp_ns(index, self.sample_rate_hz, self.start_ns)

    def publish_sample(self) -> int:
        """Publish the current sample on every topic; return its stamp (ns)."""
        reading = self.rig.reading()
        stamp_ns = self.stamp_ns(reading.index)
        stamp = Time()
        set_stamp(stamp, stamp_ns)
        # The control path first, so the controller starts while the rest goes out.
        leg_force = reading.leg_force
        if self._dropped_legs:
            leg_force = leg_force.copy()
            leg_force[list(self._dropped_legs)] = np.nan
        if self._frame_pub is not None:
            frame = self._frame_msg
            frame.header.stamp = stamp
            frame.sample_index = reading.index
            frame.leg_force = leg_force
            frame.applied_force = reading.applied_force
            frame.base_accel = reading.base_accel
            frame.payload_accel = reading.payload_accel
            self._frame_pub.publish(frame)
        self._standard.publish(stamp_ns, leg_force, reading.base_accel, reading.payload_accel,
                               skip_legs=self._dropped_legs)
        if self._clock_pub is not None and reading.index % self._clock_every == 0:
            self._clock_msg.clock = stamp
            self._clock_pub.publish(self._clock_msg)
        self.stats['published'] += 1
        if stamp_ns not in self._sent_at:
            self._sent_at[stamp_ns] = time.perf_counter()
            if len(self._sent_at) > self._latency_window:   # answers older than ~1 s
                self._sent_at.pop(next(iter(self._sent_at)))  # are not timed
        return stamp_ns

    def _on_command(self, msg: ActuatorCommand) -> None:
        sent = self._sent_at.pop(stamp_to_ns(msg.header.stamp), None)
        if sent is not None:
            self.latency.add(time.perf_counter() - sent)
        self.latest_command = msg

    def command_force(self, msg: ActuatorCommand) -> np.ndarray:
        """The force to apply for a command: zero (the safe value) if it is not finite."""
        force = np.asarray(msg.force, dtype=float)
        if not np.all(np.isfinite(force)):
            self.stats['bad_commands'] += 1
            return np.zeros(6)
        return force

    # -- services and diagnostics -----------------------------------------------------------
    def _on_set_true_payload(self, request, response):
        c = request.center_of_mass
        com, inertia = [c.x, c.y, c.z], np.asarray(request.inertia, float).reshape(3, 3)
        try:
            rig = self.rig.rig.with_payload(request.mass, com, inertia)    # validates
            model = mechanism_model(rig)
        except (RigError, ValueError, np.linalg.LinAlgError) as error:
            response.success = False
            response.message = f'true payload not changed: {error}'
            return response
        simulated = self.rig
        self.submit(lambda *_: simulated.set_payload(request.mass, com, inertia))
        response.success = True
        response.natural_frequencies_hz = np.asarray(model.natural_frequencies_hz, float)
        response.psi_condition_number = float(model.psi_condition_number)
        response.message = (f'simulated payload is now {rig.mass:g} kg (the controller was not '
                            'told); modes ' + ', '.join(
                                f'{f:.2f}' for f in model.natural_frequencies_hz) + ' Hz')
        self.get_logger().info(response.message)
        return response

    def publish_diagnostics(self) -> None:
        s = self.stats
        if self.sim_io is not None:            # in-process: the loop's side keeps the counts
            self.watchdog_tripped = self.sim_io.watchdog_tripped
            s = dict(s, commands=self.sim_io.commands,
                     watchdog_trips=self.sim_io.watchdog_trips)
        status = DiagnosticStatus(name='iso_plant_sim: loop', hardware_id=self.rig.rig.name)
        problems = [f'{s[k]} {k.replace("_", " ")}' for k in
                    ('late', 'missing', 'bad_commands') if s[k]]
        status.level = DiagnosticStatus.WARN if problems else DiagnosticStatus.OK
        if self.watchdog_tripped:
            status.level = DiagnosticStatus.ERROR
            problems.insert(0, 'no fresh actuator command: actuators held at zero (watchdog)')
        if self._dropped_legs:
            problems.append('force sensor cut on leg(s) '
                            + ', '.join(str(leg + 1) for leg in sorted(self._dropped_legs)))
        status.message = '; '.join(problems) or f'{self.clock_mode} simulation running'
        status.values = [KeyValue(key=k, value=str(v)) for k, v in
                         [('sample', self.rig.index), ('clock_mode', self.clock_mode),
                          ('saturated_samples', self.rig.saturated_samples), *s.items(),
                          *latency_summary(self.latency).items()]]
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        array.status = [status]
        self._diag_pub.publish(array)


def wait_for_subscribers(node: PlantSimNode, executor) -> None:
    """Hold the first sample until sensor_frame has wait_for_subscribers subscribers."""
    wanted = node.get_parameter('wait_for_subscribers').value
    if not wanted or node.frame_publisher is None:
        return
    while node.running() and node.frame_publisher.get_subscription_count() < wanted:
        executor.spin_once(timeout_sec=0.05)
    settle = time.monotonic() + 1.0              # matching completes after the count
    while time.monotonic() < settle:
        executor.spin_once(timeout_sec=0.05)


def run_lockstep(node: PlantSimNode, executor) -> None:
    """Publish a sample, wait for its answer, apply it, repeat; while a recorder is more
    than recorder_lead_samples behind, wait for it (recorder_gate.py)."""
    timeout = node.get_parameter('resend_timeout_s').value
    # One message per sample: no more in flight than half the topics' queue depth.
    gate = None if node.frame_publisher is None else \
        recorder_gate(node, node.frame_publisher.topic_name,
                      max_lead=topics.SAMPLE_QUEUE_DEPTH // 2)
    wait_for_subscribers(node, executor)
    wait_for_progress(gate, executor, node,
                      None if node.frame_publisher is None else node.frame_publisher.topic_name)
    node.recorder_gate = gate
    stamp_ns = node.publish_sample()
    sent_at = time.monotonic()
    while node.running():
        executor.spin_once(timeout_sec=timeout)
        msg = node.latest_command
        if msg is not None:
            node.latest_command = None
            answered = stamp_to_ns(msg.header.stamp)
            if answered == stamp_ns:
                node.rig.apply(node.command_force(msg))
                if node.max_samples is not None and node.rig.index >= node.max_samples:
                    node.done = True
                    wait_until_recorded(gate, node.rig.index - 1, executor, node)
                    return
                while gate is not None and not gate.allows(node.rig.index) \
                        and node.running():
                    executor.spin_once(timeout_sec=0.005)     # a recorder is behind
                stamp_ns = node.publish_sample()
                sent_at = time.monotonic()
                continue
            node.stats['stale_commands'] += 1
        if time.monotonic() - sent_at >= timeout:
            node.publish_sample()                         # nobody answered: say it again
            node.stats['resent'] += 1
            sent_at = time.monotonic()


def run_realtime(node: PlantSimNode, executor) -> None:
    """Tick at the sample rate; apply whatever command is newest, like hardware does."""
    period = 1.0 / node.sample_rate_hz
    held = np.zeros(6)
    expected_ns = None                  # stamp of the sample whose answer is due next tick
    since_fresh = 0                     # ticks since the last fresh command
    wait_for_subscribers(node, executor)
    node.start_ns = time.time_ns()
    start = time.perf_counter()
    tick = 0
    while node.running():
        deadline = start + tick * period
        while True:                      # serve callbacks until the tick is due
            remaining = deadline - time.perf_counter()
            if remaining <= 0:
                break
            executor.spin_once(timeout_sec=min(remaining, 0.05))
        msg = node.latest_command
        if tick:
            if msg is None:
                node.stats['missing'] += 1          # nothing new: the output holds
                since_fresh += 1
            else:
                node.latest_command = None
                answered = stamp_to_ns(msg.header.stamp)
                if answered < expected_ns:
                    node.stats['late'] += 1         # applied a sample later than planned
                held = node.command_force(msg)
                since_fresh = 0
                if node.watchdog_tripped:
                    node.watchdog_tripped = False
                    node.get_logger().info('commands are back: actuators follow them again')
            limit = node.get_parameter('command_watchdog_samples').value
            if limit and since_fresh >= limit and not node.watchdog_tripped:
                node.watchdog_tripped = True
                node.stats['watchdog_trips'] += 1
                node.get_logger().error(f'no fresh command for {since_fresh} samples: '
                                        'actuators to zero')
                node.publish_diagnostics()
            node.rig.apply(np.zeros(6) if node.watchdog_tripped else held)
            if node.max_samples is not None and node.rig.index >= node.max_samples:
                node.done = True
                return
        expected_ns = node.publish_sample()
        tick += 1
        if time.perf_counter() - deadline > 100 * period:   # fell far behind: do not burst
            start = time.perf_counter() - tick * period


def serve(node: PlantSimNode, executor) -> None:
    """Run the simulation on `executor` (which may serve other nodes too) until it is done
    or shut down; then hold still for a moment so the last messages leave."""
    from rclpy.executors import ExternalShutdownException
    try:
        if node.clock_mode == 'lockstep':
            run_lockstep(node, executor)
        else:
            run_realtime(node, executor)
        if node.done:
            node.get_logger().info(
                f'done: {node.rig.index} samples ({node.rig.index / node.sample_rate_hz:g} s); '
                + ', '.join(f'{k} {v}' for k, v in node.stats.items()) + '; '
                + ', '.join(f'{k} {v}' for k, v in latency_summary(node.latency).items()))
            node.write_summary()
            node.publish_diagnostics()
            end = time.monotonic() + 0.2
            while time.monotonic() < end:
                executor.spin_once(timeout_sec=0.05)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass


#: What a bad start-up raises: reported in one line (node_main), never a traceback.
START_ERRORS = (RigError, ExcitationError, ValueError,
                rclpy.exceptions.InvalidParameterValueException,
                rclpy.exceptions.InvalidParameterTypeException)


def serve_until_stopped(nodes, stop) -> None:
    """Serve the simulator (the first node) and any other nodes (a composed controller) on
    one EventsExecutor until the simulation is done or a stop signal arrives."""
    from rclpy.experimental import EventsExecutor
    nodes = list(nodes) if isinstance(nodes, (list, tuple)) else [nodes]
    sim = nodes[0]
    sim.stop = stop
    executor = EventsExecutor(context=sim.context)
    for node in nodes:
        executor.add_node(node)
    try:
        serve(sim, executor)
    finally:
        executor.shutdown()


def main(args=None) -> int:
    return node_main('iso_plant_sim', lambda context: PlantSimNode(context=context),
                     serve_until_stopped, START_ERRORS, args,
                     help=lambda: help_text('iso_plant_sim', __doc__.split('\n\n')[0],
                                           SIM_PARAMETERS))


if __name__ == '__main__':
    sys.exit(main())
