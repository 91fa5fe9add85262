"""iso_controller node: the isotropic controller on the suite's topics.

Thin: the law, the gains and the model come from iso_controller.core (settings.py builds
everything from the parameters); joining the leg messages is sample_join.py. The node does
the ROS side: parameters with descriptors and live validation, the payload services, the
per-sample callback, status and diagnostics.

Subscribes  legs/leg_<i>/force (WrenchStamped) x6, or sensor_frame (input: frame)
Publishes   actuator_command (ActuatorCommand, stamped with the sample it answers),
            controller/status (ControllerStatus), /diagnostics (DiagnosticArray),
            controller/design (ControllerDesign, latched: the law and its model, on every
            law change)
Services    ~/set_payload (iso_interfaces/SetPayload), ~/reload_rig (std_srvs/Trigger),
            ~/load_identification (iso_interfaces/LoadIdentification),
            ~/identify_payload (iso_interfaces/IdentifyPayload; identification_run.py)
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, WrenchStamped
from iso_interfaces.msg import (ActuatorCommand, ControllerDesign, ControllerStatus, RigInfo,
                                SensorFrame)
from iso_interfaces.srv import IdentifyPayload, LoadIdentification, SetPayload
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger

from . import topics
from .topics import set_stamp, stamp_to_ns
from .core.identified_model import (IdentificationFileError, identification_document,
                                    identified_mechanism_model, load_identification,
                                    save_identification)
from .core.modal_identification import (IdentificationError, identification_excitation,
                                        required_duration_s)
from .identification_run import IdentificationRun
from .core.discrete_design import default_filters
from .core.identify import modal_projection
from .core.mechanism import mechanism_model
from .core.rig import RigError, default_rig_path, load_rig, validate_payload
from .core.settings import (DESIGNS, MODES, ControllerSettings, SettingsError, UnstableLoop,
                            build_gains, build_law, compensates, controller_for,
                            nearest_stable_setting, replay_seconds)
from .sample_join import DUPLICATE, JoinedSample, SampleJoiner
from .core.supervisor import HOLD, RESUME, RUN, Supervisor, SupervisorConfig
from .loop_publisher import LoopPublisher
from .node_main import help_text, node_main, spin_until_stopped
from .parameters import ParameterSpec, declare_parameters
from .rig_info import LATCHED_QOS, RIG_INFO_QOS, rig_disagreement
from .timing import RecentTimes

_SETTINGS = ControllerSettings()          # the law's defaults: written once, in the core


def _setting(name, description, bounds=None, read_only=False) -> ParameterSpec:
    return ParameterSpec(getattr(_SETTINGS, name), description, bounds, read_only,
                         # YAML 1.1 reads `mode: off` (and `-p mode:=off`) as the boolean
                         # false; take it as the word the user wrote rather than refuse it.
                         dynamic_typing=(name == 'mode'))


#: The law's parameters (core.settings.ControllerSettings): name -> ParameterSpec. Ranges are
#: inclusive (ROS); the core's checks refine them (eta in the open interval, corner below the
#: g_P limit, ...).
SETTING_PARAMETERS = {
    'mode': _setting('mode', f'operating mode: one of {", ".join(MODES)}'),
    'eta': _setting('eta', 'rate of low-frequency transmissibility eta, in (0, 1)', (0.0, 1.0)),
    'corner_frequency_hz': _setting('corner_frequency_hz', 'corner frequency f_c of eq. 27, Hz',
                                    (0.0, 1000.0)),
    'damping_ratio': _setting('damping_ratio', 'active damping ratio zeta_a, > 0', (0.0, 100.0)),
    'decentralized_gain_i': _setting('decentralized_gain_i', 'g_I of the decentralized '
                                     'baseline (eq. 13), 1/s', (0.0, 1.0e5)),
    'sample_rate_hz': _setting('sample_rate_hz', 'loop sample rate, Hz (fixed at start; the rig '
                               'must sample at the same rate)', (1.0, 1.0e5), read_only=True),
    'highpass_hz': _setting('highpass_hz', 'loop high-pass corner, Hz (0 disables)',
                            (0.0, 1.0e4)),
    'highpass_order': _setting('highpass_order', 'loop high-pass order (2 removes bias drift)',
                               (1, 8)),
    'lowpass_hz': _setting('lowpass_hz', 'loop low-pass corner, Hz (0 disables; left out: 600 '
                           'Hz, or 0.3 x sample_rate_hz where that is lower)', (0.0, 5.0e4)),
    'lowpass_order': _setting('lowpass_order', 'loop low-pass order', (1, 8)),
    'delay_compensation': _setting('delay_compensation', 'extrapolate the passive force over '
                                   'hold and delay'),
    'loop_delay_samples': _setting('loop_delay_samples', 'samples between a sensor sample and '
                                   'its command being applied, beyond the hold: 0 lockstep, 1 '
                                   'free-running', (0, 100)),
    'force_limit_n': _setting('force_limit_n', 'symmetric actuator force limit, N (0: none)',
                              (0.0, 1.0e5)),
    'design': _setting('design', 'how the isotropic law is realised sampled: one of '
                       f'{", ".join(DESIGNS)} (discrete: designed for sample_rate_hz and '
                       'loop_delay_samples, its own predictor instead of delay_compensation)'),
}

#: The safety supervisor's parameters (supervisor.SupervisorConfig): name -> ParameterSpec.
_SUPERVISOR_DEFAULTS = SupervisorConfig()
SUPERVISOR_PARAMETERS = {
    'dropout_samples': ParameterSpec(_SUPERVISOR_DEFAULTS.dropout_samples,
                                     'a leg without a valid force for this many samples is a '
                                     'fault: zero force until recovery', (1, 1000000)),
    'recovery_samples': ParameterSpec(_SUPERVISOR_DEFAULTS.recovery_samples,
                                      'complete samples in a row that end a fault',
                                      (1, 1000000)),
    'fault_force_n': ParameterSpec(_SUPERVISOR_DEFAULTS.fault_force_n,
                                   'a command beyond this is taken for a diverging loop: zero '
                                   'force and a fault, N (0: no check)', (0.0, 1.0e6)),
}

#: The node's own parameters; `input` defaults to in_process in a rig process (iso_rig,
#: iso_sim_rig).
NODE_PARAMETERS = {
    'rig_file': ParameterSpec('', 'rig YAML (empty: the default rig shipped with '
                              'iso_controller); changing it reloads the model'),
    'identification_file': ParameterSpec('', "identification JSON whose Psi and natural "
                                         "frequencies the law is built on instead of the rig "
                                         "file's (empty: the rig file's); changing it "
                                         'rebuilds the law without a bump'),
    'input': ParameterSpec('legs', 'legs: join the six WrenchStamped topics by stamp; frame: '
                           'the compact sensor_frame topic; in_process: the law runs in the '
                           "rig process's own loop (iso_rig, iso_sim_rig; set by them)",
                           read_only=True),
    'use_applied_force': ParameterSpec(True, "input frame: take the passive leg force from "
                                       "the frame's applied_force (what the rig applied) "
                                       "rather than from this node's own delayed command; "
                                       'robust to late, missed and clipped commands'),
    'status_rate_hz': ParameterSpec(10.0, 'rate of controller/status and /diagnostics, Hz',
                                    (0.1, 100.0), read_only=True),
}

#: In a rig process only: how the loop's records reach the graph.
IN_PROCESS_PARAMETERS = {
    'per_sample_topics_every': ParameterSpec(100, 'publish every N-th sample on sensor_frame, '
                                             'actuator_command and the standard topics (every '
                                             'sample is on the batch topics); 0: batches only',
                                             (0, 1000000), read_only=True),
    'publish_period_s': ParameterSpec(0.01, "how often the loop's records are published, s",
                                      (0.001, 1.0), read_only=True),
}


def mode_name(value) -> str:
    """The mode parameter as a word: YAML's `off` arrives as False."""
    if value is False:
        return 'off'
    if not isinstance(value, str):
        raise SettingsError(f'mode must be one of {list(MODES)}, got {value!r}')
    return value


def _design_words(settings, law) -> str:
    """How the law is realised, for the log: the design, and whether it feeds the base
    acceleration forward (the discrete design's predictor)."""
    words = f'design {settings.design}'
    if law.uses_base_accel:
        words += ' (base acceleration fed forward)'
    return words


class ControllerNode(Node):
    """The controller's ROS interface. On its own (iso_controller_node) it runs the law in
    its subscription callbacks (input legs or frame). Given a runtime_factory (iso_rig,
    iso_sim_rig) the law runs in an in-process loop (core/loop.py) instead: the factory
    gets the node's controller and supervisor and returns the LoopRuntime; this node then
    keeps its whole interface (parameters, services, status, diagnostics) and hands every
    change to the loop at a sample boundary, and publishes the loop's records."""

    def __init__(self, runtime_factory=None, announced_rig=None, **kwargs):
        """announced_rig: in a rig process, the RigInfo of the hardware it drives (iso_rig:
        the bridge's rig name and rate); the law's rig must agree with it at start and on
        every live rig_file change (rig_info.rig_disagreement), and its rate is the default
        of sample_rate_hz. Over topics the rig's announcement on rig_info does the check."""
        super().__init__('iso_controller', **kwargs)
        self._announced_rig = announced_rig
        node_parameters = dict(NODE_PARAMETERS)
        if runtime_factory is not None:
            node_parameters['input'] = NODE_PARAMETERS['input'].with_default('in_process')
        settings = dict(SETTING_PARAMETERS)
        rate = settings.pop('sample_rate_hz')
        if announced_rig is not None:     # the rig's rate, unless the file says otherwise
            rate = rate.with_default(float(announced_rig.sample_rate_hz))
        declare_parameters(self, {'sample_rate_hz': rate})
        # lowpass_hz left out: 600 Hz, or 0.3 x the rate where that is lower (300 Hz at
        # 1 kHz), as the CLIs' default_filters.
        settings['lowpass_hz'] = settings['lowpass_hz'].with_default(
            default_filters(self.get_parameter('sample_rate_hz').value).lowpass_hz)
        declare_parameters(self, {**settings, **node_parameters, **SUPERVISOR_PARAMETERS})

        self._settings = self._settings_from_parameters()
        self._rig = self._load_rig(self.get_parameter('rig_file').value)
        self._model, self._model_source = self._modes_for(
            self._rig, self.get_parameter('identification_file').value)
        self._input = self.get_parameter('input').value
        self._check_announced(self._rig)                  # SettingsError: refuse to start
        law = self._build_law(self._model, self._settings)   # SettingsError: refuse to start
        self._controller = controller_for(law, self._settings)
        self._pending = None        # (settings, rig, model, law, source) validated, not applied
        self._forgetting_file = False   # identification_file cleared: the law is in place

        self._period_ns = period_ns = 1e9 / self._settings.sample_rate_hz
        self._joiner = SampleJoiner(topics.LEG_COUNT, period_ns)
        self._supervisor = Supervisor(self._supervisor_config())
        self._controller.restart()         # joining a moving rig: fade in, do not jump
        self._reported = {}                # counters at the last diagnostics message
        self._times = RecentTimes(2000)     # compute time per sample, s
        self._late = 0
        self._last_command = ActuatorCommand()
        self._sample_index = 0
        self._use_applied_force = self.get_parameter('use_applied_force').value
        if (self._input == 'in_process') != (runtime_factory is not None):
            raise SettingsError(f"input must be 'legs' or 'frame', got {self._input!r}"
                                if runtime_factory is None else
                                "input is 'in_process' in a rig process")
        self._runtime = None
        if runtime_factory is not None:
            self._runtime = runtime_factory(self._controller, self._supervisor)

        qos = QoSProfile(depth=topics.SAMPLE_QUEUE_DEPTH,
                         reliability=ReliabilityPolicy.RELIABLE)
        self._command_pub = None
        if self._runtime is None:
            self._command_pub = self.create_publisher(ActuatorCommand,
                                                      topics.ACTUATOR_COMMAND_TOPIC, qos)
        self._loop_publisher = None
        if self._input == 'in_process':
            # The loop reads the rig itself; this node publishes its records off the loop.
            declare_parameters(self, IN_PROCESS_PARAMETERS)
            self._loop_publisher = LoopPublisher(
                self, self._runtime.records,
                every=self.get_parameter('per_sample_topics_every').value)
            self.create_timer(self.get_parameter('publish_period_s').value,
                              self.publish_loop_records)
        elif self._input == 'legs':
            for leg, topic in enumerate(topics.LEG_FORCE_TOPICS):
                self.create_subscription(WrenchStamped, topic,
                                         self._leg_callback(leg), qos)
        else:
            self.create_subscription(SensorFrame, topics.SENSOR_FRAME_TOPIC,
                                     self._on_frame, qos)
        self._rig_info = None          # the rig's announcement (rig_info.py), topics only
        self._rig_refusal = None       # why this controller must not command that rig
        self._refused_samples = 0
        if self._runtime is None:
            self.create_subscription(RigInfo, topics.RIG_INFO_TOPIC, self._on_rig_info,
                                     RIG_INFO_QOS)
        self._status_pub = self.create_publisher(ControllerStatus,
                                                 topics.CONTROLLER_STATUS_TOPIC, 10)
        self._diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS_TOPIC, 10)
        self._design_pub = self.create_publisher(ControllerDesign,
                                                 topics.CONTROLLER_DESIGN_TOPIC, LATCHED_QOS)
        self._design_revision = -1
        self._publish_design()
        self.create_service(SetPayload, '~/set_payload', self._on_set_payload)
        self.create_service(Trigger, '~/reload_rig', self._on_reload_rig)
        self.create_service(Trigger, '~/reset_fault', self._on_reset_fault)
        self.create_service(LoadIdentification, '~/load_identification',
                            self._on_load_identification)
        self._identification = None         # the last IdentificationRun
        self.create_service(IdentifyPayload, '~/identify_payload', self._on_identify_payload)
        self.create_timer(0.05, self._poll_identification)
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self.create_timer(1.0 / self.get_parameter('status_rate_hz').value, self._publish_status)
        self.get_logger().info(
            f'{self._settings.mode} control of rig {self._rig.name!r} at '
            f'{self._settings.sample_rate_hz:g} Hz, input {self._input}, '
            f'{_design_words(self._settings, law)}; modes '
            + ', '.join(f'{f:.2f}' for f in self._model.natural_frequencies_hz) + ' Hz from '
            + self._model_source)

    # -- setup helpers ------------------------------------------------------------------
    def _settings_from_parameters(self, overrides: dict | None = None) -> ControllerSettings:
        values = {name: self.get_parameter(name).value for name in SETTING_PARAMETERS}
        values.update(overrides or {})
        values['mode'] = mode_name(values['mode'])
        return ControllerSettings(**values)

    def _supervisor_config(self) -> SupervisorConfig:
        return SupervisorConfig(**{name: self.get_parameter(name).value
                                   for name in SUPERVISOR_PARAMETERS})

    @staticmethod
    def _load_rig(path: str):
        return load_rig(path or default_rig_path())

    @staticmethod
    def _modes_for(rig, identification_file: str):
        """(model, source): the rig file's model, with its modes replaced by an
        identification file's when one is named (IdentificationFileError if unusable)."""
        model = mechanism_model(rig)
        if not identification_file:
            return model, f'rig file ({rig.name})'
        document = load_identification(identification_file, model)
        source = f'identification file {identification_file}'
        return identified_mechanism_model(model, document['natural_frequencies_hz'],
                                          document['psi'], source=source), source

    # -- the per-sample path --------------------------------------------------------------
    def _leg_callback(self, leg: int):
        joiner = self._joiner
        frame_id = topics.LEG_FRAMES[leg]

        def on_leg(msg: WrenchStamped) -> None:
            self._handle(joiner.add(stamp_to_ns(msg.header.stamp), leg, msg.wrench.force.z,
                                    msg.header.frame_id == frame_id))

        return on_leg

    def _on_frame(self, msg: SensorFrame) -> None:
        valid = msg.header.frame_id == topics.RIG_FRAME
        events = self._joiner.add_frame(stamp_to_ns(msg.header.stamp), msg.leg_force,
                                        np.full(6, valid))
        applied = None
        if self._use_applied_force:
            applied = np.asarray(msg.applied_force, dtype=float)
            if not np.all(np.isfinite(applied)):     # no usable r: not a sample to run on
                self._invalidate(events)
                applied = None
        base = np.asarray(msg.base_accel, dtype=float)
        if not np.all(np.isfinite(base)):
            if self._controller.law.uses_base_accel:   # the law's predictor needs it
                self._invalidate(events)
            base = None
        self._handle(events, applied, base)

    @staticmethod
    def _invalidate(events) -> None:
        for event in events:
            if isinstance(event, JoinedSample):
                event.valid[:] = False

    def _handle(self, events, applied_force=None, base_accel=None) -> None:
        for event in events:
            if event is DUPLICATE:
                self._command_pub.publish(self._last_command)
            else:
                self._run_sample(event, applied_force, base_accel)

    def _check_announced(self, rig) -> None:
        """SettingsError if the rig process announced another rig (or rate) than `rig`."""
        if self._announced_rig is None:
            return
        reason = rig_disagreement(self._announced_rig, rig.name,
                                  self._settings.sample_rate_hz)
        if reason:
            raise SettingsError(reason)

    def _build_law(self, model, settings):
        """build_law for this node's input: the legs input carries no base acceleration,
        so its discrete design predicts from the leg forces alone."""
        return build_law(model, settings, base_accel=self._input != 'legs')

    def _on_rig_info(self, info: RigInfo) -> None:
        self._rig_info = info
        self._check_rig()

    def _check_rig(self) -> None:
        """Compare the rig's announcement with this controller's rate and rig; while they
        disagree every sample is answered with zero force (safe_state)."""
        if self._rig_info is None:
            return
        reason = rig_disagreement(self._rig_info, self._rig.name, self._settings.sample_rate_hz)
        if reason and reason != self._rig_refusal:
            self.get_logger().error(f'refusing to command the rig: {reason}')
        elif not reason and self._rig_refusal:
            self.get_logger().info('the rig agrees with the controller now: control resumes')
            self._controller.restart()
        self._rig_refusal = reason

    def _run_sample(self, sample: JoinedSample, applied_force=None, base_accel=None) -> None:
        """Answer one final sample as the supervisor decides (supervisor.py)."""
        start = time.perf_counter()
        action = self._supervisor.on_sample(sample.valid)
        safe = False
        if self._rig_refusal:                            # another rate or rig: zero force
            action = None
            self._refused_samples += 1
        if action == RESUME:
            self._controller.restart()
            self.get_logger().info(f'{self._supervisor.resumed_because}: control resumes, '
                                   'fading in')
        if action in (RUN, RESUME):
            force = self._controller.step(sample.values, applied_force, base_accel)
            if not self._supervisor.check_command(force):
                self._controller.restart()
                force, safe = np.zeros(6), True
                self._announce_fault()
        elif action == HOLD:
            force = np.asarray(self._last_command.force, dtype=float)
        elif action is None:
            force, safe = np.zeros(6), True
        else:                                              # ZERO
            if not self._last_command.safe_state:
                self._announce_fault()
            force, safe = np.zeros(6), True
        command = ActuatorCommand()
        set_stamp(command.header.stamp, sample.stamp_ns)
        command.header.frame_id = topics.RIG_FRAME
        command.sample_index = self._sample_index
        command.force = force
        command.safe_state = safe
        self._sample_index += 1
        self._command_pub.publish(command)
        self._last_command = command
        self._times.add(time.perf_counter() - start)
        # Stamped on the wall clock (a free-running rig): an answer sent more than a period
        # after the sample time cannot act at the next sample. (Lockstep stamps start at 0.)
        age_ns = time.time_ns() - sample.stamp_ns
        if self._period_ns < age_ns < 10_000_000_000:
            self._late += 1

    # -- the in-process loop's side ------------------------------------------------------
    @property
    def rig_name(self) -> str:
        """The name of the rig the active law was designed for."""
        return self._rig.name

    @property
    def runtime(self):
        """The in-process LoopRuntime, or None when the law runs on topics."""
        return self._runtime

    @property
    def loop_publisher(self):
        """The publisher of the in-process loop's records, or None."""
        return self._loop_publisher

    def publish_loop_records(self) -> None:
        """Publish what the loop recorded and log what it reported (ROS thread)."""
        self._loop_publisher.drain()
        events = self._runtime.events
        announce = False
        while events:
            level, text = events.popleft()
            if level == 'error':     # one call site per severity (rclpy's logger rule)
                self.get_logger().error(text)
                announce = True
            else:
                self.get_logger().info(text)
        if announce:
            self._publish_status()

    def _publish_loop_status(self) -> None:
        rt = self._runtime
        c = rt.counters
        status = self._design_status()
        s = self._settings
        status.samples = c.samples
        status.late_samples = c.answered - c.within_period
        status.missing_samples = c.missed
        status.dropped_messages = rt.records.lost
        p50, p99 = rt.latency_percentiles(50, 99)
        p100 = rt.latency.maximum
        status.compute_time_median_us = p50 / 1e3
        status.compute_time_max_us = p100 / 1e3
        # Measured: a command sent within its period acts from the next sample on.
        status.loop_delay_samples = float(int(p50 // rt.period_ns) + 1) if c.answered else 0.0
        status.safe_state = rt.supervisor.in_fault
        status.fault = rt.supervisor.reason
        self._status_pub.publish(status)

        values = dict(dataclasses.asdict(c), records_lost=rt.records.lost,
                      held_total=rt.supervisor.held_samples,
                      latency_p50_us=f'{p50 / 1e3:.1f}', latency_p99_us=f'{p99 / 1e3:.1f}')
        new = {k: v - self._reported.get(k, 0) for k, v in values.items()
               if isinstance(v, int)}
        self._reported = {k: v for k, v in values.items() if isinstance(v, int)}
        problems = [f'{new[k]} {text}' for k, text in (
            ('missed', 'samples missed (a newer one was waiting)'),
            ('held', 'samples answered by holding the last command'),
            ('write_failures', 'commands that could not be sent'),
            ('changes_failed', 'changes not applied'),
            ('records_lost', 'records lost before publishing')) if new.get(k)]
        late = new['answered'] - new['within_period']
        if late:
            problems.append(f'{late} commands later than one period')
        diag = DiagnosticStatus(name='iso_controller: loop', hardware_id=self._rig.name)
        if rt.supervisor.in_fault:
            diag.level = DiagnosticStatus.ERROR
            problems.insert(0, f'FAULT, zero force: {rt.supervisor.reason}')
        elif not rt.running:
            diag.level = DiagnosticStatus.ERROR
            problems.insert(0, f'the loop is not running: {rt.error}' if getattr(
                rt, 'error', None) else 'the loop is not running')
        else:
            diag.level = DiagnosticStatus.WARN if problems else DiagnosticStatus.OK
        diag.message = '; '.join(problems) or f'{s.mode} control running in-process'
        diag.values = [KeyValue(key=k, value=str(v)) for k, v in (
            ('mode', s.mode), ('model_source', self._model_source),
            ('identification', self._identification_state()),
            ('state', rt.supervisor.state), ('fault', rt.supervisor.reason),
            ('fault_latched', rt.supervisor.latched), ('faults', rt.supervisor.faults),
            *values.items())]
        array = DiagnosticArray()
        array.header.stamp = status.header.stamp
        array.status = [diag]
        self._diag_pub.publish(array)

    def _announce_fault(self) -> None:
        self.get_logger().error(f'fault: {self._supervisor.reason}; commanding zero force')
        self._publish_status()

    # -- parameters -----------------------------------------------------------------------
    def _validate_parameters(self, parameters) -> SetParametersResult:
        """Accept a change only if the law it gives can be built; keep the old one otherwise."""
        changes = {p.name: p.value for p in parameters}
        if self._forgetting_file:               # _forget_identification_file: no new law
            return SetParametersResult(successful=True)
        setting_changes = {k: v for k, v in changes.items() if k in SETTING_PARAMETERS}
        model_changes = {'rig_file', 'identification_file'} & set(changes)
        if not setting_changes and not model_changes:
            self._pending = None
            return SetParametersResult(successful=True)      # ranges checked by ROS
        try:
            for name, value in setting_changes.items():
                if isinstance(value, float) and not math.isfinite(value):
                    raise SettingsError(f'{name} must be a finite number, got {value}')
            settings = self._settings_from_parameters(setting_changes)
            rig, model, source = self._rig, self._model, self._model_source
            if 'rig_file' in changes:
                rig = self._load_rig(changes['rig_file'])
                self._check_announced(rig)
            if model_changes:
                model, source = self._modes_for(rig, changes.get(
                    'identification_file', self.get_parameter('identification_file').value))
            law = self._build_law(model, settings)
        except UnstableLoop as error:
            reason = f'{error}; the running law is kept'
            nearest = None if model_changes else nearest_stable_setting(
                self._model, self._settings, settings, base_accel=self._input != 'legs')
            if nearest is not None:
                reason += f'; the nearest value that passes is {nearest[0]} = {nearest[1]:g}'
            self.get_logger().warning(f'rejected {changes}: {reason}')
            return SetParametersResult(successful=False, reason=reason)
        except (SettingsError, RigError, IdentificationFileError, OSError,
                ValueError) as error:
            self.get_logger().warning(f'rejected {changes}: {error}')
            return SetParametersResult(successful=False, reason=str(error))
        self._pending = (settings, rig, model, law, source)
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters) -> None:
        for parameter in parameters:
            if parameter.name == 'use_applied_force':
                self._use_applied_force = parameter.value
        if {p.name for p in parameters} & set(SUPERVISOR_PARAMETERS):
            config = self._supervisor_config()
            if self._runtime is not None:
                self._runtime.set_supervisor_config(config)
            else:
                self._supervisor.config = config
        if self._pending is None:
            return
        settings, rig, model, law, source = self._pending
        self._pending = None
        old = self._settings
        self._install(settings, rig, model, law, source,
                      restart=settings.loop_delay_samples != old.loop_delay_samples)
        changed = {f.name: getattr(settings, f.name) for f in dataclasses.fields(settings)
                   if getattr(settings, f.name) != getattr(old, f.name)}
        self.get_logger().info(f'applied {changed or "model"}; {_design_words(settings, law)}; '
                               f'modes from {source}')

    def _install(self, settings, rig, model, law, source: str,
                 restart: bool = False) -> None:
        """Switch to a new law without a bump (the core's swap_law), or restart if the
        command pipeline itself changes length (loop_delay_samples). In-process, the
        expensive half is done here and the loop commits it at a sample boundary."""
        if self._runtime is not None:
            self._hand_to_loop(settings, law, restart)
        elif restart:
            self._controller = controller_for(law, settings)
            self._controller.restart()
        else:
            self._controller.force_limit = float(settings.force_limit_n) or None
            self._controller.swap_law(law, delay_compensation=compensates(settings),
                                      replay_s=replay_seconds(settings))
        self._settings, self._rig, self._model = settings, rig, model
        if self._runtime is None:
            self._check_rig()
        self._model_source = source
        if not source.startswith('identification file'):
            self._forget_identification_file()
        self._publish_design()
        # A law that passed the stability gate (build_law) ends a latched fault on purpose.
        self._clear_fault('a law change that passed the stability gate')

    def _forget_identification_file(self) -> None:
        """identification_file to '' once the law no longer uses it (set_payload,
        reload_rig, identify_payload build on the rig file), so that the parameter says what
        is in use and setting the file again is a change that loads it."""
        if not self.get_parameter('identification_file').value:
            return
        self._forgetting_file = True
        try:
            self.set_parameters([Parameter('identification_file', Parameter.Type.STRING, '')])
        finally:
            self._forgetting_file = False

    def _hand_to_loop(self, settings, law, restart: bool) -> None:
        runtime = self._runtime
        if restart:
            fresh = controller_for(law, settings)
            fresh.restart()
            runtime.restart_with(fresh)
            return
        runtime.swap_law(law, compensates(settings), float(settings.force_limit_n) or None,
                         replay_seconds(settings))

    # -- services ---------------------------------------------------------------------------
    @property
    def _active_supervisor(self) -> Supervisor:
        return self._supervisor if self._runtime is None else self._runtime.supervisor

    def _clear_fault(self, because: str) -> str:
        """End a fault (the supervisor resumes the law, fading in, at the next whole
        sample); returns the fault that was cleared ('' if there was none)."""
        supervisor = self._active_supervisor
        reason = supervisor.reason if supervisor.in_fault else ''
        if not reason:
            return ''
        if self._runtime is not None:
            self._runtime.clear_fault(because)
        else:
            supervisor.clear(because)
        self.get_logger().info(f'fault cleared by {because}: {reason}')
        return reason

    def _on_reset_fault(self, request, response):
        """~/reset_fault: end a latched (or any) fault on purpose."""
        reason = self._clear_fault('~/reset_fault')
        response.success = bool(reason)
        response.message = (f'fault cleared, control resumes fading in: {reason}' if reason
                            else 'no fault to clear')
        return response

    def _on_set_payload(self, request, response):
        try:
            com = np.array([request.center_of_mass.x, request.center_of_mass.y,
                            request.center_of_mass.z])
            inertia = np.asarray(request.inertia, dtype=float).reshape(3, 3)
            validate_payload(request.mass, com, inertia, self._rig)
            rig = self._rig.with_payload(request.mass, com, inertia)
            model = mechanism_model(rig)
            law = self._build_law(model, self._settings)
        except (RigError, SettingsError, ValueError, np.linalg.LinAlgError) as error:
            response.success = False
            response.message = f'payload rejected, old payload kept: {error}'
            self.get_logger().warning(response.message)
            return response
        self._install(self._settings, rig, model, law, 'set_payload on the rig file')
        self._fill_model_fields(response)
        response.success = True
        response.message = (f'payload {request.mass:g} kg applied; modes '
                            + ', '.join(f'{f:.2f}' for f in model.natural_frequencies_hz)
                            + ' Hz')
        self.get_logger().info(response.message)
        return response

    def _on_reload_rig(self, request, response):
        path = self.get_parameter('rig_file').value
        try:
            rig = self._load_rig(path)
            model = mechanism_model(rig)
            law = self._build_law(model, self._settings)
        except (RigError, SettingsError, OSError, ValueError) as error:
            response.success = False
            response.message = f'rig not reloaded, old model kept: {error}'
            return response
        self._install(self._settings, rig, model, law, f'rig file ({rig.name})')
        response.success = True
        response.message = (f'rig {rig.name!r} reloaded from {path or "the default rig"}; '
                            'modes ' + ', '.join(f'{f:.2f}' for f in model.natural_frequencies_hz)
                            + ' Hz')
        return response

    def _on_load_identification(self, request, response):
        """Set identification_file: the same validation and bumpless swap as the parameter;
        a refused file keeps the old modes and says why."""
        path = str(request.path)
        results = self.set_parameters([Parameter('identification_file',
                                                 Parameter.Type.STRING, path)])
        result = results[0]
        response.success = bool(result.successful)
        response.model_source = self._model_source
        response.natural_frequencies_hz = np.asarray(self._model.natural_frequencies_hz, float)
        response.psi_condition_number = float(self._model.psi_condition_number)
        if result.successful:
            response.message = ('modes from ' + self._model_source + ': '
                                + ', '.join(f'{f:.2f}' for f in
                                            self._model.natural_frequencies_hz) + ' Hz')
        else:
            response.message = f'identification not loaded, modes kept: {result.reason}'
        return response

    # -- identify_payload -------------------------------------------------------------------
    def _loop_controller(self):
        return self._controller if self._runtime is None else self._runtime.controller

    def _held_samples(self) -> int:
        supervisor = self._supervisor if self._runtime is None else self._runtime.supervisor
        return int(supervisor.held_samples)

    def _swap_in(self, law) -> None:
        """The law the loop runs, changed bumplessly, the node's settings and model kept."""
        if self._runtime is not None:
            self._hand_to_loop(self._settings, law, restart=False)
        else:
            self._controller.swap_law(law)
        self._publish_design(mode='off')

    def _on_identify_payload(self, request, response):
        run = self._identification
        if request.result_only:
            return self._fill_identification(response, run)
        if run is not None and not run.finished:
            response.success, response.state = False, run.state
            response.message = 'an identification is already running'
            return response
        s = self._settings
        duration = float(request.duration_s) or 20.0
        band = (float(request.band_low_hz) or 10.0, float(request.band_high_hz) or 300.0)
        limit = float(s.force_limit_n)
        peak = float(request.peak_force_n) or (0.4 * limit if limit else 20.0)
        try:
            if limit and peak > limit:
                raise IdentificationError(f'peak_force_n {peak:g} N is above force_limit_n '
                                          f'{limit:g} N; ask for at most the limit')
            needed = required_duration_s(self._model, band)[0]
            if duration < needed:
                raise IdentificationError(f'duration_s {duration:g} s is too short: this rig '
                                          f'needs {needed:.2f} s for band {band} Hz')
            force = identification_excitation(s.sample_rate_hz, duration, peak, band,
                                              peak_fraction=1.0, seed=self._sample_index)
            off = self._build_law(self._model, s.replace(mode='off'))
        except (IdentificationError, SettingsError) as error:
            response.success, response.state = False, 'refused'
            response.message = f'identification not started: {error}'
            return response
        run = IdentificationRun(self._model, s.sample_rate_hz, band, force.shape[0],
                                self._held_samples(), timeout_s=60.0 + 20.0 * duration,
                                estimate_only=request.estimate_only,
                                output_file=request.output_file)
        # Open loop: the law fades out first (the isotropic law makes f follow r in band
        # and would feed the sensors' noise into the measured input; docs/identification.md).
        self._swap_in(off)
        if self._runtime is not None:
            self._runtime.inject(force)
        else:
            self._controller.inject(force)
        self._identification = run
        response.success, response.state = True, run.state
        response.message = (f'started: {duration:g} s of random force, peak {peak:g} N per '
                            f'leg, {band[0]:g}-{band[1]:g} Hz, the law faded out; then the '
                            'fit; call with result_only: true for the outcome')
        self.get_logger().info(f'identify_payload {response.message}')
        return response

    def _poll_identification(self) -> None:
        run = self._identification
        if run is None or run.finished:
            return
        run.poll(self._loop_controller(), self._held_samples())
        if run.state == 'fitted':
            self._apply_identified_payload(run)
        if run.finished:
            if run.state != 'applied':               # back to the law the node had
                self._install(self._settings, self._rig, self._model,
                              self._build_law(self._model, self._settings), self._model_source,
                              restart=True)
            # (rclpy refuses one call site logging at two severities: two calls)
            if run.state == 'refused':
                self.get_logger().warning(f'identify_payload refused: {run.message}')
            else:
                said = run.message if run.message.startswith(run.state) else \
                    f'{run.state}: {run.message}'          # no 'applied: applied: ...'
                self.get_logger().info(f'identify_payload {said}')

    def _apply_identified_payload(self, run) -> None:
        """The payload on the rig file (the estimate has passed set_payload's validation
        against it already: core.payload_estimate); without one, the identified modes
        themselves (a rig unlike its file: the joints or the leg stiffness the estimate needs
        are off, the modes are not); refused if neither builds a law."""
        payload = run.payload
        if run.output_file:
            try:
                save_identification(run.output_file, identification_document(
                    run.identified, payload, self._rig.name, run.payload_refusal))
            except OSError as error:
                run.message += f' (not written to {run.output_file}: {error})'
        if run.estimate_only:
            run.state = 'estimated'
            return
        try:
            if payload is not None:
                rig = self._rig.with_payload(payload.mass, payload.center_of_mass,
                                             payload.inertia)
                model, source = mechanism_model(rig), 'identify_payload on the rig file'
            else:
                rig, source = self._rig, 'identify_payload: identified modes'
                model = identified_mechanism_model(
                    mechanism_model(rig), run.identified.natural_frequencies_hz,
                    run.identified.psi, source=source)
            law = self._build_law(model, self._settings)
        except (RigError, SettingsError, IdentificationFileError, ValueError,
                np.linalg.LinAlgError) as error:
            run.refuse(f'{run.message}; not applied, old model kept: {error}')
            return
        # A restart, not a replaying swap: the law off, the command is zero, so rising from
        # zero is bumpless, and a law replayed on the injection's history would start with
        # integrator states that take seconds to settle.
        self._install(self._settings, rig, model, law, source, restart=True)
        run.state = 'applied'
        run.message = ('applied: ' + run.message + ('' if payload is not None else
                                                    '; the law is built on the identified '
                                                    'modes'))

    def _fill_identification(self, response, run):
        if run is None:
            response.success, response.state = False, 'idle'
            response.message = 'no identification has run'
            return response
        response.success = run.state in ('applied', 'estimated')
        response.state, response.message = run.state, run.message
        if run.payload is not None:
            p = run.payload
            response.mass, response.mass_std = float(p.mass), float(p.mass_std)
            response.center_of_mass = Point(x=float(p.center_of_mass[0]),
                                            y=float(p.center_of_mass[1]),
                                            z=float(p.center_of_mass[2]))
            response.center_of_mass_std = np.asarray(p.center_of_mass_std, float)
            response.inertia = np.asarray(p.inertia, float).ravel()
            response.inertia_std = np.asarray(p.inertia_std, float).ravel()
        if run.identified is not None:
            response.natural_frequencies_hz = np.asarray(
                run.identified.natural_frequencies_hz, float)
            response.damping_ratios = np.asarray(run.identified.damping_ratios, float)
        response.modes_passed = run.identified is not None
        response.payload_passed = run.payload is not None
        response.payload_refusal = run.payload_refusal
        response.model_source = self._model_source
        return response

    def _identification_state(self) -> str:
        run = self._identification
        return 'idle' if run is None else f'{run.state}: {run.message}'

    def _design_status(self) -> ControllerStatus:
        """A ControllerStatus with the design and model fields filled (both loop kinds)."""
        status = ControllerStatus()
        status.header.stamp = self.get_clock().now().to_msg()
        status.header.frame_id = topics.RIG_FRAME
        self._fill_design_figures(status)
        self._fill_model_fields(status)
        return status

    def _fill_design_figures(self, msg) -> None:
        """mode, eta, corner, damping and rate: the fields ControllerStatus and
        ControllerDesign share."""
        s = self._settings
        msg.mode = s.mode
        msg.eta = float(s.eta)
        msg.corner_frequency_hz = float(s.corner_frequency_hz)
        msg.damping_ratio = float(s.damping_ratio)
        msg.sample_rate_hz = float(s.sample_rate_hz)

    def _publish_design(self, mode: str | None = None) -> None:
        """controller/design: the law now in use (mode: what runs, where it is not the
        settings' mode: 'off' while identify_payload has the law faded out)."""
        self._design_revision += 1
        s, model = self._settings, self._model
        msg = ControllerDesign()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = topics.RIG_FRAME
        msg.revision = self._design_revision
        self._fill_design_figures(msg)
        msg.mode = mode or s.mode
        msg.design = s.design
        msg.model_source = self._model_source
        msg.force_limit_n = float(s.force_limit_n)
        filters = s.filters()
        msg.highpass_hz, msg.highpass_order = float(filters.highpass_hz), filters.highpass_order
        msg.lowpass_hz, msg.lowpass_order = float(filters.lowpass_hz), filters.lowpass_order
        msg.natural_frequencies_hz = np.asarray(model.natural_frequencies_hz, float)
        msg.c_over_k = float(model.c_over_k)
        projection = modal_projection(model)
        msg.base_to_modal = np.ascontiguousarray(projection.base, float).ravel()
        msg.payload_to_modal = np.ascontiguousarray(projection.payload, float).ravel()
        self._design_pub.publish(msg)

    def _fill_model_fields(self, msg) -> None:
        gains = build_gains(self._model, self._settings)
        msg.natural_frequencies_hz = np.asarray(self._model.natural_frequencies_hz, float)
        msg.g_p = np.asarray(gains.g_P, float)
        msg.g_i = np.asarray(gains.g_I, float)
        msg.g_ii = np.asarray(gains.g_II, float)
        msg.psi_condition_number = float(self._model.psi_condition_number)

    # -- status -------------------------------------------------------------------------------
    def publish_status(self) -> None:
        """controller/status and the loop's /diagnostics now (also on their timer)."""
        self._publish_status()

    def _publish_status(self) -> None:
        if self._runtime is not None:
            self._publish_loop_status()
            return
        counters = self._joiner.counters
        status = self._design_status()
        s = self._settings
        status.samples = counters.completed
        status.late_samples = self._late
        status.missing_samples = counters.missing
        status.dropped_messages = counters.dropped
        status.compute_time_median_us = self._times.percentiles(50)[0] * 1e6
        status.compute_time_max_us = self._times.maximum * 1e6
        status.loop_delay_samples = float(s.loop_delay_samples)
        status.safe_state = self._supervisor.in_fault or bool(self._rig_refusal)
        status.fault = self._rig_refusal or self._supervisor.reason
        self._status_pub.publish(status)

        diag = DiagnosticStatus(name='iso_controller: loop', hardware_id=self._rig.name)
        now = dataclasses.asdict(counters)
        now['held'] = self._supervisor.held_samples
        new = {k: v - self._reported.get(k, 0) for k, v in now.items()}
        self._reported = now
        problems = [f'{new[k]} {text}' for k, text in (
            ('rejected', 'invalid sensor values (NaN, infinite, wrong frame)'),
            ('incomplete', 'samples with a leg missing'), ('out_of_order', 'messages out of order'),
            ('stale', 'partial samples dropped'), ('missing', 'samples missing'),
            ('held', 'samples answered by holding the last command')) if new[k]]
        if self._rig_refusal:
            diag.level = DiagnosticStatus.ERROR
            problems.insert(0, f'REFUSED, zero force: {self._rig_refusal}')
        elif self._supervisor.in_fault:
            diag.level = DiagnosticStatus.ERROR
            problems.insert(0, f'FAULT, zero force: {self._supervisor.reason}')
        else:
            diag.level = DiagnosticStatus.WARN if problems else DiagnosticStatus.OK
        diag.message = '; '.join(problems) or f'{s.mode} control running'
        rig_check = ('not announced' if self._rig_info is None
                     else 'refused' if self._rig_refusal else 'agrees')
        diag.values = [KeyValue(key=k, value=str(v)) for k, v in (
            ('mode', s.mode), ('model_source', self._model_source),
            ('identification', self._identification_state()),
            ('state', self._supervisor.state),
            ('fault', self._supervisor.reason), ('fault_latched', self._supervisor.latched),
            ('faults', self._supervisor.faults),
            ('rig_check', rig_check), ('refused_samples', self._refused_samples),
            *now.items(), ('compute_time_median_us', f'{status.compute_time_median_us:.1f}'))]
        array = DiagnosticArray()
        array.header.stamp = status.header.stamp
        array.status = [diag]
        self._diag_pub.publish(array)


#: What a bad start-up raises: reported in one line (node_main), never a traceback.
START_ERRORS = (SettingsError, RigError, IdentificationFileError, OSError,
                rclpy.exceptions.InvalidParameterValueException,
                rclpy.exceptions.InvalidParameterTypeException)


#: Every parameter a controller node declares, for --help: on topics, and in a rig process.
PARAMETER_TABLES = (SETTING_PARAMETERS, NODE_PARAMETERS, SUPERVISOR_PARAMETERS)
IN_PROCESS_TABLES = PARAMETER_TABLES + (IN_PROCESS_PARAMETERS,)


def main(args=None) -> int:
    return node_main('iso_controller', lambda context: ControllerNode(context=context),
                     spin_until_stopped, START_ERRORS, args,
                     help=lambda: help_text('iso_controller_node', __doc__.split('\n\n')[0],
                                           *PARAMETER_TABLES))


if __name__ == '__main__':
    sys.exit(main())
