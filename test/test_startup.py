"""Start-up as a user meets it (docs/nodes.md): every node executable answers --help without
starting anything, a missing or malformed params file is one line and exit 2, a refused
parameter is one clear line, the rig processes start with no params file at all (their
nodes' default rates agree), and a shipped config with only its rate changed starts (the
low-pass follows the rate where the file leaves it out).
"""
from __future__ import annotations

import subprocess

import pytest

from conftest import installed_executable

NODE_EXECUTABLES = [('iso_controller', 'iso_controller_node'), ('iso_plant_sim', 'iso_plant_sim'),
                    ('iso_plant_sim', 'iso_sim_bringup'), ('iso_plant_sim', 'iso_sim_rig'),
                    ('iso_daq_bridge', 'iso_daq_bridge'), ('iso_daq_bridge', 'iso_rig')]


def run(ros_env, *cmd, timeout=30):
    return subprocess.run(list(cmd), env=ros_env, capture_output=True, text=True,
                          timeout=timeout)


@pytest.mark.parametrize('package, name', NODE_EXECUTABLES)
def test_help_lists_the_parameters_and_starts_nothing(ros_env, package, name):
    done = run(ros_env, installed_executable(package, name), '--help')
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith(f'usage: {name}'), done.stdout[:200]
    assert 'iso_daq_bridge ready' not in done.stderr and '[INFO]' not in done.stderr
    words = {'iso_controller_node': 'damping_ratio (default 1.0',
             'iso_plant_sim': 'clock_mode', 'iso_sim_bringup': 'fault_force_n',
             'iso_sim_rig': 'per_sample_topics_every', 'iso_daq_bridge': 'watchdog_samples',
             'iso_rig': 'loop.busy_poll_s'}[name]
    assert words in done.stdout


@pytest.mark.parametrize('package, name', [NODE_EXECUTABLES[0], NODE_EXECUTABLES[3],
                                           NODE_EXECUTABLES[5]])
def test_a_missing_or_malformed_params_file_is_one_line_and_exit_2(ros_env, tmp_path,
                                                                   package, name):
    exe = installed_executable(package, name)
    missing = run(ros_env, exe, '--ros-args', '--params-file', str(tmp_path / 'none.yaml'))
    assert missing.returncode == 2 and 'Traceback' not in missing.stderr
    assert f"params file '{tmp_path / 'none.yaml'}' not found" in missing.stderr
    bad = tmp_path / 'bad.yaml'
    bad.write_text('iso_controller:\n  ros__parameters:\n    eta: [1, 2\n')
    malformed = run(ros_env, exe, '--ros-args', '--params-file', str(bad))
    assert malformed.returncode == 2 and 'Traceback' not in malformed.stderr
    assert 'cannot start' in malformed.stderr and str(bad) in malformed.stderr
    assert '/project/' not in malformed.stderr          # rcl's own source paths left out


def test_a_parameter_refused_at_start_is_one_clear_line(ros_env):
    done = run(ros_env, installed_executable('iso_controller', 'iso_controller_node'),
               '--ros-args', '-p', 'eta:=1.5')
    assert done.returncode == 2
    assert 'iso_controller: cannot start: eta = 1.5 refused: out of range 0.0 to 1.0' \
        in done.stderr, done.stderr
    unstable = run(ros_env, installed_executable('iso_controller', 'iso_controller_node'),
                   '--ros-args', '-p', 'damping_ratio:=0.001')
    assert unstable.returncode == 2 and 'stability gate' in unstable.stderr
    assert 'Traceback' not in done.stderr + unstable.stderr


def start_and_stop(ros_process, cmd, ready):
    proc = ros_process(cmd)
    proc.wait_for_output(ready, timeout=60)
    assert proc.poll() is None, proc.tail()
    assert proc.stop(timeout=20) == 0, proc.tail()
    return proc


def test_the_rig_processes_start_without_a_params_file(ros_process):
    rig = start_and_stop(ros_process, [installed_executable('iso_daq_bridge', 'iso_rig')],
                         'control of rig')
    assert 'at 1000 Hz' in rig.output()                 # the bridge's rate, agreed
    start_and_stop(ros_process, [installed_executable('iso_plant_sim', 'iso_sim_rig')],
                   'control of rig')


def test_the_shipped_rig_config_with_only_its_rate_changed_starts(ros_process, tmp_path):
    from pathlib import Path

    import yaml

    source = Path(__file__).resolve().parents[1] / 'config' / 'rig_in_process.yaml'
    data = yaml.safe_load(source.read_text())
    for node in ('iso_controller', 'iso_daq_bridge'):
        data[node]['ros__parameters']['sample_rate_hz'] = 1000.0
    data['iso_daq_bridge']['ros__parameters']['udp_port'] = 0
    changed = tmp_path / 'rig_1k.yaml'
    changed.write_text(yaml.safe_dump(data))
    rig = start_and_stop(ros_process, [installed_executable('iso_daq_bridge', 'iso_rig'),
                                       '--ros-args', '--params-file', str(changed)],
                         'control of rig')
    assert 'at 1000 Hz' in rig.output()
