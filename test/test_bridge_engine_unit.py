"""The bridge's logic called directly, without DDS or sockets, the way ros2_controllers'
tests call update(): BridgeEngine (bias window, sensor / command / tick outputs and their
counters, session restart, stale and unmatched commands), StreamMonitor and Watchdog.

The process tests (test_bridge*.py) show the same behaviour end to end; these pin down each
rule on its own, with exact counts. Where today's behaviour differs from
docs/udp_protocol.md, the test states the documented behaviour.
"""
import math

import numpy as np
import pytest

from iso_controller.topics import sample_stamp_ns
from iso_daq_bridge import protocol
from iso_daq_bridge.bridge_core import BridgeConfig, BridgeEngine
from iso_daq_bridge.calibration import load_calibration
from iso_daq_bridge.safety import StreamMonitor, Watchdog

from conftest import REPO_ROOT

CALIBRATION = load_calibration(REPO_ROOT / 'config' / 'calibration_default.yaml')
CHANNELS = CALIBRATION.channel_count                  # 18 inputs, 6 outputs
V_PER_N = 1.0 / (20.0 * 12.0)                         # actuator 20 N/V, amplifier x12
PERIOD_NS = 1_000_000                                 # the frames' clock: 1 kHz


def engine(**config):
    config.setdefault('bias_window', 0)
    config.setdefault('command_timeout_s', 0.0)
    return BridgeEngine(CALIBRATION, BridgeConfig(**config))


def frame(seq, raw=None, session=1, lockstep=False, timestamp_ns=None):
    raw = np.zeros(CHANNELS) if raw is None else np.asarray(raw, dtype=float)
    return protocol.SensorFrame(seq, seq * PERIOD_NS if timestamp_ns is None else timestamp_ns,
                                raw, session, protocol.FLAG_LOCKSTEP if lockstep else 0)


def feed(eng, seq, raw=None, session=1, lockstep=False, now_s=0.0):
    f = frame(seq, raw, session, lockstep)
    return eng.on_sensor(f, f.timestamp_ns + 50_000, now_s)


def stamp(seq):
    return seq * PERIOD_NS                            # stamp_source 'target', no offset


def forces(value=24.0):
    return [value] * 6


# -- BridgeEngine: bias window ------------------------------------------------------------

def test_bias_window_answers_zeros_publishes_nothing_then_removes_the_means():
    eng = engine(bias_window=4)
    assert eng.state == 'waiting'
    raw = np.zeros(CHANNELS)
    raw[0] = 0.2                                      # leg 1 sensor: 0.2 V = 10 N of bias
    raw[12] = 0.05                                    # a payload accelerometer
    for seq in range(4):
        sample, outputs = feed(eng, seq, raw)
        assert sample is None
        assert len(outputs) == 1
        out = outputs[0]
        assert (out.answered_sequence, out.session, out.flags) == (seq, 1, protocol.FLAG_BIAS)
        np.testing.assert_array_equal(out.volts, np.zeros(6))
        assert eng.state == ('bias' if seq < 3 else 'running')
    np.testing.assert_allclose(eng.calibration.offsets, raw)
    sample, outputs = feed(eng, 4, raw)
    assert outputs == []
    np.testing.assert_allclose(sample.leg_force, np.zeros(6), atol=1e-12)
    np.testing.assert_allclose(sample.payload_accel, np.zeros(6), atol=1e-12)
    s = eng.status()
    assert (s['frames_accepted'], s['samples_published'], s['commands_sent']) == (5, 1, 4)
    assert s['bias_done'] and s['bias_samples'] == 4
    assert s['channel_offsets_v'] == pytest.approx(raw.tolist())


def test_a_command_during_the_bias_window_matches_no_sample():
    eng = engine(bias_window=2)
    feed(eng, 0)
    assert eng.on_command(stamp(0), forces(), False, 0.0) == []
    assert eng.counters['commands_unmatched'] == 1


# -- BridgeEngine: sensor path ------------------------------------------------------------

def test_sensor_frame_becomes_a_calibrated_stamped_sample():
    eng = engine(stamp_offset_ns=7)
    raw = np.zeros(CHANNELS)
    raw[0], raw[5] = 0.2, -0.1                        # 50 N/V
    sample, outputs = feed(eng, 3, raw)
    assert outputs == []
    assert (sample.sequence, sample.stamp_ns) == (3, stamp(3) + 7)
    np.testing.assert_allclose(sample.leg_force, [10.0, 0, 0, 0, 0, -5.0])
    np.testing.assert_array_equal(sample.applied_force, np.zeros(6))
    assert not sample.saturated
    assert eng.state == 'running' and eng.status()['last_sequence'] == 3


def test_sequence_stamps_follow_the_sample_rate_not_the_target_clock():
    eng = engine(stamp_source='sequence', sample_rate_hz=2000.0, stamp_offset_ns=100)
    f = frame(5, timestamp_ns=123)
    sample, _ = eng.on_sensor(f, 0, 0.0)
    assert sample.stamp_ns == sample_stamp_ns(5, 2000.0, 100) == 2_500_100


def test_saturated_channels_are_counted_by_name():
    eng = engine()
    raw = np.zeros(CHANNELS)
    raw[2] = 9.95                                     # saturation at 0.99 x 10 V
    sample, _ = feed(eng, 0, raw)
    assert sample.saturated
    s = eng.status()
    assert s['saturated_samples'] == 1 and s['saturated_channels'] == ['leg_3_force']


def test_wrong_channel_count_is_rejected_once_and_counted_as_received_once():
    eng = engine()
    bad = protocol.SensorFrame(0, 0, np.zeros(CHANNELS - 1), 1, 0)
    assert eng.on_sensor(bad, 0, 0.0) == (None, [])
    s = eng.status()
    assert (s['frames_received'], s['rejected'], s['rejected_wrong_channel_count']) == (1, 1, 1)
    assert s['frames_accepted'] == 0 and eng.state == 'waiting'


def test_reject_counts_by_reason():
    eng = engine()
    eng.reject('truncated')
    eng.reject('non_finite')
    eng.reject('non_finite')
    s = eng.status()
    assert (s['frames_received'], s['rejected'], s['rejected_truncated'],
            s['rejected_non_finite'], s['rejected_bad_magic']) == (3, 3, 1, 2, 0)


# -- BridgeEngine: command path -----------------------------------------------------------

def test_command_for_the_newest_sample_is_converted_clipped_and_applied():
    eng = engine()
    feed(eng, 0)
    (out,) = eng.on_command(stamp(0), forces(24.0), False, 0.0)
    assert (out.answered_sequence, out.session, out.flags) == (0, 1, 0)
    np.testing.assert_allclose(out.volts, np.full(6, 24.0 * V_PER_N))
    # A free-running target applies the newest command it has at its tick: the answer to
    # sample 0 is held over [1, 2), so sample 1 still reports zero and sample 2 reports it.
    sample, _ = feed(eng, 1)
    np.testing.assert_allclose(sample.applied_force, forces(0.0))
    sample, _ = feed(eng, 2)
    np.testing.assert_allclose(sample.applied_force, forces(24.0))
    # beyond the +-10 V output range: clipped and counted
    (out,) = eng.on_command(stamp(2), forces(5000.0), False, 0.0)
    np.testing.assert_allclose(out.volts, np.full(6, 10.0))
    assert out.flags == 0
    s = eng.status()
    assert (s['commands_received'], s['commands_applied'], s['commands_sent'],
            s['outputs_clipped']) == (2, 2, 2, 1)
    assert s['last_output_v'] == pytest.approx([10.0] * 6)


def test_unmatched_and_refused_commands_do_not_reach_the_outputs():
    eng = engine()
    feed(eng, 0)
    assert eng.on_command(stamp(0) + 1, forces(), False, 0.0) == []     # no such sample
    assert eng.on_command(stamp(0), [1.0, math.nan, 0, 0, 0, 0], False, 0.0) == []
    assert eng.last_refusal == 'non-finite force in legs [2]'
    assert eng.on_command(stamp(0), [1.0] * 5, False, 0.0) == []
    s = eng.status()
    assert (s['commands_unmatched'], s['commands_refused'], s['commands_applied']) == (1, 2, 0)
    assert s['last_refusal'] == '5 forces, expected 6'
    np.testing.assert_array_equal(eng.limiter.last, np.zeros(6))


def test_a_second_command_for_an_answered_sample_is_stale():
    eng = engine()
    feed(eng, 0)
    assert len(eng.on_command(stamp(0), forces(24.0), False, 0.0)) == 1
    assert eng.on_command(stamp(0), forces(48.0), False, 0.0) == []
    feed(eng, 1)
    feed(eng, 2)
    assert len(eng.on_command(stamp(2), forces(24.0), False, 0.0)) == 1
    assert eng.on_command(stamp(1), forces(48.0), False, 0.0) == []     # older than applied
    s = eng.status()
    assert (s['commands_applied'], s['commands_stale']) == (2, 2)
    np.testing.assert_allclose(eng.limiter.last, np.full(6, 24.0 * V_PER_N))


def test_a_command_for_an_older_sample_is_late_but_still_applied():
    eng = engine()
    feed(eng, 0)
    feed(eng, 1)
    (out,) = eng.on_command(stamp(0), forces(), False, 0.0)
    assert out.answered_sequence == 0
    s = eng.status()
    assert (s['commands_late'], s['commands_applied'], s['commands_stale']) == (1, 1, 0)
    # and the one for the newest sample after it is applied as usual
    assert len(eng.on_command(stamp(1), forces(), False, 0.0)) == 1
    assert eng.status()['commands_late'] == 1


# -- BridgeEngine: duplicates and the answer cache ----------------------------------------

def test_a_duplicate_of_an_answered_frame_gets_the_same_answer_again():
    eng = engine()
    feed(eng, 0)
    (answer,) = eng.on_command(stamp(0), forces(), False, 0.0)
    sample, outputs = feed(eng, 0)
    assert sample is None and outputs == [answer]
    s = eng.status()
    assert (s['commands_resent'], s['duplicate_frames'], s['commands_sent']) == (1, 1, 1)


def test_an_unanswered_lockstep_frame_resent_is_published_again():
    eng = engine()
    first, _ = feed(eng, 0, lockstep=True)
    again, outputs = feed(eng, 0, lockstep=True)
    assert again is first and outputs == []
    s = eng.status()
    assert (s['samples_republished'], s['samples_published'], s['duplicate_frames']) == (1, 1, 1)


def test_an_unanswered_real_time_duplicate_is_dropped():
    eng = engine()
    feed(eng, 0)
    assert feed(eng, 0) == (None, [])
    s = eng.status()
    assert (s['samples_republished'], s['duplicate_frames'], s['samples_published']) == (0, 1, 1)


def test_out_of_order_frame_without_an_answer_is_dropped():
    eng = engine()
    feed(eng, 0)
    feed(eng, 1)
    assert feed(eng, 0) == (None, [])
    assert eng.status()['out_of_order_frames'] == 1


def test_out_of_order_frame_is_dropped_even_if_it_was_answered():
    eng = engine()
    feed(eng, 0)
    eng.on_command(stamp(0), forces(24.0), False, 0.0)
    feed(eng, 1)
    eng.on_command(stamp(1), forces(48.0), False, 0.0)
    assert feed(eng, 0) == (None, [])


# -- BridgeEngine: the lockstep hold timeout ----------------------------------------------

def test_an_unanswered_lockstep_frame_is_answered_with_hold_after_the_timeout():
    eng = engine(command_timeout_s=0.05)
    feed(eng, 0, lockstep=True, now_s=10.0)
    eng.on_command(stamp(0), forces(24.0), False, 10.001)
    feed(eng, 1, lockstep=True, now_s=10.002)
    assert eng.on_tick(10.03) == []                   # not yet
    (hold,) = eng.on_tick(10.06)
    assert (hold.answered_sequence, hold.flags) == (1, protocol.FLAG_HOLD)
    np.testing.assert_allclose(hold.volts, np.full(6, 24.0 * V_PER_N))   # previous output
    assert eng.on_tick(10.2) == []                    # answered once
    assert eng.status()['commands_missed'] == 1
    # One answer per sample: the controller's own answer, late, is not sent after the
    # HOLD (the target has moved on with it); it is counted stale
    assert eng.on_command(stamp(1), forces(48.0), False, 10.3) == []
    assert eng.status()['commands_stale'] == 1


def test_no_hold_when_the_command_comes_in_time_or_the_timeout_is_off():
    eng = engine(command_timeout_s=0.05)
    feed(eng, 0, lockstep=True, now_s=0.0)
    eng.on_command(stamp(0), forces(), False, 0.01)
    assert eng.on_tick(1.0) == []
    off = engine(command_timeout_s=0.0)
    feed(off, 0, lockstep=True, now_s=0.0)
    assert off.on_tick(100.0) == []
    assert eng.status()['commands_missed'] == off.status()['commands_missed'] == 0


def test_a_real_time_frame_is_not_answered_with_hold():
    eng = engine(command_timeout_s=0.05)
    feed(eng, 0, lockstep=False, now_s=0.0)
    assert eng.on_tick(1.0) == []


# -- BridgeEngine: the watchdog -----------------------------------------------------------

def test_engine_watchdog_zeroes_the_outputs_after_n_samples_and_a_command_resumes():
    eng = engine(watchdog_samples=3)
    for seq in range(10):                             # not armed before the first command
        assert feed(eng, seq)[1] == []
    assert eng.state == 'running'
    eng.on_command(stamp(9), forces(24.0), False, 0.0)
    assert all(feed(eng, n)[1] == [] for n in (10, 11, 12))   # 3 samples on command 9
    sample, (zero,) = feed(eng, 13)                   # the 4th: more than 3 since sample 9
    assert sample is not None                         # still published
    assert (zero.answered_sequence, zero.flags) == (
        13, protocol.FLAG_WATCHDOG | protocol.FLAG_SAFE)
    np.testing.assert_array_equal(zero.volts, np.zeros(6))
    assert eng.state == 'watchdog'
    assert len(feed(eng, 14)[1]) == 1                 # every sample, while it lasts
    s = eng.status()
    assert (s['watchdog_active'], s['watchdog_trips']) == (True, 1)
    assert eng.counters['watchdog_zero_outputs'] == 2
    # the controller answers sample 14, which already has its (zero) answer: not sent (one
    # answer per sample) but the watchdog re-arms, so sample 15 is commanded again
    assert eng.on_command(stamp(14), forces(24.0), False, 0.0) == []
    assert eng.state == 'running'
    assert feed(eng, 15)[1] == []
    (out,) = eng.on_command(stamp(15), forces(24.0), False, 0.0)
    assert out.flags == 0
    np.testing.assert_allclose(out.volts, np.full(6, 24.0 * V_PER_N))


def test_a_loop_back_from_a_stall_longer_than_the_watchdog_commands_its_newest_frame():
    """The in-process loop drains a backlog of frames at one wake-up and answers the newest
    (answer_follows for all of them): the watchdog trips on the frames beyond its bound but
    answers none, the loop's command for the newest goes out and re-arms it. (Without it
    every frame of a backlog longer than the watchdog had its zero answer, the loop's own
    was refused as a second one, and the loop never commanded again while behind; the
    older frames' zeros, a datagram each, were superseded microseconds later.)"""
    eng = engine(watchdog_samples=3)
    for seq in range(5):
        feed(eng, seq)
    eng.answer(1, 4, forces(24.0), False)
    trips = eng.watchdog.trips
    backlog = [eng.on_sensor(frame(seq), seq * PERIOD_NS, 0.0, answer_follows=True)
               for seq in range(5, 20)]
    assert [outputs for _, outputs in backlog] == [[]] * 15
    assert eng.watchdog.trips == trips + 1 and eng.state == 'watchdog'   # it did trip
    (out,) = eng.answer(1, 19, forces(24.0), False)
    assert out.flags == 0 and out.answered_sequence == 19
    np.testing.assert_allclose(out.volts, np.full(6, 24.0 * V_PER_N))
    assert eng.state == 'running'
    # without answer_follows (the topic path) the same backlog is answered zero beyond 3
    eng = engine(watchdog_samples=3)
    for seq in range(5):
        feed(eng, seq)
    eng.answer(1, 4, forces(24.0), False)
    zeroed = [out.answered_sequence for seq in range(5, 20)
              for out in eng.on_sensor(frame(seq), seq * PERIOD_NS, 0.0)[1]]
    assert zeroed == list(range(8, 20))


# -- BridgeEngine: target restart ---------------------------------------------------------

def test_session_restart_forgets_the_old_session():
    eng = engine()
    for seq in range(5):
        feed(eng, seq, session=1)
    eng.on_command(stamp(4), forces(), False, 0.0)
    sample, outputs = feed(eng, 0, session=2)         # the target restarted: 0 again
    assert sample is not None and sample.sequence == 0 and outputs == []
    # a command for the old session's sample 3 (not seen yet in session 2): unmatched
    assert eng.on_command(stamp(3), forces(), False, 0.0) == []
    # the new session's sample 0 is lower than the applied 4, but not stale
    (out,) = eng.on_command(stamp(0), forces(), False, 0.0)
    assert (out.session, out.answered_sequence) == (2, 0)
    # a duplicate of the new session's sample 0 gets the new session's answer
    assert feed(eng, 0, session=2)[1] == [out]
    s = eng.status()
    assert (s['session_restarts'], s['commands_unmatched'], s['commands_stale']) == (1, 1, 0)
    assert s['missing_samples'] == 0                  # no gap counted across sessions


# -- StreamMonitor ------------------------------------------------------------------------

def test_monitor_accepts_the_first_frame_of_any_sequence_without_a_gap():
    m = StreamMonitor()
    v = m.accept(1, 1000, 0, 0)
    assert (v.accepted, v.gap, v.restarted, v.late) == (True, 0, False, False)
    assert (m.gaps, m.restarts) == (0, 0)


def test_monitor_counts_gaps_duplicates_and_out_of_order():
    m = StreamMonitor()
    for seq in (0, 1):
        assert m.accept(1, seq, 0, 0).accepted
    v = m.accept(1, 4, 0, 0)                          # 2 and 3 missing
    assert v.accepted and v.gap == 2
    v = m.accept(1, 4, 0, 0)
    assert (v.accepted, v.reason) == (False, 'duplicate')
    v = m.accept(1, 3, 0, 0)
    assert (v.accepted, v.reason) == (False, 'out_of_order')
    assert m.accept(1, 5, 0, 0).gap == 0              # the stream goes on from 4
    v = m.accept(1, 9, 0, 0)
    assert v.gap == 3
    assert (m.gaps, m.gap_events, m.duplicates, m.out_of_order) == (5, 2, 1, 1)
    assert m.last_sequence == 9


def test_monitor_new_session_restarts_the_sequence():
    m = StreamMonitor()
    m.accept(7, 100, 0, 0)
    v = m.accept(8, 0, 0, 0)
    assert (v.accepted, v.restarted, v.gap) == (True, True, 0)
    assert m.accept(8, 0, 0, 0).reason == 'duplicate'
    assert (m.restarts, m.session, m.gaps) == (1, 8, 0)
    # back to the first session: another restart, not out of order
    assert m.accept(7, 50, 0, 0).restarted and m.restarts == 2


def test_monitor_late_frames_against_the_least_delayed_one():
    m = StreamMonitor(late_threshold_ns=1_000_000)
    # arrival - timestamp: 0.2 ms, 0.1 ms (new reference), 1.05 ms (0.95 behind: on time),
    # 1.2 ms (1.1 behind: late)
    delays = [200_000, 100_000, 1_050_000, 1_200_000]
    verdicts = [m.accept(1, k, k * PERIOD_NS, k * PERIOD_NS + d) for k, d in enumerate(delays)]
    assert [v.late for v in verdicts] == [False, False, False, True]
    assert all(v.accepted for v in verdicts) and m.late == 1
    # lockstep frames are never late
    assert not m.accept(1, 4, 4 * PERIOD_NS, 4 * PERIOD_NS + 10**9, lockstep=True).late
    # a restart forgets the clock offset: the new target's first frame sets it
    assert not m.accept(2, 0, 0, 5 * 10**9).late
    assert not m.accept(2, 1, PERIOD_NS, PERIOD_NS + 5 * 10**9).late
    assert m.late == 1


def test_monitor_late_check_is_off_by_default():
    m = StreamMonitor()
    m.accept(1, 0, 0, 0)
    assert not m.accept(1, 1, PERIOD_NS, 10**12).late and m.late == 0


# -- Watchdog -----------------------------------------------------------------------------

def test_watchdog_refuses_a_limit_below_one():
    with pytest.raises(ValueError):
        Watchdog(0)


def test_watchdog_never_trips_before_the_first_command():
    w = Watchdog(3)
    assert not any(w.sample(n) for n in range(100))
    assert (w.trips, w.armed) == (0, False)


def test_watchdog_counts_target_samples_from_the_last_commanded_one():
    """Commanded sample 10: samples 11..13 are within a limit of 3, 14 trips; the count is
    the target's sequence, so a command that arrives late does not stretch the bound."""
    w = Watchdog(3)
    w.fresh(10)
    assert [w.sample(n) for n in range(11, 16)] == [False, False, False, True, True]
    assert (w.tripped, w.trips, w.since_command) == (True, 1, 5)
    w.fresh(15)
    assert not w.tripped
    assert [w.sample(n) for n in range(16, 20)] == [False, False, False, True]
    assert w.trips == 2


def test_watchdog_bound_holds_whatever_the_controller_latency():
    """The answer to sample k arrives while the target is at k + 4 (a slow controller): with
    a limit of 3 every sample is too far from its command, however regularly they come."""
    w = Watchdog(3)
    tripped = []
    for n in range(20):
        if n >= 4:
            w.fresh(n - 4)
        tripped.append(w.sample(n))
    assert all(tripped[5:])


def test_watchdog_of_one_sample_trips_when_a_sample_goes_unanswered():
    w = Watchdog(1)
    w.fresh(0)
    assert not w.sample(1)
    assert w.sample(2) and w.trips == 1
    w.fresh(2)
    assert not w.sample(3)


def test_watchdog_restart_forgets_the_old_session():
    w = Watchdog(3)
    w.fresh(1000)
    w.restart()
    assert not any(w.sample(n) for n in range(10))      # new session from 0, no command yet


def test_the_held_force_is_what_the_outputs_hold_clipped_or_not():
    """The held force a frame reports is taken from the command where the outputs carry it
    unchanged, and converted back from the volts where the limiter changed them: either
    way it is what the volts sent apply."""
    eng = engine()
    feed(eng, 0, lockstep=True)
    for n, force in enumerate([24.0, 5000.0, -7.5, -5000.0, 0.25], start=1):
        (out,) = eng.on_command(stamp(n - 1), forces(force), False, 0.0)
        sample, _ = feed(eng, n, lockstep=True)
        np.testing.assert_allclose(sample.applied_force,
                                   eng.calibration.volts_to_newtons(out.volts),
                                   rtol=1e-12, atol=1e-12)
        assert abs(sample.applied_force[0]) <= 10.0 / V_PER_N + 1e-9    # clipped at 10 V


def test_a_lockstep_frame_reports_the_answer_to_the_previous_one_as_applied():
    """A lockstep target applies the answer to sample n over [n, n+1): sample n+1 reports it."""
    eng = engine()
    feed(eng, 0, lockstep=True)
    eng.on_command(stamp(0), forces(24.0), False, 0.0)
    sample, _ = feed(eng, 1, lockstep=True)
    np.testing.assert_allclose(sample.applied_force, forces(24.0))
