"""The launch files name only what the installed workspace has: every executable, every
default params file, every launch argument they read; and every parameter of those files
is one the launched executable's nodes declare (their --help). `launch` is not installable
here, so the files are read as Python source, not imported; they run with the real
`ros2 launch` on a full ROS 2 install."""
from __future__ import annotations

import ast
import subprocess
from pathlib import Path

import pytest
import yaml

from conftest import installed_executable

ROOT = Path(__file__).resolve().parents[1]
LAUNCH_FILES = sorted(ROOT.glob('src/*/launch/*.launch.py'))
#: The node names each executable hosts (its params file sections).
NODES = {'iso_rig': {'iso_daq_bridge', 'iso_controller'},
         'iso_sim_rig': {'iso_plant_sim', 'iso_controller'},
         'iso_sim_bringup': {'iso_plant_sim', 'iso_controller'},
         'iso_daq_bridge': {'iso_daq_bridge'}, 'iso_controller_node': {'iso_controller'},
         'iso_plant_sim': {'iso_plant_sim'}, 'iso_monitor': {'iso_monitor'}}


def _string(node):
    return node.value if isinstance(node, ast.Constant) and isinstance(node.value, str) \
        else None


def _calls(tree, name):
    return [n for n in ast.walk(tree) if isinstance(n, ast.Call)
            and getattr(n.func, 'id', getattr(n.func, 'attr', None)) == name]


def _keyword(call, name):
    return next((_string(k.value) for k in call.keywords if k.arg == name), None)


def read_launch_file(path: Path) -> dict:
    """What a launch file names: executables (package, name), default params files
    (package, relative path), declared and read launch arguments."""
    tree = ast.parse(path.read_text())
    executables = [(_keyword(c, 'package'), _keyword(c, 'executable'))
                   for c in _calls(tree, 'Node')]
    for join in _calls(tree, 'PathJoinSubstitution'):       # a plain program by its path
        parts = join.args[0].elts
        prefix = parts[0]
        if isinstance(prefix, ast.Call) and getattr(prefix.func, 'id', '') == \
                'FindPackagePrefix':
            package = _string(prefix.args[0])
            assert [_string(p) for p in parts[1:3]] == ['lib', package], ast.dump(join)
            executables.append((package, _string(parts[3])))
    params = []
    for join in _calls(tree, 'join'):                        # os.path.join(share, ...)
        first = join.args[0]
        if isinstance(first, ast.Call) and getattr(first.func, 'id', '') == \
                'get_package_share_directory':
            params.append((_string(first.args[0]), '/'.join(_string(a) for a in join.args[1:])))
    declared = {_string(c.args[0]) for c in _calls(tree, 'DeclareLaunchArgument')}
    read = {_string(c.args[0]) for c in _calls(tree, 'LaunchConfiguration')}
    return {'executables': executables, 'params': params, 'declared': declared, 'read': read}


def help_parameters(package: str, executable: str, ros_env) -> dict:
    """{node name: set of parameter names} from the executable's --help."""
    out = subprocess.run([installed_executable(package, executable), '--help'], env=ros_env,
                         capture_output=True, text=True, timeout=60).stdout
    nodes, current = {}, None
    for line in out.splitlines():
        if line.startswith('node ') and line.endswith(':'):
            current = line[len('node '):-1]
        elif line.startswith('  ') and ' (default ' in line:
            name = current or next(iter(NODES[executable]))
            nodes.setdefault(name, set()).add(line.split()[0])
    return nodes


def flat_names(params: dict, prefix: str = '') -> set:
    names = set()
    for key, value in params.items():
        if isinstance(value, dict):
            names |= flat_names(value, f'{prefix}{key}.')
        else:
            names.add(prefix + key)
    return names


def test_every_launch_file_is_found_and_read():
    names = {p.name for p in LAUNCH_FILES}
    assert {'sim_bringup.launch.py', 'sim_in_process.launch.py', 'rig_in_process.launch.py',
            'rig_topics.launch.py', 'monitor.launch.py'} <= names, names
    for path in LAUNCH_FILES:
        found = read_launch_file(path)
        assert found['executables'] and all(all(e) for e in found['executables']), path
        assert found['params'], f'{path.name}: no default params file'


@pytest.mark.parametrize('path', LAUNCH_FILES, ids=lambda p: p.name)
def test_a_launch_file_names_only_what_is_installed(path, ros_env):
    from ament_index_python.packages import get_package_share_directory

    found = read_launch_file(path)
    assert found['read'] <= found['declared'], (path.name, found['read'] - found['declared'])
    for package, executable in found['executables']:
        assert Path(installed_executable(package, executable)).is_file(), executable
    launched = {e for _, e in found['executables'] if e in NODES}
    hosted = set().union(*(NODES[e] for e in launched))
    helps = {}
    for package, executable in found['executables']:
        if executable in NODES:
            for node, names in help_parameters(package, executable, ros_env).items():
                helps.setdefault(node, set()).update(names)
    for package, relative in found['params']:
        params_file = Path(get_package_share_directory(package)) / relative
        assert params_file.is_file(), params_file
        sections = yaml.safe_load(params_file.read_text())
        assert set(sections) <= hosted, (params_file.name, set(sections) - hosted)
        for node, body in sections.items():
            unknown = flat_names(body['ros__parameters']) - helps[node]
            assert not unknown, f'{params_file.name}: {node} has no parameter {unknown}'
