"""Nothing accepted can run away (docs/safety.md, the stability gate), as a property.

Hypothesis draws sequences of live changes, as a user makes them with `ros2 param set` and
`set_payload`: the law's parameters, the mode, the design, the payload; each at 1, 2 or
10 kHz in lockstep. Every change goes through what the controller node does (build_law
with its gate, then the bumpless swap or, for the payload, the new model), against the
offline core loop (the one plant stepper the lockstep simulators run, equal to them to
1e-9). Properties:
  * an accepted law keeps the loop bounded: nothing NaN, the payload's motion within a
    bound set by the excitation, and the command not growing: over each change's run its
    peak in the last 0.3 s is below that in the first 0.3 s or below 2 kN (the steady
    command of this excitation is about 250 N). A transient may pass fault_force_n (10 kN):
    at 1 kHz the continuous design keeps a pole at 493 Hz that decays at 0.8/s, and a few
    quick changes pump it (found here with a 3 Hz x excitation beside this one: eta 0.5 ->
    0.53 -> 0.5, kept below as an example). That is the supervisor's
    case, which latches; here the supervisor is left out so that the law's own boundedness
    is what is tested, and the largest transient is printed;
  * a refused change leaves the running law as it was (the same object, running on).
Failures Hypothesis ever found are kept below as @example regression cases.
"""
from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, example, given, settings, strategies as st

from iso_controller.core.excitation import AxisExcitation, BaseExcitation
from iso_controller.core.mechanism import mechanism_model
from iso_controller.core.rig import default_rig
from iso_controller.core.settings import (ControllerSettings, SettingsError, build_law,
                                          compensates, replay_seconds, start_controller)
from iso_controller.core.simulated_rig import SimulatedRig

RUN_S = 1.0              # per change: the steady response and the transients' decay
WINDOW_S = 0.3           # at least two periods of the 7 Hz excitation
STEADY_BOUND_N = 2000.0  # the steady command of this excitation is about 250 N

CHANGES = st.one_of(
    st.tuples(st.just('eta'), st.floats(0.02, 0.98)),
    st.tuples(st.just('corner_frequency_hz'), st.floats(0.3, 40.0)),
    st.tuples(st.just('damping_ratio'), st.floats(0.0005, 5.0)),
    st.tuples(st.just('mode'), st.sampled_from(['isotropic', 'decentralized', 'off'])),
    st.tuples(st.just('decentralized_gain_i'), st.floats(0.0, 3000.0)),
    st.tuples(st.just('highpass_hz'), st.sampled_from([0.0, 0.2, 1.0, 3.0])),
    st.tuples(st.just('design'), st.sampled_from(['continuous', 'discrete'])),
    st.tuples(st.just('payload_scale'), st.floats(0.5, 2.0)),
)


def start(rate: float):
    rig = default_rig()
    settings_ = ControllerSettings(sample_rate_hz=rate, lowpass_hz=min(600.0, 0.3 * rate))
    model = mechanism_model(rig)
    plant = SimulatedRig(rig, rate, BaseExcitation(
        {'z': AxisExcitation('sine', 0.2, frequency_hz=7.0)}, rate))
    return settings_, model, plant, start_controller(model, settings_)


def run(plant, controller):
    """(peak |command| per sample, peak payload motion) over RUN_S."""
    samples = int(RUN_S * plant.sample_rate_hz)
    peaks = np.empty(samples)
    peak_motion = 0.0
    for n in range(samples):
        command = controller.step(plant.reading().leg_force)
        plant.apply(command)
        peaks[n] = np.abs(command).max()
        peak_motion = max(peak_motion, float(np.abs(plant.plant.state[:6]).max()))
    return peaks, peak_motion


def assert_bounded(peaks, peak_motion, what):
    assert np.all(np.isfinite(peaks)), what
    window = int(WINDOW_S / RUN_S * peaks.size)
    start, end = peaks[:window].max(), peaks[-window:].max()
    assert end <= max(start, STEADY_BOUND_N), (what, start, end)
    # 0.2 m/s^2 at 7 Hz moves the base by 0.1 mm: a payload beyond 10 mm has run away.
    assert peak_motion < 0.01, (what, peak_motion)


LARGEST = [0.0]


@settings(max_examples=20, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(rate=st.sampled_from([1000.0, 2000.0, 10000.0]),
       changes=st.lists(CHANGES, min_size=1, max_size=4))
@example(rate=10000.0, changes=[('damping_ratio', 0.001)])           # the case
@example(rate=10000.0, changes=[('highpass_hz', 0.0)])                # drift: z = 1
@example(rate=1000.0, changes=[('mode', 'decentralized'), ('highpass_hz', 0.0)])
@example(rate=1000.0, changes=[('eta', 0.53125), ('eta', 0.5)])       # pumped past 10 kN
def test_every_accepted_law_keeps_the_loop_bounded_and_a_refused_one_changes_nothing(
        rate, changes):
    current, model, plant, controller = start(rate)
    assert_bounded(*run(plant, controller), 'start')
    for name, value in changes:
        running = controller.law
        if name == 'payload_scale':        # set_payload after the true payload changed
            rig = default_rig()
            plant.set_payload(rig.mass * value, rig.center_of_mass, rig.inertia * value)
            wanted, new_model = current, mechanism_model(plant.rig)
        else:
            wanted, new_model = current.replace(**{name: value}), model
        try:
            law = build_law(new_model, wanted)
        except SettingsError:
            assert controller.law is running         # refused: the old law runs on
        else:
            controller.swap_law(law, delay_compensation=compensates(wanted),
                                replay_s=replay_seconds(wanted))
            current, model = wanted, new_model
        peaks, motion = run(plant, controller)
        assert_bounded(peaks, motion, (rate, name, value))
        if peaks.max() > LARGEST[0]:
            LARGEST[0] = float(peaks.max())
            print(f'largest transient so far: {LARGEST[0]:.0f} N at {rate:g} Hz after '
                  f'{name} = {value}')
