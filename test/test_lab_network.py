"""Rig PC and workstation on a lab network, in two network namespaces of this machine.

"rigpc" and "workstation" (names unique per run, so concurrent runs do not clash) are
joined by a veth pair with private addresses (RIG_ADDRESS, WORKSTATION_ADDRESS, on the
pair only); each has its own loopback. iso_controller_node from the installed workspace
runs in rigpc; a client (test/helpers/lab_client.py) runs in workstation, as a user's
tuning session would.

  (a) both on config/fastdds_lab_network.xml, filled in for their own veth address by
      tools/dds_profile.py: the workstation receives controller/status, gets and sets
      corner_frequency_hz (a refused value is refused over the network as locally), sees
      the new value in the status, and sees actuator_command: the topic-based controller
      path must stay on loopback (docs/safety.md). Every socket of either side is on its
      veth address or 127.0.0.1, none on 0.0.0.0.
  (b) the controller on config/fastdds_loopback.xml: a client in rigpc still finds it,
      the workstation does not, although it looks for rigpc with the lab profile and does
      find a lab-profile node there on the same domain. The controller's sockets are all
      on 127.0.0.1.

Both sides use UDP-only variants of the profiles (dds_profile.render(shm=False)): two
namespaces of one machine share /dev/shm, so Fast DDS's shared-memory transport is a
path between them that bypasses the network, and the results must depend on the veth
pair and each namespace's loopback alone. (Seen in one run with shared memory left on:
the same results, and a 200 kB message stream still crossed the veth, so this is a
precaution.) Between two real machines shared memory cannot cross, so the profiles
themselves keep it.

Skips if not root or if `ip netns`/veth are unavailable. No timing is asserted: waits
are generous, the only fixed window is how long (b) keeps looking after discovery
demonstrably works. About 20 s.

The tests at the end need neither: what tools/dds_profile.py writes, and that env.sh
defaults to loopback and keeps it (with a failed `source`) when the lab settings are wrong.
"""
import json
import os
import shutil
import signal
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

from conftest import REPO_ROOT, inet_sockets, installed_executable

sys.path.insert(0, str(REPO_ROOT / 'tools'))
import dds_profile  # noqa: E402  (tools/dds_profile.py, also used by env.sh)

LAB_TEMPLATE = REPO_ROOT / 'config' / 'fastdds_lab_network.xml'
LOOPBACK_PROFILE = REPO_ROOT / 'config' / 'fastdds_loopback.xml'
CLIENT = Path(__file__).resolve().parent / 'helpers' / 'lab_client.py'
# A private /24 that exists only on the veth pair inside the two namespaces.
RIG_ADDRESS, WORKSTATION_ADDRESS, PREFIX = '10.213.0.1', '10.213.0.2', 24
LOOPBACK = '127.0.0.1'
TIMEOUT = 60.0   # s, for each wait; discovery takes about a second here when idle
WINDOW = 10.0    # s that (b) keeps looking for the controller after discovery worked


def _ip(*args):
    return subprocess.run(['ip', *args], capture_output=True, text=True, timeout=30)


def _ip_ok(*args):
    result = _ip(*args)
    assert result.returncode == 0, f'ip {" ".join(args)}: {result.stderr.strip()}'


class LabNet:
    def __init__(self, tag):
        self.rig = f'iso-rigpc-{tag}'
        self.workstation = f'iso-workstation-{tag}'
        # interface names: at most 15 characters
        self.rig_if, self.workstation_if = f'isor{tag}', f'isow{tag}'


@pytest.fixture(scope='module')
def lab_net():
    if os.geteuid() != 0:
        pytest.skip('needs root: creates network namespaces and a veth pair (ip netns)')
    if shutil.which('ip') is None:
        pytest.skip('needs `ip` from iproute2 (apt-get install iproute2)')
    net = LabNet(uuid.uuid4().hex[:8])
    created = []
    try:
        for ns in (net.rig, net.workstation):
            result = _ip('netns', 'add', ns)
            if result.returncode != 0:
                pytest.skip(f'ip netns is unavailable here: {result.stderr.strip()}')
            created.append(ns)
        # Both ends are created inside the namespaces: nothing appears in this one.
        result = _ip('link', 'add', net.rig_if, 'netns', net.rig, 'type', 'veth',
                     'peer', 'name', net.workstation_if, 'netns', net.workstation)
        if result.returncode != 0:
            pytest.skip(f'no veth pair here: {result.stderr.strip()}')
        for ns, dev, address in ((net.rig, net.rig_if, RIG_ADDRESS),
                                 (net.workstation, net.workstation_if, WORKSTATION_ADDRESS)):
            _ip_ok('-n', ns, 'link', 'set', 'lo', 'up')   # a fresh namespace's lo is down
            _ip_ok('-n', ns, 'addr', 'add', f'{address}/{PREFIX}', 'dev', dev)
            _ip_ok('-n', ns, 'link', 'set', dev, 'up')
        yield net
    finally:
        for ns in created:
            # Only this test's processes can be in its own namespaces; the ros_process
            # fixture has stopped them already, this catches a straggler.
            pids = _ip('netns', 'pids', ns).stdout.split()
            for pid in pids:
                try:
                    os.kill(int(pid), signal.SIGKILL)
                except (ProcessLookupError, ValueError):
                    pass
            _ip('netns', 'del', ns)   # also removes the veth pair


def profile(tmp_path, name, template, address=None, peers=()):
    """A UDP-only profile (see the module docstring) written for one namespace."""
    path = tmp_path / f'{name}.xml'
    path.write_text(dds_profile.render(template.read_text(), address, peers, shm=False,
                                       source=template.name))
    return {'FASTRTPS_DEFAULT_PROFILES_FILE': str(path)}


def in_ns(ns, *cmd):
    return ['ip', 'netns', 'exec', ns, *map(str, cmd)]


def run_client(ros_env, ns, dds_env, *args):
    env = dict(ros_env)
    env.update(dds_env)
    cmd = in_ns(ns, sys.executable, CLIENT, '--timeout', TIMEOUT, *args)
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True,
                          timeout=6 * TIMEOUT + WINDOW)
    lines = [line for line in proc.stdout.splitlines() if line.startswith('RESULT ')]
    assert proc.returncode == 0 and lines, (
        f'client in {ns} failed (exit {proc.returncode}):\n{proc.stdout}\n{proc.stderr[-3000:]}')
    return json.loads(lines[-1][len('RESULT '):])


def start_controller(ros_process, net, dds_env):
    exe = installed_executable('iso_controller', 'iso_controller_node')
    controller = ros_process(in_ns(net.rig, exe), name='rigpc_controller', env=dds_env)
    controller.wait_for_output('control of rig', timeout=TIMEOUT)
    return controller


def addresses(pid):
    return {address for _, address, _ in inet_sockets(pid)}


def test_workstation_tunes_the_rig_over_the_lab_profile(lab_net, ros_process, ros_env,
                                                          tmp_path):
    rig_dds = profile(tmp_path, 'rigpc_lab', LAB_TEMPLATE, RIG_ADDRESS, [WORKSTATION_ADDRESS])
    ws_dds = profile(tmp_path, 'workstation_lab', LAB_TEMPLATE, WORKSTATION_ADDRESS,
                     [RIG_ADDRESS])
    controller = start_controller(ros_process, lab_net, rig_dds)

    result = run_client(ros_env, lab_net.workstation, ws_dds, '--mode', 'present',
                        '--set-corner', 7.0, '--wait-topic', '/actuator_command')
    log = controller.output()
    assert result['status_seen'], f'no controller/status on the workstation: {result}\n{log}'
    assert result['first_corner'] == 5.0
    assert result['services_ready'], f'parameter services not found: {result}'
    assert result['got'] == 5.0
    assert result['set_ok'], result
    # validated as a local change: refused with a reason, the old value kept
    assert result['refused_ok'] is False and result['refused_reason'], result
    assert result['after'] == 7.0
    assert result['status_after'], 'the new corner never showed in controller/status'
    assert '/iso_controller' in result['nodes']
    # the topic-based controller publishes its commands on DDS: visible from the network
    assert '/actuator_command' in result['topics'], result['topics']
    assert controller.poll() is None, log

    rig_addresses = addresses(controller.pid)
    assert RIG_ADDRESS in rig_addresses
    assert rig_addresses <= {RIG_ADDRESS, LOOPBACK}, rig_addresses
    assert set(result['sockets']) <= {WORKSTATION_ADDRESS, LOOPBACK}, result['sockets']


def test_a_rig_on_the_loopback_profile_is_invisible_from_the_lab_network(
        lab_net, ros_process, ros_env, tmp_path):
    rig_loopback = profile(tmp_path, 'rigpc_loopback', LOOPBACK_PROFILE)
    rig_lab = profile(tmp_path, 'rigpc_lab', LAB_TEMPLATE, RIG_ADDRESS, [WORKSTATION_ADDRESS])
    ws_dds = profile(tmp_path, 'workstation_lab', LAB_TEMPLATE, WORKSTATION_ADDRESS,
                     [RIG_ADDRESS])
    controller = start_controller(ros_process, lab_net, rig_loopback)
    # A lab-profile node in rigpc on the same domain: the workstation finding it shows
    # that discovery across the pair works while it looks for the controller.
    beacon = ros_process(in_ns(lab_net.rig, sys.executable, CLIENT, '--mode', 'beacon'),
                         name='rigpc_beacon', env=rig_lab)
    beacon.wait_for_output('READY', timeout=TIMEOUT)

    local = run_client(ros_env, lab_net.rig, rig_loopback, '--mode', 'present')
    assert local['status_seen'] and local['got'] == 5.0, \
        f'the controller is not even reachable inside rigpc: {local}\n{controller.output()}'

    remote = run_client(ros_env, lab_net.workstation, ws_dds, '--mode', 'absent',
                        '--window', WINDOW)
    assert remote['beacon_seen'], f'discovery across the veth pair failed: {remote}'
    assert '/iso_controller' not in remote['nodes'], remote
    assert remote['status_count'] == 0, remote
    assert not remote['services_ready'], remote
    assert '/actuator_command' not in remote['topics'], remote['topics']
    assert controller.poll() is None, controller.output()
    assert addresses(controller.pid) == {LOOPBACK}


# -- the profile generator and env.sh's choice (no namespaces, no root) -------------------

def _parsed(text):
    import xml.etree.ElementTree as ET
    root = ET.fromstring(text)
    ns = {'d': dds_profile.NS}

    def addresses_at(path):
        return [e.text for e in root.findall(path + '//d:address', ns)]
    rtps = 'd:profiles/d:participant/d:rtps'
    return {
        'whitelist': addresses_at('d:profiles/d:transport_descriptors/d:transport_descriptor'
                                  '/d:interfaceWhiteList'),
        'peers': addresses_at(f'{rtps}/d:builtin/d:initialPeersList'),
        'metatraffic': addresses_at(f'{rtps}/d:builtin/d:metatrafficUnicastLocatorList'),
        'default': addresses_at(f'{rtps}/d:defaultUnicastLocatorList'),
        'transports': [e.text for e in root.findall(f'{rtps}/d:userTransports/d:transport_id',
                                                    ns)],
        'multicast': root.findall('.//d:metatrafficMulticastLocatorList', ns)
        + root.findall('.//d:defaultMulticastLocatorList', ns),
        'builtin': root.findtext(f'{rtps}/d:useBuiltinTransports', namespaces=ns),
    }


def test_the_lab_profile_names_one_address_and_its_peers():
    text = dds_profile.render(LAB_TEMPLATE.read_text(), '10.213.0.1',
                              dds_profile.split_peers(['10.213.0.2, 10.213.0.3']))
    got = _parsed(text)
    assert got['whitelist'] == ['10.213.0.1', LOOPBACK]
    assert got['peers'] == [LOOPBACK, '10.213.0.2', '10.213.0.3']
    assert got['metatraffic'] == got['default'] == ['10.213.0.1']
    assert got['transports'] == ['iso_shm', 'iso_udpv4_lab']
    assert got['builtin'] == 'false' and not got['multicast']
    udp_only = _parsed(dds_profile.render(LAB_TEMPLATE.read_text(), '10.213.0.1', [],
                                          shm=False))
    assert udp_only['transports'] == ['iso_udpv4_lab'] and udp_only['peers'] == [LOOPBACK]


@pytest.mark.parametrize('address', ['0.0.0.0', '127.0.0.1', '239.255.0.1',
                                     '255.255.255.255', 'eth0', ''])
def test_the_generator_refuses_an_address_that_would_defeat_the_whitelist(address):
    with pytest.raises(dds_profile.ProfileError):
        dds_profile.render(LAB_TEMPLATE.read_text(), address, ['10.213.0.2'])


def _source_env(**variables):
    env = {k: v for k, v in os.environ.items() if not k.startswith('ISO_DDS_')}
    env.update(variables)
    script = f'source "{REPO_ROOT / "env.sh"}"; echo "rc=$? $FASTRTPS_DEFAULT_PROFILES_FILE"'
    proc = subprocess.run(['bash', '-c', script], env=env, capture_output=True, text=True,
                          timeout=60)
    rc, path = proc.stdout.strip().splitlines()[-1].split(' ', 1)
    return rc, Path(path), proc.stderr


def test_env_sh_defaults_to_loopback_and_fails_closed():
    assert _source_env()[:2] == ('rc=0', LOOPBACK_PROFILE)
    # lab without an address, or an address that is not one: loopback, and a failed source
    for variables in ({'ISO_DDS_PROFILE': 'lab'},
                      {'ISO_DDS_PROFILE': 'lab', 'ISO_DDS_ADDRESS': '0.0.0.0'},
                      {'ISO_DDS_PROFILE': 'no-such-profile.xml'}):
        rc, path, err = _source_env(**variables)
        assert (rc, path) == ('rc=1', LOOPBACK_PROFILE), (variables, err)
        assert 'DDS stays on loopback' in err


def test_env_sh_generates_the_lab_profile_from_its_variables():
    rc, path, err = _source_env(ISO_DDS_PROFILE='lab', ISO_DDS_ADDRESS='10.213.0.1',
                                ISO_DDS_PEERS='10.213.0.2 10.213.0.3')
    assert rc == 'rc=0', err
    assert path.parent == REPO_ROOT / 'log' / 'dds'
    got = _parsed(path.read_text())
    assert got['whitelist'] == ['10.213.0.1', LOOPBACK]
    assert got['peers'] == [LOOPBACK, '10.213.0.2', '10.213.0.3']
