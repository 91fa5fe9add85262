"""Calibration of the rig's analog channels: raw volts <-> SI, and newtons -> output volts.

A calibration file (YAML, see config/calibration_default.yaml) lists
  * inputs: the analog input channels in frame order, each either
      - kind: force, one per leg: F [N] = sign * sensitivity_n_per_v * (V - offset_v)
      - kind: accel, single-axis accelerometers on the base or the payload plate:
        reading [m/s^2] = sign * (V - offset_v) / (sensitivity_mv_per_g / 1000) * G0
        measured at `position` (m, rig frame) along the unit vector `direction`;
  * plates: frame id and reference point (m, rig frame) of each plate's 6-DOF
    acceleration (base: the rig-frame origin; payload: its centre of mass);
  * outputs: one drive channel per leg: V_out = sign * F / (actuator_gain_n_per_v *
    amplifier_gain), F in N at the leg, actuator gain in N per volt at the piezo, amplifier
    gain in volts at the piezo per volt at the DAQ output; range_v the output range;
  * bias: the start-up bias window (samples averaged with the actuators held at zero).

A rigid plate's acceleration at a point p is a + alpha x (p - ref), so a single-axis
reading along u is [u^T, ((p - ref) x u)^T] [a; alpha]. The plate's 6-DOF acceleration
[ax, ay, az, alpha_x, alpha_y, alpha_z] (m/s^2, rad/s^2) is the least-squares solution over
its accelerometers; the layout must observe all six (checked at load).

Pure Python (numpy, yaml), no ROS import.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from iso_controller.core.yaml_file import load_yaml_file

__all__ = [
    'G0', 'PLATES', 'BiasEstimator', 'Calibration', 'CalibrationError', 'InputChannel',
    'OutputChannel', 'Plate', 'calibration_from_dict', 'load_calibration',
]

G0 = 9.80665          # standard gravity, m/s^2 per g
PLATES = ('base', 'payload')
LEGS = 6
#: Largest acceptable condition number of a plate's accelerometer matrix.
MAX_LAYOUT_CONDITION = 1e3


class CalibrationError(ValueError):
    """A calibration file that cannot be used; the message names the field and the fix."""


@dataclasses.dataclass(frozen=True)
class InputChannel:
    """One analog input. Units: sensitivity N/V (force) or mV/g (accel), volts, metres."""

    name: str
    kind: str                      # 'force' or 'accel'
    sensitivity: float             # N/V for force, mV/g for accel
    offset_v: float = 0.0
    sign: float = 1.0
    range_v: float = 10.0          # +-range of the input, V
    saturation_v: float = 9.9      # |V| at or above this counts as saturated, V
    leg: int = 0                   # force: 1..6
    plate: str = ''                # accel: 'base' or 'payload'
    position: tuple = (0.0, 0.0, 0.0)    # accel: m, rig frame
    direction: tuple = (0.0, 0.0, 1.0)   # accel: unit vector, rig frame
    remove_bias: bool = True
    daq_channel: str = ''          # physical channel for hardware backends, e.g. Dev1/ai0

    @property
    def si_per_volt(self) -> float:
        """N per V (force) or m/s^2 per V (accel), sign included."""
        if self.kind == 'force':
            return self.sign * self.sensitivity
        return self.sign * G0 * 1000.0 / self.sensitivity


@dataclasses.dataclass(frozen=True)
class OutputChannel:
    """One analog output driving one leg's piezo amplifier."""

    name: str
    leg: int                        # 1..6
    actuator_gain_n_per_v: float    # N of leg force per V at the piezo
    amplifier_gain: float = 12.0    # V at the piezo per V at the DAQ output
    sign: float = 1.0
    range_v: tuple = (-10.0, 10.0)  # DAQ output range, V
    daq_channel: str = ''

    @property
    def volts_per_newton(self) -> float:
        return self.sign / (self.actuator_gain_n_per_v * self.amplifier_gain)


@dataclasses.dataclass(frozen=True)
class Plate:
    frame: str
    reference_point: tuple          # m, rig frame


def _finite(value, where: str, positive=False) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise CalibrationError(f'{where}: expected a number, got {value!r}') from None
    if not math.isfinite(number) or (positive and number <= 0.0):
        raise CalibrationError(f'{where}: must be {"positive and " if positive else ""}'
                               f'finite, got {value!r}')
    return number


def _vector3(value, where: str) -> tuple:
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise CalibrationError(f'{where}: expected [x, y, z], got {value!r}')
    return tuple(_finite(v, f'{where}[{i}]') for i, v in enumerate(value))


def _sign(value, where: str) -> float:
    if value not in (1, -1, 1.0, -1.0):
        raise CalibrationError(f'{where}: sign must be 1 or -1, got {value!r}')
    return float(value)


def _check_keys(entry: Mapping, allowed: set, where: str) -> None:
    unknown = sorted(set(entry) - allowed)
    if unknown:
        raise CalibrationError(f'{where}: unknown key(s) {unknown}; allowed: {sorted(allowed)}')


_INPUT_KEYS = {'name', 'kind', 'sensitivity_n_per_v', 'sensitivity_mv_per_g', 'offset_v',
               'sign', 'range_v', 'saturation_v', 'leg', 'plate', 'position', 'direction',
               'remove_bias', 'daq_channel'}
_OUTPUT_KEYS = {'name', 'leg', 'actuator_gain_n_per_v', 'amplifier_gain', 'sign', 'range_v',
                'daq_channel'}


def _named_entry(entry: Any, index: int, section: str, keys, default_prefix: str):
    """(name, where) of entry `index` of a channel list, checked to be a mapping with
    known keys; `where` names it in error messages."""
    where = f'{section}[{index}]'
    if not isinstance(entry, Mapping):
        raise CalibrationError(f'{where}: expected a mapping, got {entry!r}')
    _check_keys(entry, keys, where)
    name = str(entry.get('name', f'{default_prefix}{index}'))
    return name, f'{section}[{index}] ({name})'


def _input(entry: Any, index: int) -> InputChannel:
    name, where = _named_entry(entry, index, 'inputs', _INPUT_KEYS, 'ai')
    kind = entry.get('kind')
    range_v = _finite(entry.get('range_v', 10.0), f'{where}.range_v', positive=True)
    common = dict(
        name=name, kind=kind,
        offset_v=_finite(entry.get('offset_v', 0.0), f'{where}.offset_v'),
        sign=_sign(entry.get('sign', 1), f'{where}.sign'),
        range_v=range_v,
        saturation_v=_finite(entry.get('saturation_v', 0.99 * range_v),
                             f'{where}.saturation_v', positive=True),
        remove_bias=bool(entry.get('remove_bias', True)),
        daq_channel=str(entry.get('daq_channel', '')))
    if kind == 'force':
        leg = entry.get('leg')
        if leg not in range(1, LEGS + 1):
            raise CalibrationError(f'{where}.leg: a force channel names its leg 1..6, '
                                   f'got {leg!r}')
        return InputChannel(sensitivity=_finite(entry.get('sensitivity_n_per_v'),
                                                f'{where}.sensitivity_n_per_v', True),
                            leg=int(leg), **common)
    if kind == 'accel':
        plate = entry.get('plate')
        if plate not in PLATES:
            raise CalibrationError(f'{where}.plate: must be one of {list(PLATES)}, '
                                   f'got {plate!r}')
        direction = np.array(_vector3(entry.get('direction'), f'{where}.direction'))
        norm = np.linalg.norm(direction)
        if abs(norm - 1.0) > 1e-3:
            raise CalibrationError(f'{where}.direction: must be a unit vector, |u| = {norm:g}')
        return InputChannel(sensitivity=_finite(entry.get('sensitivity_mv_per_g'),
                                                f'{where}.sensitivity_mv_per_g', True),
                            plate=plate,
                            position=_vector3(entry.get('position'), f'{where}.position'),
                            direction=tuple(direction / norm), **common)
    raise CalibrationError(f"{where}.kind: must be 'force' or 'accel', got {kind!r}")


def _output(entry: Any, index: int) -> OutputChannel:
    name, where = _named_entry(entry, index, 'outputs', _OUTPUT_KEYS, 'ao')
    leg = entry.get('leg')
    if leg not in range(1, LEGS + 1):
        raise CalibrationError(f'{where}.leg: must be 1..6, got {leg!r}')
    rng = entry.get('range_v', [-10.0, 10.0])
    if not isinstance(rng, (list, tuple)) or len(rng) != 2:
        raise CalibrationError(f'{where}.range_v: expected [min, max], got {rng!r}')
    low, high = (_finite(v, f'{where}.range_v') for v in rng)
    if not low < 0.0 < high:
        raise CalibrationError(f'{where}.range_v: need min < 0 < max (zero must be an '
                               f'output), got {rng!r}')
    return OutputChannel(
        name=name, leg=int(leg),
        actuator_gain_n_per_v=_finite(entry.get('actuator_gain_n_per_v'),
                                      f'{where}.actuator_gain_n_per_v', True),
        amplifier_gain=_finite(entry.get('amplifier_gain', 12.0), f'{where}.amplifier_gain',
                               True),
        sign=_sign(entry.get('sign', 1), f'{where}.sign'), range_v=(low, high),
        daq_channel=str(entry.get('daq_channel', '')))


def _skew_rows(positions: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Rows [u^T, (r x u)^T]: reading = row @ [a; alpha] for a rigid plate."""
    return np.hstack([directions, np.cross(positions, directions)])


class Calibration:
    """A validated calibration: the linear maps between raw volts and SI quantities.

    Physical vector layout (18): leg forces N (6), base plate [a m/s^2 x3, alpha rad/s^2 x3]
    at its reference point, payload plate the same.
    """

    def __init__(self, inputs, outputs, plates: Mapping[str, Plate], bias_window: int,
                 name: str = 'calibration'):
        self.name = name
        self.inputs = tuple(inputs)
        self.outputs = tuple(outputs)
        self.plates = dict(plates)
        self.bias_window = int(bias_window)
        n = len(self.inputs)
        self.offsets = np.array([c.offset_v for c in self.inputs])
        self.saturation_v = np.array([c.saturation_v for c in self.inputs])
        self._lowest_saturation_v = float(self.saturation_v.min()) if n else 0.0
        self.remove_bias_mask = np.array([c.remove_bias for c in self.inputs])
        self.names = tuple(c.name for c in self.inputs)
        gains = np.array([c.si_per_volt for c in self.inputs])
        # forward: physical = A @ (raw - offsets); inverse: raw = offsets + B @ physical
        self.A = np.zeros((18, n))
        self.B = np.zeros((n, 18))
        legs = [c.leg for c in self.inputs if c.kind == 'force']
        if sorted(legs) != list(range(1, LEGS + 1)):
            raise CalibrationError(f'inputs: need exactly one force channel per leg 1..6, '
                                   f'got legs {sorted(legs)}')
        for j, c in enumerate(self.inputs):
            if c.kind == 'force':
                self.A[c.leg - 1, j] = gains[j]
                self.B[j, c.leg - 1] = 1.0 / gains[j]
        self.layout = {}
        for k, plate in enumerate(PLATES):
            if plate not in self.plates:
                raise CalibrationError(f'plates.{plate}: missing (frame, reference_point)')
            idx = [j for j, c in enumerate(self.inputs) if c.kind == 'accel' and c.plate == plate]
            ref = np.array(self.plates[plate].reference_point)
            rows = _skew_rows(np.array([self.inputs[j].position for j in idx]).reshape(-1, 3)
                              - ref,
                              np.array([self.inputs[j].direction for j in idx]).reshape(-1, 3))
            if len(idx) < 6 or np.linalg.matrix_rank(rows) < 6:
                raise CalibrationError(
                    f'inputs: the {plate} plate accelerometers ({len(idx)}) do not observe '
                    'all 6 DOF (rank < 6); use at least 6 single-axis sensors, e.g. a '
                    'vertical and a tangential one at each of 3 points around the plate')
            cond = np.linalg.cond(rows)
            if cond > MAX_LAYOUT_CONDITION:
                raise CalibrationError(f'inputs: the {plate} plate accelerometer layout is '
                                       f'ill-conditioned (cond {cond:.3g} > '
                                       f'{MAX_LAYOUT_CONDITION:g}); spread the sensors out')
            self.layout[plate] = rows
            solve = np.linalg.pinv(rows)           # (6, m): least squares
            base_row = 6 + 6 * k
            for col, j in enumerate(idx):
                self.A[base_row:base_row + 6, j] = solve[:, col] * gains[j]
                self.B[j, base_row:base_row + 6] = rows[col] / gains[j]
        legs_out = sorted(o.leg for o in self.outputs)
        if legs_out != list(range(1, LEGS + 1)):
            raise CalibrationError(f'outputs: need exactly one output per leg 1..6, got legs '
                                   f'{legs_out}')
        # output volts (channel order) = V @ force (leg order)
        self.output_matrix = np.zeros((len(self.outputs), LEGS))
        for i, o in enumerate(self.outputs):
            self.output_matrix[i, o.leg - 1] = o.volts_per_newton
        # Inverted once: the loop converts every sample (a solve costs ~15 us, a product ~1).
        self._output_inverse = np.linalg.inv(self.output_matrix)
        self.output_low = np.array([o.range_v[0] for o in self.outputs])
        self.output_high = np.array([o.range_v[1] for o in self.outputs])
        if self.bias_window < 0:
            raise CalibrationError(f'bias.window_samples: must be >= 0, got {bias_window}')

    # -- inputs ---------------------------------------------------------------------------
    @property
    def channel_count(self) -> int:
        return len(self.inputs)

    @property
    def output_count(self) -> int:
        return len(self.outputs)

    def to_physical(self, raw) -> np.ndarray:
        """Raw volts (channel order) -> 18 SI values (legs N, base 6-DOF, payload 6-DOF)."""
        return self.A @ (np.asarray(raw, dtype=float) - self.offsets)

    def split(self, physical) -> tuple:
        """(leg_force N (6), base_accel (6), payload_accel (6)) from to_physical's result."""
        return physical[0:6], physical[6:12], physical[12:18]

    def to_raw(self, leg_force, base_accel, payload_accel) -> np.ndarray:
        """The inverse: what the channels read for these values (an emulator's sensors), V."""
        physical = np.concatenate([leg_force, base_accel, payload_accel]).astype(float)
        return self.offsets + self.B @ physical

    def saturated(self, raw) -> np.ndarray:
        """Boolean mask of channels at or beyond their saturation level."""
        return np.abs(np.asarray(raw, dtype=float)) >= self.saturation_v

    def saturated_if_any(self, raw) -> np.ndarray | None:
        """saturated(raw) where a channel is saturated, else None: one sample's check on the
        loop's path, on Python floats first (a third of the mask's cost when none is). A NaN
        is never saturated, and never hides a channel that is: it is passed over by max and
        min unless it comes first, and then the full check runs."""
        values = raw.tolist()
        floor = self._lowest_saturation_v
        if not values or (max(values) < floor and min(values) > -floor):
            return None
        mask = self.saturated(raw)
        return mask if mask.any() else None

    def with_offsets(self, offsets) -> 'Calibration':
        """A copy with these channel offsets (V), e.g. from the start-up bias window."""
        offsets = np.asarray(offsets, dtype=float)
        if offsets.shape != (self.channel_count,) or not np.all(np.isfinite(offsets)):
            raise CalibrationError(f'offsets: need {self.channel_count} finite values')
        inputs = [dataclasses.replace(c, offset_v=float(v)) for c, v in zip(self.inputs, offsets)]
        return Calibration(inputs, self.outputs, self.plates, self.bias_window, self.name)

    # -- outputs --------------------------------------------------------------------------
    def newtons_to_volts(self, force) -> np.ndarray:
        """Leg forces N (legs 1..6) -> DAQ output volts (output order), not clipped."""
        return self.output_matrix @ np.asarray(force, dtype=float)

    def volts_to_newtons(self, volts) -> np.ndarray:
        """DAQ output volts (output order) -> leg forces N: what the actuators apply."""
        return self._output_inverse @ np.asarray(volts, dtype=float)


def calibration_from_dict(data: Any, source: str = 'calibration') -> Calibration:
    """Build and validate a Calibration from the file's plain data."""
    if not isinstance(data, Mapping):
        raise CalibrationError(f'{source}: expected a mapping at the top level')
    _check_keys(data, {'version', 'name', 'inputs', 'outputs', 'plates', 'bias'}, source)
    if data.get('version', 1) != 1:
        raise CalibrationError(f'{source}: version {data.get("version")!r}; this bridge '
                               'reads calibration version 1')
    inputs = data.get('inputs')
    outputs = data.get('outputs')
    if not isinstance(inputs, list) or not inputs:
        raise CalibrationError(f'{source}: inputs must be a non-empty list of channels')
    if not isinstance(outputs, list):
        raise CalibrationError(f'{source}: outputs must be a list of channels')
    plates_data = data.get('plates') or {}
    if not isinstance(plates_data, Mapping):
        raise CalibrationError(f'{source}: plates must be a mapping base/payload')
    plates = {}
    for plate in PLATES:
        entry = plates_data.get(plate)
        if not isinstance(entry, Mapping):
            raise CalibrationError(f'{source}: plates.{plate} is missing')
        _check_keys(entry, {'frame', 'reference_point'}, f'plates.{plate}')
        plates[plate] = Plate(str(entry.get('frame', f'{plate}_plate')),
                              _vector3(entry.get('reference_point'),
                                       f'plates.{plate}.reference_point'))
    bias = data.get('bias') or {}
    if not isinstance(bias, Mapping):
        raise CalibrationError(f'{source}: bias must be a mapping')
    _check_keys(bias, {'window_samples'}, 'bias')
    window = bias.get('window_samples', 1000)
    if not isinstance(window, int) or isinstance(window, bool) or window < 0:
        raise CalibrationError(f'bias.window_samples: must be an integer >= 0, got {window!r}')
    chans = [_input(e, i) for i, e in enumerate(inputs)]
    names = [c.name for c in chans]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise CalibrationError(f'inputs: duplicate channel names {dup}')
    return Calibration(chans, [_output(e, i) for i, e in enumerate(outputs)], plates,
                       window, str(data.get('name', source)))


def load_calibration(path) -> Calibration:
    """Read a calibration YAML file; CalibrationError names the problem."""
    path = Path(path)
    data = load_yaml_file(path, CalibrationError, '{path}: cannot read ({reason})',
                          '{path}: not valid YAML ({reason})')
    return calibration_from_dict(data, str(path.name))


class BiasEstimator:
    """Mean of the raw channel values over a start-up window (actuators held at zero).

    add(raw) until done; then offsets() are the window means for the channels whose
    remove_bias is set and the file's offsets for the others (V).
    """

    def __init__(self, calibration: Calibration, window: int | None = None):
        self.calibration = calibration
        self.window = calibration.bias_window if window is None else int(window)
        self.count = 0
        self._sum = np.zeros(calibration.channel_count)

    @property
    def done(self) -> bool:
        return self.count >= self.window

    def add(self, raw) -> bool:
        """Add one sample's raw volts; True once the window is full."""
        if not self.done:
            self._sum += np.asarray(raw, dtype=float)
            self.count += 1
        return self.done

    def offsets(self) -> np.ndarray:
        cal = self.calibration
        if self.count == 0:
            return cal.offsets.copy()
        return np.where(cal.remove_bias_mask, self._sum / self.count, cal.offsets)
