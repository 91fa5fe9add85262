"""RecorderGate (core/backpressure.py) on its own: the rule the lockstep simulator follows."""
import pytest

from iso_controller.core.backpressure import RecorderGate


def test_no_recorders_or_no_lead_means_no_gate():
    assert RecorderGate(0, 100).allows(10**9)
    assert RecorderGate(2, 0).allows(10**9)
    with pytest.raises(ValueError):
        RecorderGate(-1, 10)


def test_the_source_runs_at_most_lead_samples_ahead_of_the_slowest_recorder():
    gate = RecorderGate(2, 100)
    assert gate.allows(99) and not gate.allows(100)      # nobody has written yet: -1 + 100
    gate.update('/a', ['/sensor_frame_batch', '/actuator_command_batch'], [500, 480])
    assert not gate.allows(200)                          # /b not heard from: still -1
    gate.update('/b', ['/sensor_frame_batch'], [300])
    assert gate.allows(400) and not gate.allows(401)     # the slowest: /b at 300
    gate.update('/b', ['/sensor_frame_batch'], [900])
    assert gate.allows(580) and not gate.allows(581)     # now /a's command batch at 480
    assert gate.refusals == 4


def test_batch_topics_decide_over_thinned_per_sample_topics():
    gate = RecorderGate(1, 10)
    gate.update('/a', ['/sensor_frame', '/sensor_frame_batch'], [99_900, 50])
    assert gate.allows(60) and not gate.allows(61)
    gate.update('/a', ['/sensor_frame'], [70])           # no batch topic: the per-sample one
    assert gate.allows(80) and not gate.allows(81)


def test_a_recorder_that_has_gone_no_longer_holds_the_source():
    gate = RecorderGate(1, 10)
    gate.update('/a', ['/sensor_frame_batch'], [5])
    gate.update('/b', ['/sensor_frame_batch'], [1000])
    assert not gate.allows(100)
    assert gate.keep_only(['/b']) == ['/a']
    assert gate.allows(1010)


def test_when_the_last_recorder_has_gone_the_source_runs_free():
    gate = RecorderGate(1, 10)
    gate.update('/a', ['/sensor_frame_batch'], [5])
    assert not gate.allows(100)
    assert gate.keep_only([]) == ['/a']
    assert gate.allows(10**6)


def test_a_recorder_not_yet_seen_subscribed_is_not_taken_for_gone():
    """Its progress can come before the graph shows its subscription (a loaded machine):
    only a recorder seen subscribed and then not is forgotten."""
    gate = RecorderGate(1, 10)
    gate.update('/a', ['/sensor_frame_batch'], [5])
    assert gate.forget_unsubscribed([]) == []              # not in the graph yet: kept
    assert not gate.allows(100)
    assert gate.forget_unsubscribed(['/a']) == []          # seen subscribed
    assert gate.forget_unsubscribed([]) == ['/a']          # and now gone
    assert gate.allows(10**6)
