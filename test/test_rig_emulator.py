"""iso_rig_emulator against a bridge-side stand-in in this process (plain UDP, no ROS):
its lockstep physics equals the offline core loop; realtime holds the newest command."""
import json
import socket
import time
from pathlib import Path

import numpy as np
import pytest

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
    # (A high-pass: without one, g_I / s on the leg force leaves a free integrator, z = 1,
    # which the stability gate refuses: a sensor bias would ramp the command for ever.)
    settings = ControllerSettings(mode='decentralized', sample_rate_hz=fs,
                                  highpass_hz=1.0, lowpass_hz=0.0, delay_compensation=False)
    model = mechanism_model(default_rig())
    controller = build_controller(model, settings)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(('127.0.0.1', 0))
    log = tmp_path / 'em.npz'
    proc = ros_process([installed_executable('iso_daq_bridge', 'iso_rig_emulator'),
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
    proc = ros_process([installed_executable('iso_daq_bridge', 'iso_rig_emulator'),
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
    proc = ros_process([installed_executable('iso_daq_bridge', 'iso_rig_emulator'),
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


def run_realtime(ros_process, tmp_path, answer, fs, count, *extra):
    """A realtime emulator against serve(answer); (its npz log, its stats JSON, output)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(('127.0.0.1', 0))
    log, stats = tmp_path / 'em.npz', tmp_path / 'stats.json'
    proc = ros_process([installed_executable('iso_daq_bridge', 'iso_rig_emulator'),
                        '--mode', 'realtime', '--rate-hz', str(fs), '--samples', str(count),
                        '--bridge-port', str(sock.getsockname()[1]), '--log', str(log),
                        '--stats-json', str(stats), *extra])
    serve(sock, answer, lambda f: f.sequence == count - 1)
    assert proc.popen.wait(timeout=60) == 0, proc.output()
    sock.close()
    return np.load(log), json.loads(stats.read_text()), proc.output()


def test_realtime_stats_are_consistent(ros_process, tmp_path):
    fs, count = 1000.0, 600
    sent = []

    def answer(frame):                  # every frame but every 50th, at once
        if frame.sequence % 50 == 25:
            return None
        sent.append(frame.sequence)
        return np.full(6, 0.1)

    rec, stats, output = run_realtime(ros_process, tmp_path, answer, fs, count)
    for key in ('rate_hz', 'mode', 'samples', 'answered_within_period', 'missing', 'late',
                'stale', 'overruns', 'late_sends', 'watchdog_trips', 'schedule_error_us',
                'round_trip_us', 'first_sequence', 'last_sequence', 'commands'):
        assert key in stats, key
    assert stats['mode'] == 'realtime' and stats['rate_hz'] == fs
    assert stats['samples'] == count and rec['sequence'].size == count
    assert (stats['first_sequence'], stats['last_sequence']) == (0, count - 1)
    answered, arrival = rec['answered'], rec['first_arrival_ns']
    assert stats['answered_within_period'] + stats['missing'] == count
    assert stats['answered_within_period'] == answered.sum() \
        == int(rec['stat_answered_within_period'])
    # late: answered, but after the next tick; a skipped frame is never answered
    assert stats['late'] == np.count_nonzero((arrival >= 0) & ~answered) <= stats['missing']
    assert np.all(arrival[25::50] == -1) and not answered[25::50].any()
    assert stats['round_trip_count'] == np.count_nonzero(arrival >= 0)
    assert stats['answered_within_period'] <= stats['commands'] <= len(sent)
    # every frame went out at or after its tick; an answer comes after its frame
    assert np.all(rec['send_ns'] >= 0) and np.all(np.diff(rec['send_ns']) > 0)
    got = arrival >= 0
    assert np.all(arrival[got] > rec['send_ns'][got])
    s, r = stats['schedule_error_us'], stats['round_trip_us']
    assert 0 <= s['p50'] <= s['p99'] <= s['max'] and 0 < r['p50'] <= r['p99'] <= r['max']
    assert stats['overruns'] <= stats['late_sends'] <= count
    # (the watchdog trips only if this process stalls for 20 samples; whatever happened, the
    # log and the count agree)
    np.testing.assert_array_equal(rec['watchdog'],
                                  expected_watchdog(rec['command_sequence'], 20))
    # the command held over [n, n+1) is the newest that arrived by tick n
    held = rec['command_sequence']
    assert np.all(np.diff(held) >= 0) and np.all(held < np.arange(count))
    assert np.all(held[1:][answered[:-1]] == np.flatnonzero(answered[:-1]))
    assert f'done: samples {count},' in output


def test_lockstep_stats(ros_process, tmp_path):
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(('127.0.0.1', 0))
    stats = tmp_path / 'stats.json'
    proc = ros_process([installed_executable('iso_daq_bridge', 'iso_rig_emulator'),
                        '--samples', '20', '--bridge-port', str(sock.getsockname()[1]),
                        '--stats-json', str(stats)])
    serve(sock, lambda f: np.zeros(6), lambda f: f.sequence == 19)
    assert proc.popen.wait(timeout=30) == 0
    got = json.loads(stats.read_text())
    assert got['mode'] == 'lockstep' and got['samples'] == 20
    assert got['answered_within_period'] == 20 and got['missing'] == got['late'] == 0
    assert got['schedule_error_us'] is None and got['round_trip_count'] == 20


def expected_watchdog(held, limit):
    """Per sample, whether the outputs are zeroed: `limit` ticks or more since a new command
    took hold (held[n] changes), once the first command arrived."""
    out = np.zeros(held.size, dtype=bool)
    silent, previous = 0, -1
    for n, k in enumerate(held):
        silent = 0 if k != previous else silent + 1
        previous = k
        out[n] = limit > 0 and k >= 0 and silent >= limit
    return out


@pytest.mark.parametrize('limit', [20, 0])
def test_watchdog_zeroes_outputs_without_commands_and_resumes(ros_process, tmp_path, limit):
    """The controller goes silent for frames 300..699 (as when its process dies): after
    `limit` samples without a new command the outputs are zero, and the first new command
    brings them back. 0 turns the watchdog off: the last command is held throughout."""
    fs, count, volts = 1000.0, 1000, 0.5
    rec, stats, _ = run_realtime(
        ros_process, tmp_path, lambda f: None if 300 <= f.sequence < 700 else
        np.full(6, volts), fs, count, '--watchdog-samples', str(limit))
    held, v, zeroed = rec['command_sequence'], rec['applied_v'], rec['watchdog']
    expected = expected_watchdog(held, limit)
    np.testing.assert_array_equal(zeroed, expected)
    assert np.all(v[zeroed] == 0.0)
    assert np.all(v[held < 0] == 0.0)                      # before the first command
    live = ~zeroed & (held >= 0)
    np.testing.assert_allclose(v[live], volts, rtol=1e-6)
    trips = np.count_nonzero(expected[1:] & ~expected[:-1]) + int(expected[0])
    assert stats['watchdog_trips'] == trips and stats['watchdog_zeroed_samples'] == zeroed.sum()
    # the first command after the silence brings the outputs back at once
    back = np.flatnonzero(held >= 700)[0]
    assert live[back] and held[back - 1] < 300
    before = (held == held[back - 1]) & (np.arange(count) < back)  # the silence, last held
    if limit:
        # 400 samples of silence trip it (unless the last answer before it came > 380
        # samples late); zero from `limit` samples after that answer took hold
        assert zeroed[before].any()
        first_zero = np.flatnonzero(before)[0] + limit
        assert zeroed[first_zero] and not zeroed[first_zero - 1]
    else:
        assert trips == 0 and not zeroed.any()
        np.testing.assert_allclose(v[before], volts, rtol=1e-6)
