"""The conftest fixtures themselves: domain id, environment, process groups, rclpy context."""
import fcntl
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import conftest

REPO_ROOT = conftest.REPO_ROOT


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie still answers kill(0): look at its state
    try:
        with open(f'/proc/{pid}/stat') as f:
            return f.read().rsplit(')', 1)[1].split()[0] != 'Z'
    except FileNotFoundError:
        return False


def test_session_domain_and_environment(ros_domain_id, ros_env):
    low, high = conftest.DOMAIN_RANGE
    if not os.environ.get('ISO_TEST_ROS_DOMAIN_ID'):
        assert low <= ros_domain_id <= high
    for env in (os.environ, ros_env):
        assert env['ROS_DOMAIN_ID'] == str(ros_domain_id)
        assert env['FASTRTPS_DEFAULT_PROFILES_FILE'] == str(conftest.LOOPBACK_PROFILE)
        assert env['RMW_IMPLEMENTATION'] == 'rmw_fastrtps_cpp'
        assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SYSTEM_DEFAULT'
        assert 'ROS_LOCALHOST_ONLY' not in env


def _locked_elsewhere(domain):
    """True if a fresh open file description cannot take the domain's lock."""
    fd = os.open(conftest.domain_lock_path(domain), os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    finally:
        os.close(fd)
    return False


def test_session_and_private_domains_are_held_against_other_sessions(ros_domain_id):
    if not os.environ.get('ISO_TEST_ROS_DOMAIN_ID'):
        assert _locked_elsewhere(ros_domain_id)
    first, second = conftest.private_domain_id(), conftest.private_domain_id()
    low, high = conftest.DOMAIN_RANGE
    assert len({ros_domain_id, first, second}) == 3
    for domain in (first, second):
        assert low <= domain <= high
        assert _locked_elsewhere(domain)


def test_rclpy_context_is_on_the_session_domain(rclpy_context, ros_domain_id):
    import rclpy

    assert rclpy_context.ok()
    assert rclpy_context.get_domain_id() == ros_domain_id
    node = rclpy.create_node('iso_test_fixture_node', context=rclpy_context)
    try:
        assert node.get_name() == 'iso_test_fixture_node'
    finally:
        node.destroy_node()


def sigint_ignored(pid: int) -> bool:
    """Whether the process ignores SIGINT (bit 2 of SigIgn in /proc/<pid>/status)."""
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('SigIgn:'):
            return bool(int(line.split()[1], 16) & (1 << (signal.SIGINT - 1)))
    raise AssertionError(f'no SigIgn line for {pid}')


def test_ros_process_runs_in_its_own_group_and_sigint_stops_it(ros_process):
    proc = ros_process(['sleep', '60'], name='sleeper')
    assert os.getpgid(proc.pid) == proc.pid != os.getpgid(0)
    # Whatever the shell that started the suite did with SIGINT (conftest resets it).
    assert not sigint_ignored(proc.pid)
    assert proc.stop(timeout=5) == -signal.SIGINT


def test_with_cpu_hogs_gives_its_command_sigint_back_when_started_ignoring_it():
    """Started in the background of a script (SIGINT ignored), tools/with_cpu_hogs.py
    still hands its command a SIGINT that stops it, and can itself be stopped."""
    report = ('import pathlib, os; print([l for l in pathlib.Path("/proc/self/status")'
              '.read_text().splitlines() if l.startswith("SigIgn")][0])')
    out = subprocess.run(
        [sys.executable, str(REPO_ROOT / 'tools' / 'with_cpu_hogs.py'), '--hogs', '0', '--',
         sys.executable, '-c', report],
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN),
        capture_output=True, text=True, timeout=60, check=True).stdout
    mask = int(next(line for line in out.splitlines() if line.startswith('SigIgn')).split()[1],
               16)
    assert not mask & (1 << (signal.SIGINT - 1)), out


def test_ros_process_kills_the_whole_group_when_sigint_is_ignored(ros_process):
    # bash and its background child both ignore SIGINT: only the SIGKILL to the
    # group after the timeout ends them, the child included.
    proc = ros_process(['bash', '-c', 'trap "" INT; sleep 60 & echo "child $!"; wait'],
                       name='stubborn')
    proc.wait_for_output('child ', timeout=10)
    child = int(proc.output().split('child ')[1].split()[0])
    assert _alive(child)
    start = time.monotonic()
    assert proc.stop(timeout=0.5) == -signal.SIGKILL
    assert time.monotonic() - start < 5
    deadline = time.monotonic() + 5
    while _alive(child) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _alive(child), 'the leader\'s child survived the group kill'


def test_installed_executable_finds_iso_controller_tools():
    path = conftest.installed_executable('iso_controller', 'iso_model')
    assert path.endswith(os.path.join('iso_controller', 'lib', 'iso_controller', 'iso_model'))
    assert os.access(path, os.X_OK)
