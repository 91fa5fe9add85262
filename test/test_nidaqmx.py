"""The nidaqmx backend without hardware: channel plan, scaling, and the no-driver failure."""
from pathlib import Path

import pytest
import yaml

from iso_daq_bridge.backends import BackendError
from iso_daq_bridge.backends.ni_daqmx import NiChannelPlan, NiDaqmxBackend, parse_channel
from iso_daq_bridge.calibration import calibration_from_dict, load_calibration

from conftest import installed_executable

DEFAULT = Path(__file__).resolve().parent.parent / 'config' / 'calibration_default.yaml'


def test_default_plan_two_boards():
    plan = NiChannelPlan.from_calibration(load_calibration(DEFAULT))
    assert plan.ai_device == 'Dev1'
    assert [a[0] for a in plan.ai] == [f'Dev1/ai{i}' for i in range(18)]
    assert all(a[1:] == (-10.0, 10.0) for a in plan.ai)
    assert list(plan.ao) == ['Dev1', 'Dev2']
    assert [c[1] for c in plan.ao['Dev1']] == ['Dev1/ao0', 'Dev1/ao1', 'Dev1/ao2', 'Dev1/ao3']
    assert [c[1] for c in plan.ao['Dev2']] == ['Dev2/ao0', 'Dev2/ao1']
    split = plan.split_outputs([1, 2, 3, 4, 5, 6])
    assert split == {'Dev1': [1.0, 2.0, 3.0, 4.0], 'Dev2': [5.0, 6.0]}


def test_scaling_newtons_to_board_volts():
    cal = load_calibration(DEFAULT)
    plan = NiChannelPlan.from_calibration(cal)
    split = plan.split_outputs(cal.newtons_to_volts([240, 480, -240, 0, 120, -2400]))
    assert split == {'Dev1': [1.0, 2.0, -1.0, 0.0], 'Dev2': [0.5, -10.0]}


def _data():
    return yaml.safe_load(DEFAULT.read_text())


def test_six_outputs_on_one_6229_refused():
    d = _data()
    for i, o in enumerate(d['outputs']):
        o['daq_channel'] = f'Dev1/ao{i}'
    with pytest.raises(BackendError, match='only 4 analog outputs'):
        NiChannelPlan.from_calibration(calibration_from_dict(d))
    # a device with 8 outputs takes them
    plan = NiChannelPlan.from_calibration(calibration_from_dict(d), ao_channels_per_device=8)
    assert len(plan.ao['Dev1']) == 6


@pytest.mark.parametrize('edit, words', [
    (lambda d: d['inputs'][0].update(daq_channel=''), 'not a physical ai channel'),
    (lambda d: d['inputs'][0].update(daq_channel='Dev1/ao0'), 'not a physical ai channel'),
    (lambda d: d['inputs'][1].update(daq_channel='Dev1/ai0'), 'used twice'),
    (lambda d: d['inputs'][1].update(daq_channel='Dev3/ai0'), 'one device'),
    (lambda d: d['outputs'][1].update(daq_channel='Dev1/ao0'), 'used twice'),
])
def test_bad_channel_maps(edit, words):
    d = _data()
    edit(d)
    with pytest.raises(BackendError, match=words):
        NiChannelPlan.from_calibration(calibration_from_dict(d))


def test_parse_channel():
    assert parse_channel('/Dev2/ao1', 'ao', 'x') == ('Dev2', 1)
    with pytest.raises(BackendError):
        parse_channel('Dev2/ao', 'ao', 'x')


def test_open_without_driver_is_a_clear_error():
    """The real nidaqmx package, no NI-DAQmx driver on this machine."""
    pytest.importorskip('nidaqmx')
    backend = NiDaqmxBackend(load_calibration(DEFAULT), 1000.0)
    with pytest.raises(BackendError, match='NI-DAQmx driver is not installed'):
        backend.open()


def test_bridge_with_nidaqmx_backend_fails_at_start_with_a_message(ros_process):
    proc = ros_process([installed_executable('iso_daq_bridge', 'iso_daq_bridge'),
                        '--ros-args', '-p', 'backend:=nidaqmx'])
    assert proc.popen.wait(timeout=30) == 2
    out = proc.output()
    assert 'iso_daq_bridge: cannot start: nidaqmx: the NI-DAQmx driver is not installed' in out
    assert 'backend:=udp' in out
    assert 'Traceback' not in out


def test_bridge_with_unknown_backend_or_bad_calibration(ros_process, tmp_path):
    exe = installed_executable('iso_daq_bridge', 'iso_daq_bridge')
    proc = ros_process([exe, '--ros-args', '-p', 'backend:=comedi'])
    assert proc.popen.wait(timeout=30) == 2
    assert "backend: must be one of ['udp', 'nidaqmx']" in proc.output()
    bad = tmp_path / 'cal.yaml'
    d = _data()
    d['inputs'].pop(0)
    bad.write_text(yaml.safe_dump(d))
    proc = ros_process([exe, '--ros-args', '-p', f'calibration_file:={bad}'])
    assert proc.popen.wait(timeout=30) == 2
    out = proc.output()
    assert 'one force channel per leg' in out and 'Traceback' not in out
