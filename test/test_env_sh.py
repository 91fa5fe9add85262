"""env.sh, sourced by a fresh bash: the variables a ROS 2 Jazzy install's setup would set."""
import os
import subprocess

import pytest

from conftest import REPO_ROOT


def sourced_env():
    if not (REPO_ROOT / '.venv' / 'bin' / 'python').exists():
        pytest.skip('no .venv: run make setup')
    # a bare environment, so nothing comes from the shell that runs the tests
    clean = {'PATH': '/usr/bin:/bin', 'HOME': os.environ.get('HOME', '/')}
    out = subprocess.run(['bash', '-c', f'source "{REPO_ROOT}/env.sh" && env -0'], env=clean,
                         check=True, capture_output=True, timeout=60).stdout
    return dict(item.split('=', 1) for item in out.decode().split('\0') if '=' in item)


def test_env_sh_names_the_distribution_like_a_ros_install():
    env = sourced_env()
    assert (env.get('ROS_DISTRO'), env.get('ROS_VERSION'), env.get('ROS_PYTHON_VERSION')) \
        == ('jazzy', '2', '3')
