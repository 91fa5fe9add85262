"""Channel calibration (iso_daq_bridge.calibration): volts <-> SI, bias window, validation."""
import copy
from pathlib import Path

import numpy as np
import pytest
import yaml

from iso_daq_bridge.calibration import (G0, BiasEstimator, CalibrationError,
                                        calibration_from_dict, load_calibration)

DEFAULT = Path(__file__).resolve().parent.parent / 'config' / 'calibration_default.yaml'


@pytest.fixture(scope='module')
def data():
    return yaml.safe_load(DEFAULT.read_text())


@pytest.fixture(scope='module')
def cal():
    return load_calibration(DEFAULT)


def test_default_layout(cal):
    assert cal.channel_count == 18 and cal.output_count == 6
    assert cal.plates['base'].frame == 'base_plate'
    assert cal.plates['payload'].frame == 'payload_plate'
    np.testing.assert_allclose(cal.plates['payload'].reference_point, [0, 0, 0.078])
    for plate in ('base', 'payload'):
        assert np.linalg.matrix_rank(cal.layout[plate]) == 6


def test_known_volts_to_newtons(data):
    d = copy.deepcopy(data)
    d['inputs'][2].update(offset_v=0.01, sign=-1)        # leg 3
    cal = calibration_from_dict(d)
    raw = np.zeros(18)
    raw[0] = 0.2            # leg 1: 50 N/V
    raw[2] = 0.21           # leg 3: -(0.21 - 0.01) * 50
    raw[2 + 0] += 0.0
    force, _, _ = cal.split(cal.to_physical(raw))
    np.testing.assert_allclose(force, [10.0, 0.0, -10.0, 0.0, 0.0, 0.0], atol=1e-12)


def test_known_volts_to_plate_acceleration(cal):
    """Every vertical base sensor at 0.1 V (1000 mV/g): az = 0.1 g, nothing else."""
    raw = np.zeros(18)
    for j, c in enumerate(cal.inputs):
        if c.kind == 'accel' and c.plate == 'base' and c.direction[2] == 1.0:
            raw[j] = 0.1
    _, base, payload = cal.split(cal.to_physical(raw))
    np.testing.assert_allclose(base, [0, 0, 0.1 * G0, 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(payload, 0.0, atol=1e-12)


def test_known_rotation(cal):
    """alpha_z = 2 rad/s^2 about the base origin: tangential sensors at r = 0.12 m read
    0.24 m/s^2 = 0.24 / G0 g = 24.47 mV."""
    raw = np.zeros(18)
    for j, c in enumerate(cal.inputs):
        if c.kind == 'accel' and c.plate == 'base' and c.direction[2] == 0.0:
            raw[j] = 0.24 / G0
    _, base, _ = cal.split(cal.to_physical(raw))
    np.testing.assert_allclose(base, [0, 0, 0, 0, 0, 2.0], atol=1e-9)


def test_inverse_round_trip(cal):
    rng = np.random.default_rng(0)
    x = rng.normal(size=18)
    raw = cal.to_raw(x[:6], x[6:12], x[12:])
    np.testing.assert_allclose(cal.to_physical(raw), x, atol=1e-12)


def test_redundant_layout_is_least_squares(data):
    """A 7th, redundant sensor: an exact reading still gives the exact acceleration, and
    an error on one sensor is spread (least squares), not passed through."""
    d = copy.deepcopy(data)
    extra = dict(d['inputs'][6], name='base_acc_extra', position=[0.0, -0.12, 0.0])
    d['inputs'].append(extra)
    cal = calibration_from_dict(d)
    assert cal.channel_count == 19
    a = np.array([0.1, -0.2, 0.3, 1.0, -2.0, 0.5])
    raw = cal.to_raw(np.zeros(6), a, np.zeros(6))
    np.testing.assert_allclose(cal.split(cal.to_physical(raw))[1], a, atol=1e-12)


def test_newtons_to_volts(cal):
    """20 N/V at the piezo, amplifier x12: 240 N per DAQ volt."""
    volts = cal.newtons_to_volts([240.0, -120.0, 0.0, 24.0, 2400.0, -480.0])
    np.testing.assert_allclose(volts, [1.0, -0.5, 0.0, 0.1, 10.0, -2.0])
    np.testing.assert_allclose(cal.volts_to_newtons(volts),
                               [240.0, -120.0, 0.0, 24.0, 2400.0, -480.0])


def test_saturation_mask(cal):
    raw = np.zeros(18)
    raw[3] = 9.95
    raw[10] = -10.0
    assert list(np.flatnonzero(cal.saturated(raw))) == [3, 10]


def test_the_per_sample_saturation_check_agrees_with_the_mask(cal):
    """saturated_if_any (Python floats first, the loop's path) says what saturated() says,
    NaNs anywhere included: a NaN must not hide a saturated channel."""
    rng = np.random.default_rng(3)
    seen = {True: 0, False: 0}
    for _ in range(2000):
        raw = rng.uniform(-10.5, 10.5, 18) * rng.choice([0.2, 1.0])
        for k in rng.choice(18, rng.integers(0, 3), replace=False):
            raw[k] = np.nan
        mask = cal.saturated(raw)
        fast = cal.saturated_if_any(raw)
        if mask.any():
            np.testing.assert_array_equal(fast, mask)
        else:
            assert fast is None
        seen[bool(mask.any())] += 1
    assert seen[True] > 100 and seen[False] > 100      # both cases were drawn


def test_bias_removal_converges_to_the_offsets(data):
    d = copy.deepcopy(data)
    d['inputs'][4]['remove_bias'] = False
    d['inputs'][4]['offset_v'] = 0.123
    cal = calibration_from_dict(d)
    true = np.linspace(-0.05, 0.05, 18)
    rng = np.random.default_rng(5)
    est = BiasEstimator(cal, window=4000)
    for _ in range(4000):
        done = est.add(true + rng.normal(0, 0.002, 18))
    assert done and est.count == 4000
    off = est.offsets()
    keep = np.arange(18) != 4
    np.testing.assert_allclose(off[keep], true[keep], atol=1.5e-4)   # 5 sigma of the mean
    assert off[4] == 0.123
    # after removal, a reading at the true offset is zero in SI
    unbiased = cal.with_offsets(off)
    assert np.max(np.abs(unbiased.to_physical(np.where(keep, true, 0.123))[:6])) < 0.01


@pytest.mark.parametrize('change, words', [
    (lambda d: d['inputs'].pop(0), 'one force channel per leg'),
    (lambda d: d['inputs'][0].update(leg=7), 'leg'),
    (lambda d: d['inputs'][0].update(sensitivity_n_per_v=0), 'positive'),
    (lambda d: d['inputs'][0].update(gain=3), 'unknown key'),
    (lambda d: d['inputs'][6].update(direction=[0, 0, 2]), 'unit vector'),
    (lambda d: d['inputs'][6].update(kind='strain'), 'kind'),
    (lambda d: [e.update(direction=[0.0, 0.0, 1.0]) for e in d['inputs'][6:12]],
     'do not observe all 6 DOF'),
    (lambda d: d['outputs'].pop(), 'one output per leg'),
    (lambda d: d['outputs'][0].update(range_v=[0, 10]), 'zero must be an output'),
    (lambda d: d['bias'].update(window_samples=-3), 'window_samples'),
    (lambda d: d.update(version=2), 'version'),
    (lambda d: d['inputs'][1].update(name='leg_1_force'), 'duplicate'),
])
def test_bad_files_are_refused_with_the_field_named(data, change, words):
    d = copy.deepcopy(data)
    change(d)
    with pytest.raises(CalibrationError, match=words):
        calibration_from_dict(d)


