"""The shipped bringup: parameter files load into the real nodes, the launch file names what
is installed, and the free-running (realtime) loop runs and accounts for its samples."""
from __future__ import annotations

import json

import ast
from pathlib import Path

import numpy as np
import yaml

from conftest import REPO_ROOT, installed_executable
from loop_probe import LoopProbe

from iso_controller import topics

CONFIG = REPO_ROOT / 'config'


def share_dir(package):
    from ament_index_python.packages import get_package_share_directory
    return Path(get_package_share_directory(package))


def test_launch_file_names_installed_executables_and_config():
    launch = share_dir('iso_plant_sim') / 'launch' / 'sim_bringup.launch.py'
    tree = ast.parse(launch.read_text())
    nodes = [{kw.arg: kw.value.value for kw in call.keywords
              if isinstance(kw.value, ast.Constant)}
             for call in ast.walk(tree) if isinstance(call, ast.Call)
             and getattr(call.func, 'id', None) == 'Node']
    assert {(n['package'], n['executable']) for n in nodes} == {
        ('iso_plant_sim', 'iso_plant_sim'), ('iso_controller', 'iso_controller_node'),
        ('iso_plant_sim', 'iso_sim_bringup')}
    for node in nodes:
        installed_executable(node['package'], node['executable'])
    for name in ('sim_lockstep.yaml', 'sim_realtime.yaml'):
        installed = share_dir('iso_plant_sim') / 'config' / name
        assert installed.read_text() == (CONFIG / name).read_text()
        sections = yaml.safe_load(installed.read_text())
        assert set(sections) == {'iso_plant_sim', 'iso_controller'}


def run_config(ros_process, rclpy_context, config, seconds, capacity, sample_rate_hz,
               frame_subscribers, summary_file):
    probe = LoopProbe(rclpy_context, capacity, sample_rate_hz=sample_rate_hz)
    try:
        controller = ros_process([installed_executable('iso_controller', 'iso_controller_node'),
                                  '--ros-args', '--params-file', str(CONFIG / config)])
        probe.wait_for_publisher(topics.ACTUATOR_COMMAND_TOPIC)
        sim = ros_process([installed_executable('iso_plant_sim', 'iso_plant_sim'),
                           '--ros-args', '--params-file', str(CONFIG / config),
                           '-p', f'duration_s:={seconds}',
                           '-p', f'wait_for_subscribers:={frame_subscribers}',
                           '-p', f'summary_file:={summary_file}'])
        probe.spin_until(lambda: sim.poll() is not None, 120.0, 'the simulator to finish')
        assert sim.returncode == 0, sim.output()
        probe.spin_for(0.5)
        assert controller.poll() is None, controller.output()
        return probe, json.loads(summary_file.read_text())
    finally:
        probe.close()


def test_lockstep_config_runs(ros_process, rclpy_context, tmp_path):
    probe, summary = run_config(ros_process, rclpy_context, 'sim_lockstep.yaml', 0.1, 1000,
                                1e4, 1, tmp_path / 'summary.json')
    assert probe.last_index == 999 and not np.isnan(probe.payload_accel).any()
    assert summary['samples'] == 1000 and summary['published'] >= 1000


def test_realtime_config_runs_against_the_clock(ros_process, rclpy_context, tmp_path):
    """1 kHz for 3 s: the stamps are the wall clock's, every sample is published, the loop
    closes (commands come back), and the simulator counts what did not come back in time."""
    probe, counts = run_config(ros_process, rclpy_context, 'sim_realtime.yaml', 3.0, 4000,
                               1e3, 2,  # this probe and the controller (input: frame)
                               tmp_path / 'summary.json')
    received = ~np.isnan(probe.payload_accel[:3000, 0])
    assert received.sum() >= 2990, received.sum()
    stamps = probe.frame_stamp_ns[:3000][received]
    assert np.all(np.diff(stamps) % 1_000_000 == 0)         # sample times, 1 ms apart
    assert counts['samples'] == 3000
    assert int(counts['published']) == 3000
    # the loop closes: answers come back, none is NaN, the plant stays finite. How many come
    # back before the next tick depends on the machine's load (bench/bench_loop.py measures
    # it); the count is reported, not required here.
    assert int(counts['bad_commands']) == 0, counts
    assert int(counts['missing']) < 2700, counts
    assert np.all(np.isfinite(probe.payload_accel[:3000][received]))
