"""Shared fixtures for the workspace's tests.

DDS isolation, for every test in the session (set in pytest_configure, before
any test module can initialise rclpy):
  - ROS_DOMAIN_ID: one per test session (per xdist worker) that is free on this
    machine, in DOMAIN_RANGE, or ISO_TEST_ROS_DOMAIN_ID if that is set (see
    claim_free_domain).
  - FASTRTPS_DEFAULT_PROFILES_FILE: config/fastdds_loopback.xml, so nothing a
    test starts binds or sends outside 127.0.0.1.
  - RMW_IMPLEMENTATION=rmw_fastrtps_cpp, ROS_AUTOMATIC_DISCOVERY_RANGE=
    SYSTEM_DEFAULT (see env.sh for why not LOCALHOST).

Fixtures:
  ros_domain_id   the session's domain id (int)
  ros_env         environment dict for subprocesses (os.environ + the above)
  rclpy_context   an initialised rclpy Context on the session domain, shut down
                  at teardown; create nodes with rclpy.create_node(..., context=)
  ros_process     factory: ros_process([exe, args...]) starts a process in its
                  own process group with ros_env, output to a log file; at
                  teardown the whole group gets SIGINT, then SIGKILL
Helpers:
  installed_executable(pkg, name)  path of install/<pkg>/lib/<pkg>/<name>
  inet_sockets(pid)                the (proto, address, port) a process has bound
  start_udp_bridge(ros_process, *ros_args)
                                   iso_daq_bridge (udp backend) on a port the kernel
                                   chose: (process, port)
"""
import atexit
import fcntl
import ipaddress
import os
import random
import signal
import sys
import tempfile
from pathlib import Path

import pytest

from iso_daq_bridge.bridge_node import READY_LINE as BRIDGE_READY
from iso_plant_sim.processes import NodeProcess

REPO_ROOT = Path(__file__).resolve().parent.parent
# Test helper modules (loop_probe, ...) import by name from test/helpers.
sys.path.insert(0, str(Path(__file__).resolve().parent / 'helpers'))
LOOPBACK_PROFILE = REPO_ROOT / 'config' / 'fastdds_loopback.xml'

# The nodes the tests start are stopped with SIGINT. A suite started in the background of
# a non-interactive shell (`make test &` in a script) inherits SIGINT ignored, and so would
# every node it starts: each stop would end in the SIGKILL after its timeout. A handled
# signal is reset to the default in a child at exec, an ignored one is not.
if signal.getsignal(signal.SIGINT) == signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

# Fast DDS ports: 7400 + 250 * domain + offsets (+ 2 per participant). Domains
# up to 232 fit below 65535; domains up to 101 also stay below Linux's
# ephemeral range (32768+), so a DDS port never collides with a socket that
# some other program was given at random. 0..19 are left to people and tools.
DOMAIN_RANGE = (20, 101)
# The same port rule, read backwards to see which domains have participants.
DDS_PORT_BASE, DDS_PORTS_PER_DOMAIN = 7400, 250

# Open lock files of the domains this process claimed, domain -> fd; the flock on each
# lasts as long as the fd, so until the process exits (fds are not inherited by children).
_DOMAIN_LOCKS = {}


def domain_lock_path(domain):
    return Path(tempfile.gettempdir()) / f'iso_test_ros_domain_{domain}.lock'


def _lock_domain(domain):
    """Take the domain's lock file (exclusive, not waiting); False if someone holds it."""
    path = domain_lock_path(domain)
    try:
        try:
            fd = os.open(path, os.O_RDONLY)
        except FileNotFoundError:
            fd = os.open(path, os.O_RDONLY | os.O_CREAT, 0o666)
    except OSError:
        return False          # another user's lock file we may not open: theirs
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return False
    _DOMAIN_LOCKS[domain] = fd
    return True


def domains_with_dds_ports():
    """Domains some process on this machine (this network namespace) has a Fast DDS port
    bound in: catches participants that took no lock (people, tools, older checkouts)."""
    busy = set()
    for proto in ('udp', 'udp6'):
        try:
            lines = Path(f'/proc/net/{proto}').read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            port = int(line.split()[1].rsplit(':', 1)[1], 16)
            if port >= DDS_PORT_BASE:
                busy.add((port - DDS_PORT_BASE) // DDS_PORTS_PER_DOMAIN)
    return busy


def claim_free_domain(exclude=()):
    """A domain in DOMAIN_RANGE that no other test session on this machine uses, held for
    the rest of this process.

    A domain is taken by holding an exclusive flock on its lock file under the system
    temp dir, so concurrent sessions (other checkouts, xdist workers) never share one;
    domains with a DDS port bound by anyone are skipped too. The search starts at a random
    domain so that sessions starting together do not all race for the lowest one.
    """
    low, high = DOMAIN_RANGE
    count = high - low + 1
    first = random.SystemRandom().randrange(count)
    busy = domains_with_dds_ports() | set(exclude) | set(_DOMAIN_LOCKS)
    for k in range(count):
        domain = low + (first + k) % count
        if domain not in busy and _lock_domain(domain):
            return domain
    raise pytest.UsageError(f'no free ROS domain in {low}..{high} on this machine (every '
                            'one is locked or has DDS traffic); set ISO_TEST_ROS_DOMAIN_ID')


def _session_domain_id():
    override = os.environ.get('ISO_TEST_ROS_DOMAIN_ID')
    if override:
        domain = int(override)
        if not 0 <= domain <= 232:
            raise pytest.UsageError(f'ISO_TEST_ROS_DOMAIN_ID={override}: must be 0..232')
        # Asked for by name: used even if held elsewhere, but locked when free so that
        # sessions picking a domain themselves keep off it.
        _lock_domain(domain)
        return domain
    return claim_free_domain()


ROS_DOMAIN_ID = _session_domain_id()
DDS_ENV = {
    'ROS_DOMAIN_ID': str(ROS_DOMAIN_ID),
    'RMW_IMPLEMENTATION': 'rmw_fastrtps_cpp',
    'FASTRTPS_DEFAULT_PROFILES_FILE': str(LOOPBACK_PROFILE),
    'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SYSTEM_DEFAULT',
}
DDS_ENV_UNSET = ('ROS_LOCALHOST_ONLY', 'ROS_STATIC_PEERS')


def pytest_configure(config):
    if not LOOPBACK_PROFILE.is_file():
        raise pytest.UsageError(f'missing DDS loopback profile {LOOPBACK_PROFILE}')
    os.environ.update(DDS_ENV)
    for name in DDS_ENV_UNSET:
        os.environ.pop(name, None)


def pytest_report_header(config):
    return f'ROS_DOMAIN_ID={ROS_DOMAIN_ID}, DDS profile {LOOPBACK_PROFILE.relative_to(REPO_ROOT)}'


@pytest.fixture(scope='session')
def ros_domain_id():
    return ROS_DOMAIN_ID


@pytest.fixture(scope='session')
def ros_env():
    env = dict(os.environ)
    env.update(DDS_ENV)
    for name in DDS_ENV_UNSET:
        env.pop(name, None)
    env['PYTHONUNBUFFERED'] = '1'
    return env


@pytest.fixture
def rclpy_context():
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context, domain_id=ROS_DOMAIN_ID)
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


def private_domain_id():
    """A domain of its own for a test whose processes die by SIGKILL: a killed participant
    stays in the others' discovery until its lease runs out (Fast DDS: 20 s), and later
    tests on the session domain would see its topics. A new free domain per call (not the
    session's, nor an earlier test's, whose killed participants may still be in
    discovery), held until the session ends."""
    return claim_free_domain(exclude={ROS_DOMAIN_ID})


@pytest.fixture
def private_domain():
    """(domain id, rclpy Context on it, env overrides for ros_process) for one test."""
    import rclpy
    from rclpy.context import Context

    domain = private_domain_id()
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    try:
        yield domain, context, {'ROS_DOMAIN_ID': str(domain)}
    finally:
        rclpy.try_shutdown(context=context)


def installed_executable(package, name):
    """Path of an executable installed by an ament_python package (like `ros2 run`)."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        prefix = Path(get_package_prefix(package))
    except PackageNotFoundError:
        pytest.fail(f'package {package!r} is not installed: run `make setup` and '
                    'source env.sh (AMENT_PREFIX_PATH)')
    path = prefix / 'lib' / package / name
    if not os.access(path, os.X_OK):
        pytest.fail(f'{path} is not an installed executable')
    return str(path)


class RosProcess(NodeProcess):
    """A node process (iso_plant_sim.processes) that teardown stops even if a test does
    not; its waits fail the test (AssertionError) instead of raising TimeoutError."""

    def __init__(self, cmd, name, env, log_path, cwd=None):
        super().__init__(cmd, log_path, env=env, cwd=cwd, name=name)
        _LIVE.add(self)

    def wait_for_output(self, text, timeout=15.0):
        try:
            super().wait_for_output(text, timeout)
        except TimeoutError as error:
            raise AssertionError(str(error)) from None

    def stop(self, timeout=5.0):
        code = super().stop(timeout)
        _LIVE.discard(self)
        return code


_LIVE = set()


@atexit.register
def _kill_leftovers():
    # Only if pytest itself is torn down abnormally: fixture teardown stops the rest.
    for proc in list(_LIVE):
        proc.signal_group(signal.SIGKILL)


@pytest.fixture
def ros_process(ros_env, tmp_path):
    started = []

    def start(cmd, name=None, env=None, cwd=None):
        name = name or Path(str(cmd[0])).name
        full_env = dict(ros_env)
        full_env.update(env or {})
        proc = RosProcess(cmd, name, full_env, tmp_path / f'{name}-{len(started)}.log', cwd)
        started.append(proc)
        return proc

    yield start
    for proc in reversed(started):
        proc.stop()




def start_udp_bridge(ros_process, *ros_args, name=None, env=None, timeout=15.0,
                     executable=('iso_daq_bridge', 'iso_daq_bridge')):
    """Start iso_daq_bridge (or iso_rig: executable=('iso_daq_bridge', 'iso_rig')) on the
    udp backend and wait until it is ready: (process, port).

    The bridge gets udp_port 0, binds whatever port the kernel gives it and names that port
    in its ready line. A port picked here (bind, close, pass the number on) could be taken
    by another program, or another test session on this machine, before the bridge binds
    it. ros_args: more `-p name:=value` pairs (after --ros-args).
    """
    proc = ros_process([installed_executable(*executable),
                        '--ros-args', '-p', 'udp_port:=0', *ros_args], name=name, env=env)
    proc.wait_for_output('iso_daq_bridge ready', timeout)
    found = BRIDGE_READY.search(proc.output())
    assert found, f'no udp port in the bridge\'s ready line:\n{proc.tail()}'
    return proc, int(found.group(1))


def assert_process_ends(pid: int, within_s: float, what: str) -> None:
    """Wait until process `pid` is gone; SIGKILL it and fail if it outlives `within_s`."""
    import time
    deadline = time.monotonic() + within_s
    while time.monotonic() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return
        time.sleep(0.01)
    os.kill(pid, signal.SIGKILL)
    pytest.fail(f'{what} outlived its host by {within_s:g} s')


def inet_sockets(pid):
    """(proto, local address, port) of every TCP/UDP socket that process `pid` holds.

    Read from /proc: the socket inodes in /proc/<pid>/fd, matched against
    /proc/net/{udp,udp6,tcp,tcp6} of the process's network namespace.
    """
    inodes = set()
    fd_dir = Path(f'/proc/{pid}/fd')
    for fd in fd_dir.iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith('socket:['):
            inodes.add(target[8:-1])
    found = []
    for proto in ('udp', 'udp6', 'tcp', 'tcp6'):
        table = Path(f'/proc/{pid}/net/{proto}')
        if not table.exists():
            continue
        for line in table.read_text().splitlines()[1:]:
            fields = line.split()
            if len(fields) < 10 or fields[9] not in inodes:
                continue
            addr_hex, port_hex = fields[1].split(':')
            found.append((proto, _hex_to_ip(addr_hex), int(port_hex, 16)))
    return found


def _hex_to_ip(addr_hex):
    raw = bytes.fromhex(addr_hex)
    if len(raw) == 4:
        return '.'.join(str(b) for b in raw[::-1])
    # IPv6: four 32-bit words, each in host (little-endian) order
    words = [raw[i:i + 4][::-1] for i in range(0, 16, 4)]
    return str(ipaddress.IPv6Address(b''.join(words)))
