"""iso_rig_emulator against a bridge-side stand-in in this process (plain UDP, no ROS):
its lockstep physics equals the offline core loop; realtime holds the newest command."""
import socket
import time
from pathlib import Path

import numpy as np

from iso_controller.core.excitation import AxisExcitation, BaseExcitation
from iso_controller.core.mechanism import mechanism_model
from iso_controller.core.plant import DiscretePlant
from iso_controller.core.rig import default_rig
from iso_controller.core.settings import ControllerSettings, build_controller
from iso_controller.core.simulate import simulate
from iso_daq_bridge import protocol
from iso_daq_bridge.calibration import load_calibration

from conftest import installed_executable

CAL = load_calibration(Path(__file__).resolve().parent.parent / 'config'
                       / 'calibration_default.yaml')


def serve(sock, answer, stop, timeout=30.0):
    """Answer sensor frames with answer(frame) -> volts until stop(frame) or timeout."""
    sock.settimeout(0.5)
    deadline = time.monotonic() + timeout
    frames = []
    while time.monotonic() < deadline:
        try:
            data, addr = sock.recvfrom(65535)
        except socket.timeout:
            continue
        frame = protocol.decode_sensor(data, CAL.channel_count)
        frames.append(frame)
        volts = answer(frame)
        if volts is not None:
            sock.sendto(protocol.encode_command(frame.sequence, volts, frame.session), addr)
        if stop(frame):
            break
    return frames


def test_lockstep_equals_the_offline_loop(ros_process, tmp_path):
    fs, count = 2000.0, 600
    settings = ControllerSettings(mode='decentralized', sample_rate_hz=fs,
                                  highpass_hz=0.0, lowpass_hz=0.0, delay_compensation=False)
    model = mechanism_model(default_rig())
    controller = build_controller(model, settings)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(('127.0.0.1', 0))
    log = tmp_path / 'em.npz'
    proc = ros_process([installed_executable('iso_plant_sim', 'iso_rig_emulator'),
                        '--mode', 'lockstep', '--rate-hz', str(fs), '--samples', str(count),
                        '--bridge-port', str(sock.getsockname()[1]), '--excitation', 'sine',
                        '--axis', 'z', '--amplitude', '0.5', '--frequency-hz', '40',
                        '--log', str(log)])

    def answer(frame):
        force, _, _ = CAL.split(CAL.to_physical(frame.values))
        return CAL.newtons_to_volts(controller.step(force))

    seen = set()

    def answer_once(frame):   # a resent frame must not step the controller twice
        if frame.sequence in seen:
            return None
        seen.add(frame.sequence)
        return answer(frame)

    frames = serve(sock, answer_once, lambda f: f.sequence == count - 1)
    assert proc.popen.wait(timeout=30) == 0, proc.output()
    sock.close()
    assert [f.sequence for f in frames if f.sequence in seen][:count] == list(range(count))
    assert all(f.flags & protocol.FLAG_LOCKSTEP for f in frames)
    rec = np.load(log)
    assert rec['sequence'].tolist() == list(range(count))
    base = BaseExcitation({'z': AxisExcitation('sine', 0.5, frequency_hz=40.0)}, fs)
    offline = simulate(DiscretePlant(model, fs), build_controller(model, settings),
                       base.samples(0, count), lifted=False)
    scale = np.max(np.abs(offline.sensor_force))
    assert scale > 0.1                                  # something happened
    np.testing.assert_allclose(rec['sensor_force'], offline.sensor_force, atol=1e-4 * scale)
    np.testing.assert_allclose(rec['applied_force'], offline.command,
                               atol=1e-4 * np.max(np.abs(offline.command)))
    acc = offline.payload_accel
    np.testing.assert_allclose(rec['payload_accel'], acc, atol=1e-6 * np.max(np.abs(acc)))
    np.testing.assert_allclose(rec['base_accel_input'], base.samples(0, count))
    # the raw volts decode to the logged physics
    decoded = np.array([CAL.to_physical(r) for r in rec['raw']])
    np.testing.assert_allclose(decoded[:, :6], rec['sensor_force'], atol=1e-5 * scale)


def test_lockstep_resends_an_unanswered_frame(ros_process, tmp_path):
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(('127.0.0.1', 0))
    log = tmp_path / 'em.npz'
    proc = ros_process([installed_executable('iso_plant_sim', 'iso_rig_emulator'),
                        '--samples', '5', '--resend-timeout-s', '0.05',
                        '--bridge-port', str(sock.getsockname()[1]), '--log', str(log)])
    ignored = []

    def answer(frame):
        if frame.sequence == 2 and len(ignored) < 2:       # lose the first two answers
            ignored.append(frame)
            return None
        return np.full(6, 0.5)

    frames = serve(sock, answer, lambda f: f.sequence == 4)
    assert proc.popen.wait(timeout=30) == 0
    assert [f.sequence for f in frames] == [0, 1, 2, 2, 2, 3, 4]
    rec = np.load(log)
    assert int(rec['stat_resent']) == 2
    np.testing.assert_allclose(rec['applied_v'], 0.5)
    np.testing.assert_allclose(rec['applied_force'], 120.0, rtol=1e-6)


def test_realtime_holds_the_newest_command(ros_process, tmp_path):
    fs, count = 500.0, 400
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(('127.0.0.1', 0))
    log = tmp_path / 'em.npz'
    proc = ros_process([installed_executable('iso_plant_sim', 'iso_rig_emulator'),
                        '--mode', 'realtime', '--rate-hz', str(fs), '--samples', str(count),
                        '--bridge-port', str(sock.getsockname()[1]), '--log', str(log)])
    start = time.monotonic()
    # answer with volts = sequence / 1000, skipping every 50th sample
    frames = serve(sock, lambda f: None if f.sequence % 50 == 25 else
                   np.full(6, f.sequence / 1000.0), lambda f: f.sequence == count - 1)
    elapsed = time.monotonic() - start
    assert proc.popen.wait(timeout=30) == 0
    assert not any(f.flags & protocol.FLAG_LOCKSTEP for f in frames)
    assert elapsed > 0.6 * count / fs                  # paced by its timer, not by us
    rec = np.load(log)
    answered = rec['answered']
    assert answered.sum() >= 0.8 * count and not answered[25] and not answered[75]
    assert int(rec['stat_missing']) == count - answered.sum()
    v = rec['applied_v'][:, 0]
    for n in np.flatnonzero(answered[:-1]):
        # the command answering n is held over [n+1, n+2) (zero-order hold, one sample late)
        assert abs(v[n + 1] - n / 1000.0) < 1e-6
    # a skipped sample: the previous command stays
    for n in (25, 75):
        if answered[n - 1]:
            assert abs(v[n + 1] - v[n]) < 1e-9
