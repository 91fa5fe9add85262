"""iso_rerun: a closed-loop bag made by the core's offline loop is reproduced to 1e-9.

The bag: core.simulate (sample by sample, lifted=False) of the default rig with a controller
from start_controller (as the node starts it), under seeded random base excitation, written as
SensorFrame + ActuatorCommand with stamps from topics.sample_stamp_ns. The re-run reads only
the bag, the parameter file and the rig.
"""
import json
import subprocess

import numpy as np
import pytest
import yaml

from iso_controller.core.mechanism import mechanism_model
from iso_controller.core.plant import DiscretePlant
from iso_controller.core.rig import default_rig
from iso_controller.core.settings import ControllerSettings, start_controller
from iso_controller.core.simulate import simulate

from conftest import installed_executable
from iso_bags import open_bag, read_actuator_commands, read_sensor_frames, write_session

SETTINGS = dict(eta=0.4, corner_frequency_hz=6.0, damping_ratio=0.8, sample_rate_hz=5000.0,
                highpass_hz=0.5, lowpass_hz=800.0)
START_NS = 1_765_000_000 * 10**9


@pytest.fixture(scope='module')
def session(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('rerun')
    settings = ControllerSettings(**SETTINGS)
    model = mechanism_model(default_rig())
    rng = np.random.default_rng(11)
    count = 4000
    base = 0.2 * rng.standard_normal((count, 6)) * [1, 1, 1, 3, 3, 3]
    result = simulate(DiscretePlant(model, settings.sample_rate_hz),
                      start_controller(model, settings), base, lifted=False)
    bag = write_session(tmp / 'closed', settings.sample_rate_hz, result.sensor_force,
                        result.base_accel, result.payload_accel, result.command,
                        start_ns=START_NS)
    # the same session as an in-process loop records it: batches, thinned per-sample topics
    batched = write_session(tmp / 'in_process', settings.sample_rate_hz, result.sensor_force,
                            result.base_accel, result.payload_accel, result.command,
                            start_ns=START_NS, batch=64)
    params = tmp / 'params.yaml'
    params.write_text(yaml.safe_dump({'iso_controller': {'ros__parameters': dict(
        SETTINGS, input_topic='sensor_frame')}}))
    return {'bag': bag, 'batched': batched, 'params': params, 'result': result, 'tmp': tmp}


def _rerun(env, *args):
    proc = subprocess.run([installed_executable('iso_bags', 'iso_rerun'), *map(str, args)],
                          env=env, capture_output=True, text=True, timeout=120)
    assert 'Traceback' not in proc.stderr, proc.stderr
    return proc


def test_rerun_reproduces_recorded_commands(session, ros_env, tmp_path):
    assert np.max(np.abs(session['result'].command)) > 1e-3     # the loop really acts
    proc = _rerun(ros_env, session['bag'], '--params', session['params'], '--check', '1e-9',
                  '--json', '--out', tmp_path / 'new', '--storage', 'sqlite3')
    assert proc.returncode == 0, proc.stdout + proc.stderr
    report = json.loads(proc.stdout)
    diff = report['difference']
    assert diff['matched'] == 4000 and diff['only_rerun'] == diff['only_recorded'] == 0
    assert diff['relative'] < 1e-9
    assert report['settings']['corner_frequency_hz'] == 6.0
    assert 'input_topic' in proc.stderr            # the node's own parameter: reported, ignored
    with open_bag(tmp_path / 'new') as bag:
        assert bag.info.storage == 'sqlite3'
        frames = read_sensor_frames(bag)
        commands = read_actuator_commands(bag)
    np.testing.assert_array_equal(frames.leg_force, session['result'].sensor_force)
    np.testing.assert_allclose(commands.force, session['result'].command, rtol=0,
                               atol=1e-9 * np.max(np.abs(session['result'].command)))
    np.testing.assert_array_equal(commands.stamps_ns, frames.stamps_ns)


def test_rerun_of_an_in_process_session_uses_every_sample(session, ros_env, tmp_path):
    """From the batch topics (4000 samples in 63 batches), not the thinned per-sample ones
    (63 samples); --out copies the batches as they are."""
    proc = _rerun(ros_env, session['batched'], '--params', session['params'], '--check', '1e-9',
                  '--json', '--out', tmp_path / 'new')
    assert proc.returncode == 0, proc.stdout + proc.stderr
    report = json.loads(proc.stdout)
    assert report['samples'] == 4000
    diff = report['difference']
    assert diff['matched'] == 4000 and diff['only_rerun'] == diff['only_recorded'] == 0
    with open_bag(tmp_path / 'new') as bag:
        assert bag.info.topics['/sensor_frame_batch'] == 'iso_interfaces/msg/SensorFrameBatch'
        assert bag.info.counts['/sensor_frame_batch'] == 63
        frames = read_sensor_frames(bag)
        commands = read_actuator_commands(bag)
    np.testing.assert_array_equal(frames.leg_force, session['result'].sensor_force)
    np.testing.assert_array_equal(commands.sample_index, np.arange(4000))


def test_rerun_with_other_settings_differs_and_fails_the_check(session, ros_env):
    proc = _rerun(ros_env, session['bag'], '--params', session['params'], '--set', 'eta=0.3',
                  '--check', '1e-9', '--json')
    assert proc.returncode == 1
    report = json.loads(proc.stdout)
    assert report['settings']['eta'] == 0.3
    # r is the recorded passive force either way, so only the law's small part differs
    assert report['difference']['relative'] > 1e-6
    assert 'check failed' in proc.stderr


def test_rerun_appends_to_the_bag(session, ros_env, tmp_path):
    import shutil

    bag = tmp_path / 'copy'
    shutil.copytree(session['bag'], bag)
    sets = [a for k, v in SETTINGS.items() for a in ('--set', f'{k}={v}')]
    proc = _rerun(ros_env, bag, *sets, '--append', '--check', '1e-9')
    assert proc.returncode == 0, proc.stdout + proc.stderr
    with open_bag(bag) as b:
        assert b.info.counts['/rerun/actuator_command'] == 4000
        assert b.info.counts['/actuator_command'] == 4000
        new = read_actuator_commands(b, '/rerun/actuator_command')
        old = read_actuator_commands(b)
    np.testing.assert_allclose(new.force, old.force, rtol=0,
                               atol=1e-9 * np.max(np.abs(old.force)))
    # a second append of the same topic is refused with a message
    proc = _rerun(ros_env, bag, *sets, '--append')
    assert proc.returncode == 2 and 'already in the bag' in proc.stderr


def test_bad_settings_are_reported(session, ros_env):
    proc = _rerun(ros_env, session['bag'], '--set', 'corner_hz=5')
    assert proc.returncode == 2 and 'unknown controller setting' in proc.stderr
    proc = _rerun(ros_env, session['bag'], '--set', 'lowpass_hz=4000')
    assert proc.returncode == 2 and 'Nyquist' in proc.stderr
