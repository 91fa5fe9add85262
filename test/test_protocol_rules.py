"""The rig protocol's rules (docs/udp_protocol.md, "Rules"), one test each, on the bridge's
engine called directly: what a target implementer relies on. Each of these failed on the
version 1 bridge this protocol revision replaced (the rule it pins is named in the test).
"""
import numpy as np

from iso_daq_bridge import protocol
from iso_daq_bridge.safety import StreamMonitor

from test_bridge_engine_unit import (CALIBRATION, CHANNELS, PERIOD_NS, V_PER_N, engine, feed,
                                     forces, stamp)


def v2_frame(seq, applied_v, raw=None, session=1, lockstep=False):
    raw = np.zeros(CHANNELS) if raw is None else np.asarray(raw, dtype=float)
    return protocol.SensorFrame(seq, seq * PERIOD_NS, raw, session,
                                protocol.FLAG_LOCKSTEP if lockstep else 0,
                                np.asarray(applied_v, dtype=float), 2)


def test_safe_means_zero_outputs_whatever_forces_come_with_it():
    eng = engine()
    feed(eng, 0)
    (out,) = eng.on_command(stamp(0), forces(24.0), True, 0.0)
    assert out.flags == protocol.FLAG_SAFE
    np.testing.assert_array_equal(out.volts, np.zeros(6))
    assert eng.status()['last_output_v'] == [0.0] * 6


def test_an_old_frame_still_in_the_answer_cache_gets_no_answer():
    """Only a repeat of the newest frame is answered again: an old answer resent after a newer
    one would be applied stale by a target that applies the newest by arrival."""
    eng = engine()
    for seq in range(3):
        feed(eng, seq)
        eng.on_command(stamp(seq), forces(10.0 * seq), False, 0.0)
    assert feed(eng, 1)[1] == []                       # answered, but not the newest
    (again,) = feed(eng, 2)[1]                         # the newest: its answer again
    assert again.answered_sequence == 2


def test_a_free_running_stream_gets_no_hold_and_counts_no_missed_command():
    eng = engine(command_timeout_s=0.01)
    feed(eng, 0, now_s=1.0)
    assert eng.on_tick(2.0) == []
    assert eng.status()['commands_missed'] == 0


def test_one_answer_per_sample_a_late_command_after_the_bridges_own_answer_is_not_sent():
    """The target may apply every answer whose answered_sequence is newer than the last it
    applied: so the bridge never sends a second, different answer for one sample."""
    eng = engine(command_timeout_s=0.05)
    feed(eng, 0, lockstep=True, now_s=0.0)
    (hold,) = eng.on_tick(0.1)                         # the controller is slow: HOLD
    assert hold.flags == protocol.FLAG_HOLD
    assert eng.on_command(stamp(0), forces(24.0), False, 0.2) == []
    assert eng.status()['commands_stale'] == 1


def test_the_watchdog_bound_is_in_target_samples_from_the_last_commanded_sample():
    """Commands answer sample n but arrive two samples late (controller latency): with a
    watchdog of 3 the output is zero from the 4th sample after the last commanded one, not
    from the 4th after the last command's arrival (which was N + 5 counted from it)."""
    eng = engine(watchdog_samples=3)
    zero_at = None
    for n in range(30):
        _, outputs = feed(eng, n)
        if any(o.flags & protocol.FLAG_WATCHDOG for o in outputs) and zero_at is None:
            zero_at = n
        if 2 <= n <= 12:                               # answers to 0..10, two samples late
            eng.on_command(stamp(n - 2), forces(), False, 0.0)
    assert zero_at == 10 + 3 + 1


def test_a_target_restart_estimates_the_bias_again():
    """A restarted target (new session) with other offsets: the bias window runs again, its
    frames answered with zero (BIAS) and not published, then the new offsets are removed."""
    window = 20
    eng = engine(bias_window=window)
    old_offset, new_offset = 0.1, -0.3              # V on every force channel
    raw = np.zeros(CHANNELS)
    raw[:6] = old_offset
    for n in range(window + 5):
        sample, _ = feed(eng, n, raw=raw, session=1)
    np.testing.assert_allclose(sample.leg_force, 0.0, atol=1e-9)
    raw[:6] = new_offset
    published = []
    for n in range(window + 5):
        sample, outputs = feed(eng, n, raw=raw, session=2)
        if sample is None:
            assert [o.flags for o in outputs] == [protocol.FLAG_BIAS]
            np.testing.assert_array_equal(outputs[0].volts, np.zeros(6))
        else:
            published.append(sample)
    assert len(published) == 5
    for sample in published:                         # no 0.4 V * 50 N/V = 20 N offset as force
        np.testing.assert_allclose(sample.leg_force, 0.0, atol=1e-9)
    assert eng.status()['bias_restarts'] == 1


def test_a_single_wild_sequence_does_not_kill_the_stream():
    eng = engine()
    for n in range(100):
        feed(eng, n)
    sample, outputs = feed(eng, 10_000_000)
    assert sample is None and outputs == []          # dropped, not taken as the newest
    accepted = [feed(eng, n)[0] is not None for n in range(100, 200)]
    assert all(accepted)
    s = eng.status()
    assert (s['missing_samples'], s['out_of_order_frames']) == (0, 0)
    assert (s['sequence_jumps_dropped'], s['sequence_jumps']) == (1, 0)


def test_a_jump_the_next_frame_confirms_resynchronises_the_stream():
    eng = engine()
    for n in range(10):
        feed(eng, n)
        eng.on_command(stamp(n), forces(), False, 0.0)
    assert feed(eng, 5_000_000)[0] is None
    sample, outputs = feed(eng, 5_000_001)           # it goes on from there: a real jump
    assert sample is not None and sample.sequence == 5_000_001
    # the last command answered sample 9, millions of samples ago: the watchdog holds zero
    assert [o.flags for o in outputs] == [protocol.FLAG_WATCHDOG | protocol.FLAG_SAFE]
    # that sample had its (zero) answer: the command is not sent, but re-arms the watchdog
    assert eng.on_command(stamp(5_000_001), forces(), False, 0.0) == []
    s = eng.status()
    assert s['sequence_jumps'] == 1 and s['missing_samples'] == 0
    sample, outputs = feed(eng, 5_000_002)
    assert sample is not None and outputs == []
    (out,) = eng.on_command(stamp(5_000_002), forces(), False, 0.0)
    assert out.flags == 0


def test_a_slow_target_clock_does_not_drift_into_all_late():
    """A target clock 100 ppm slow: arrival - timestamp grows by 0.1 ms per second. Against a
    fixed least-delay offset, frames would all be late (2 ms threshold) after 20 s."""
    monitor = StreamMonitor(late_threshold_ns=2_000_000)
    period = 10_000_000                              # a frame per 10 ms, 200 s of them
    for n in range(20_000):
        timestamp = n * period
        arrival = int(timestamp * (1 + 100e-6)) + 50_000
        monitor.accept(1, n, timestamp, arrival)
    assert monitor.late == 0
    # a frame really 5 ms late is still late
    assert monitor.accept(1, 20_000, 20_000 * period,
                          int(20_000 * period * (1 + 100e-6)) + 5_050_000).late


def test_a_version_2_read_back_is_the_applied_force():
    """With protocol v2 the target reports what it held (clipped, slew-limited or SAFE on its
    side); the controller's r uses that, not what the bridge sent."""
    eng = engine()
    feed(eng, 0)
    eng.on_command(stamp(0), forces(24.0), False, 0.0)      # sent: 24 N per leg
    held_v = np.full(6, 12.0 * V_PER_N)                       # the target held 12 N
    sample, _ = eng.on_sensor(v2_frame(1, held_v), PERIOD_NS + 50_000, 0.0)
    np.testing.assert_allclose(sample.applied_force, CALIBRATION.volts_to_newtons(held_v))
    np.testing.assert_allclose(sample.applied_force, forces(12.0))
    (out,) = eng.on_command(stamp(1), forces(24.0), False, 0.0)
    assert out.version == 2                          # answered in the target's version
    status = eng.status()
    assert (status['readback_samples'], status['protocol_version']) == (1, 2)


def test_a_version_1_target_is_answered_in_version_1():
    eng = engine()
    f = protocol.SensorFrame(0, 0, np.zeros(CHANNELS), 1, 0, None, 1)
    eng.on_sensor(f, 50_000, 0.0)
    (out,) = eng.on_command(stamp(0), forces(), False, 0.0)
    assert out.version == 1
