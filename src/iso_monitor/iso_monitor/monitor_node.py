"""iso_monitor: the isolation of a running loop, per mode, once a second; off the control
path (any machine on the graph: it only subscribes, and commands nothing).

Thin: the estimates are estimate.py's (iso_analyze's estimator on a sliding window), the
loop's health is health.py's. The node keeps the window, follows the controller's design
(controller/design, latched: it restarts the window on every law change and says so), and
publishes.

Subscribes  sensor_frame_batch, actuator_command_batch (every sample of an in-process loop),
            or sensor_frame, actuator_command (the topic path); controller/design,
            controller/status
Publishes   monitor/modes (iso_interfaces/MonitorReport), monitor/transmissibility
            (iso_interfaces/ModalTransmissibility), /diagnostics ('iso_monitor: isotropy':
            WARN when a mode leaves warn_band of its design or cannot be estimated)
"""

from __future__ import annotations

import math
import sys

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from iso_controller import topics
from iso_controller.core.control_law import FilterSpec
from iso_controller.loop_publisher import batch_qos, sample_qos
from iso_controller.node_main import help_text, node_main, spin_until_stopped
from iso_controller.parameters import ParameterSpec, declare_parameters
from iso_controller.rig_info import LATCHED_QOS
from iso_interfaces.msg import (ActuatorCommand, ActuatorCommandBatch, ControllerDesign,
                                ControllerStatus, ModalTransmissibility, MonitorReport,
                                SensorFrame, SensorFrameBatch)
from rclpy.node import Node

from .estimate import (FIGURES, Design, SampleWindow, deviations, design_db, drifted,
                       estimate_window, grid_db)
from .health import LoopHealth

PARAMETERS = {
    'window_s': ParameterSpec(10.0, 'length of the sliding window the estimates come from, '
                              's of samples', (1.0, 600.0), read_only=True),
    'settle_s': ParameterSpec(1.0, 'after a law change (or a gap), the first seconds of '
                              'samples left out: records in flight and the ring-down of the '
                              'change', (0.0, 60.0), read_only=True),
    'min_window_s': ParameterSpec(4.0, 'samples the window needs before it is estimated, s',
                                  (0.5, 600.0), read_only=True),
    'resolution_hz': ParameterSpec(0.5, 'Welch frequency resolution, Hz (iso_analyze '
                                   '--resolution-hz); the window holds at least 4 segments',
                                   (0.01, 100.0)),
    'band_low_hz': ParameterSpec(2.0, 'fit band, low end, Hz (iso_analyze --band-hz)',
                                 (0.0, 1.0e4)),
    'band_high_hz': ParameterSpec(20.0, 'fit band, high end, Hz', (0.0, 1.0e4)),
    'min_coherence': ParameterSpec(0.8, 'bins below this coherence are left out of the fits '
                                   'and of the transmissibility', (0.0, 1.0)),
    'warn_band': ParameterSpec(0.15, 'a mode whose eta, corner or damping is further than '
                               'this from the design (relative) raises a WARN', (0.0, 10.0)),
    'report_period_s': ParameterSpec(1.0, 'how often the figures are published, s',
                                     (0.1, 60.0), read_only=True),
    'grid_low_hz': ParameterSpec(1.0, 'transmissibility grid, lowest frequency, Hz',
                                 (0.01, 1.0e4), read_only=True),
    'grid_high_hz': ParameterSpec(200.0, 'transmissibility grid, highest frequency, Hz',
                                  (0.1, 1.0e5), read_only=True),
    'grid_points': ParameterSpec(60, 'transmissibility grid, points (log-spaced)', (2, 2000),
                                 read_only=True),
}


def design_from_message(msg: ControllerDesign) -> Design:
    return Design(
        revision=int(msg.revision), mode=msg.mode, eta=float(msg.eta),
        corner_hz=float(msg.corner_frequency_hz), damping_ratio=float(msg.damping_ratio),
        sample_rate_hz=float(msg.sample_rate_hz), force_limit_n=float(msg.force_limit_n),
        filters=FilterSpec(float(msg.highpass_hz), int(msg.highpass_order),
                           float(msg.lowpass_hz), int(msg.lowpass_order)),
        natural_frequencies_hz=np.asarray(msg.natural_frequencies_hz, dtype=float),
        c_over_k=float(msg.c_over_k),
        base_to_modal=np.asarray(msg.base_to_modal, dtype=float).reshape(6, 6),
        payload_to_modal=np.asarray(msg.payload_to_modal, dtype=float).reshape(6, 6))


def _rows(values) -> np.ndarray:
    return np.asarray(values, dtype=float).reshape(-1, 6)


class MonitorNode(Node):
    def __init__(self, **kwargs):
        super().__init__('iso_monitor', **kwargs)
        declare_parameters(self, PARAMETERS)
        value = self._value
        self._design = None
        self._window = None
        self._health = LoopHealth()
        self._fault = ''
        self._batches_seen = False     # batches carry every sample: the per-sample topics
        self._note = 'waiting for controller/design'   # then only every N-th: ignored
        low, high = value('grid_low_hz'), value('grid_high_hz')
        if not 0 < low < high:
            raise ValueError(f'grid_low_hz must be below grid_high_hz, got {low} and {high}')
        self._grid = np.geomspace(low, high, value('grid_points'))
        self.create_subscription(ControllerDesign, topics.CONTROLLER_DESIGN_TOPIC,
                                 self._on_design, LATCHED_QOS)
        self.create_subscription(ControllerStatus, topics.CONTROLLER_STATUS_TOPIC,
                                 self._on_status, 10)
        self.create_subscription(SensorFrameBatch, topics.SENSOR_FRAME_BATCH_TOPIC,
                                 self._on_frame_batch, batch_qos())
        self.create_subscription(ActuatorCommandBatch, topics.ACTUATOR_COMMAND_BATCH_TOPIC,
                                 self._on_command_batch, batch_qos())
        self.create_subscription(SensorFrame, topics.SENSOR_FRAME_TOPIC, self._on_frame,
                                 sample_qos())
        self.create_subscription(ActuatorCommand, topics.ACTUATOR_COMMAND_TOPIC,
                                 self._on_command, sample_qos())
        self._report_pub = self.create_publisher(MonitorReport, topics.MONITOR_MODES_TOPIC, 10)
        self._grid_pub = self.create_publisher(ModalTransmissibility,
                                               topics.MONITOR_TRANSMISSIBILITY_TOPIC, 10)
        self._diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS_TOPIC, 10)
        self.create_timer(value('report_period_s'), self._report)
        self.get_logger().info(
            f'monitoring over a {value("window_s"):g} s window, reports every '
            f'{value("report_period_s"):g} s, WARN beyond {100 * value("warn_band"):g} % of '
            'the design')

    def _value(self, name):
        return self.get_parameter(name).value

    # -- inputs -------------------------------------------------------------------------
    def _on_design(self, msg: ControllerDesign) -> None:
        design = design_from_message(msg)
        old = self._design
        self._design = design
        fs = design.sample_rate_hz
        if self._window is None or old is None or old.sample_rate_hz != fs:
            self._window = SampleWindow(int(round(self._value('window_s') * fs)),
                                        int(round(self._value('settle_s') * fs)))
        else:
            self._window.restart()
        self._note = (f'law change (design revision {design.revision}: {design.mode}, '
                      f'eta {design.eta:g}, corner {design.corner_hz:g} Hz, damping '
                      f'{design.damping_ratio:g}, modes from {msg.model_source}): window '
                      'restarted' if old is not None else
                      f'design revision {design.revision} received')
        self.get_logger().info(self._note)

    def _on_status(self, msg: ControllerStatus) -> None:
        self._fault = msg.fault

    def _add_samples(self, first_index: int, base, payload) -> None:
        if self._window is None:
            return
        restarted = self._window.add(first_index, _rows(base), _rows(payload))
        if restarted:
            self._note = f'window restarted: {restarted}'

    def _on_frame_batch(self, msg: SensorFrameBatch) -> None:
        self._batches_seen = True
        self._add_samples(int(msg.first_sample_index), msg.base_accel, msg.payload_accel)

    def _on_frame(self, msg: SensorFrame) -> None:
        if not self._batches_seen:
            self._add_samples(int(msg.sample_index), msg.base_accel, msg.payload_accel)

    def _force_limit(self) -> float:
        return self._design.force_limit_n if self._design is not None else 0.0

    def _on_command_batch(self, msg: ActuatorCommandBatch) -> None:
        self._batches_seen = True
        self._health.add(int(msg.first_sample_index), _rows(msg.force),
                         np.asarray(msg.safe_state, dtype=bool), self._force_limit(),
                         np.frombuffer(bytes(msg.action), np.uint8),
                         np.asarray(msg.within_period, dtype=bool),
                         np.asarray(msg.latency_ns, dtype=np.int64))

    def _on_command(self, msg: ActuatorCommand) -> None:
        if not self._batches_seen:
            self._health.add(int(msg.sample_index), _rows(msg.force),
                             np.array([msg.safe_state]), self._force_limit())

    # -- the report ---------------------------------------------------------------------
    def _report(self) -> None:
        design, window = self._design, self._window
        report = MonitorReport()
        report.header.stamp = self.get_clock().now().to_msg()
        report.header.frame_id = topics.RIG_FRAME
        report.warn_band = float(self._value('warn_band'))
        nan6 = [math.nan] * 6
        for name in ('eta', 'eta_std', 'corner_frequency_hz', 'corner_frequency_hz_std',
                     'damping_ratio', 'damping_ratio_std', 'mean_coherence',
                     'eta_deviation', 'corner_deviation', 'damping_deviation'):
            setattr(report, name, nan6)
        health = self._health.take()
        for name in ('samples', 'missing_samples', 'late_samples', 'missed_samples',
                     'held_samples', 'safe_state_samples', 'saturated_samples'):
            setattr(report, name, getattr(health, name))
        report.worst_leg_force_n = health.worst_leg_force_n
        report.fault = self._fault
        estimate = None
        if design is not None and window is not None:
            report.design_revision = design.revision
            report.window_s = window.count / design.sample_rate_hz
            if window.count:
                report.first_sample_index = window.first_index
                report.last_sample_index = window.last_index
            if report.window_s >= self._value('min_window_s'):
                estimate = self._estimate(design, window)
        problems = []
        if estimate is not None:
            self._fill_estimate(report, estimate, design, problems)
            self._publish_grid(report, estimate, design)
        report.note = self._note if estimate is None or not problems else \
            '; '.join(problems)
        self._report_pub.publish(report)
        self._publish_diagnostics(report, problems, estimate is not None)

    def _estimate(self, design, window):
        base, payload = window.arrays()
        try:
            return estimate_window(base, payload, design,
                                   (self._value('band_low_hz'), self._value('band_high_hz')),
                                   self._value('resolution_hz'), self._value('min_coherence'))
        except ValueError as error:
            self._note = f'no estimate: {error}'
            return None

    def _fill_estimate(self, report, estimate, design, problems) -> None:
        report.welch_averages = int(estimate.averages)
        for name, field in (('eta', 'eta'), ('corner_hz', 'corner_frequency_hz'),
                            ('damping_ratio', 'damping_ratio')):
            setattr(report, field, estimate.values(name).tolist())
            setattr(report, field + '_std', estimate.values(name + '_std').tolist())
        report.mean_coherence = estimate.values('mean_coherence').tolist()
        deviation = deviations(estimate, design)
        report.eta_deviation = deviation['eta'].tolist()
        report.corner_deviation = deviation['corner_hz'].tolist()
        report.damping_deviation = deviation['damping_ratio'].tolist()
        out = drifted(deviation, report.warn_band)
        report.drifted = out.tolist()
        fitted = np.all(np.isfinite(np.stack([estimate.values(n) for n in FIGURES])), axis=0)
        report.valid = bool(fitted.all())
        min_coherence = self._value('min_coherence')
        for i in np.flatnonzero(~fitted):
            coherence = estimate.modes[i].mean_coherence
            problems.append(
                f'mode {i + 1}: no estimate: coherence {coherence:.2f} over the band, not '
                'excited or a sensor failing' if not coherence >= min_coherence else
                f'mode {i + 1}: no estimate: its transmissibility does not have the shape '
                'of eq. 27 over the band (a law far from its design?)')
        for i in np.flatnonzero(out):
            worst = max(FIGURES, key=lambda n: abs(np.nan_to_num(deviation[n][i])))
            problems.append(f'mode {i + 1}: {worst} {getattr(estimate.modes[i], worst):.3g} '
                            f'is {100 * deviation[worst][i]:+.1f} % from the design '
                            f'{design.figures()[worst]:g} (band {100 * report.warn_band:g} '
                            '%): a payload changed untold, or a sensor failing?')

    def _publish_grid(self, report, estimate, design) -> None:
        grid = ModalTransmissibility()
        grid.header = report.header
        grid.design_revision = report.design_revision
        grid.frequency_hz = self._grid.tolist()
        grid.log10_frequency_hz = np.log10(self._grid).tolist()
        grid.design_db = design_db(design, self._grid).tolist()
        measured = grid_db(estimate, self._grid, self._value('min_coherence'))
        for i in range(6):
            setattr(grid, f'mode_{i + 1}_db', measured[i].tolist())
        self._grid_pub.publish(grid)

    def _publish_diagnostics(self, report, problems, estimated: bool) -> None:
        status = DiagnosticStatus(name='iso_monitor: isotropy',
                                  hardware_id=topics.RIG_FRAME)
        if problems:
            status.level = DiagnosticStatus.WARN
            status.message = '; '.join(problems)
        elif estimated:
            status.level = DiagnosticStatus.OK
            status.message = (f'every mode within {100 * report.warn_band:g} % of the design'
                              if self._design.compares else
                              f'{self._design.mode}: no isotropic design to compare with')
        else:
            status.level = DiagnosticStatus.OK
            status.message = f'no estimate yet ({report.window_s:.1f} s of samples): ' \
                + self._note
        status.values = [KeyValue(key=k, value=str(v)) for k, v in (
            ('design_revision', report.design_revision),
            ('window_s', f'{report.window_s:.2f}'),
            *((f'mode_{i + 1}', f'eta {report.eta[i]:.3f}, corner '
               f'{report.corner_frequency_hz[i]:.3f} Hz, damping {report.damping_ratio[i]:.3f}')
              for i in range(6)),
            ('samples', report.samples), ('missing_samples', report.missing_samples),
            ('missed_samples', report.missed_samples), ('held_samples', report.held_samples),
            ('saturated_samples', report.saturated_samples))]
        array = DiagnosticArray()
        array.header.stamp = report.header.stamp
        array.status = [status]
        self._diag_pub.publish(array)


START_ERRORS = (ValueError, rclpy.exceptions.InvalidParameterValueException,
                rclpy.exceptions.InvalidParameterTypeException)


def main(args=None) -> int:
    return node_main('iso_monitor', lambda context: MonitorNode(context=context),
                     spin_until_stopped, START_ERRORS, args,
                     help=lambda: help_text('iso_monitor', __doc__.split('\n\n')[0],
                                           PARAMETERS))


if __name__ == '__main__':
    sys.exit(main())
