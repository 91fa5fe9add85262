"""The discrete design on the real nodes: lockstep over topics at 1 kHz with one sample of
loop delay (the simulator applies each command from the next sample on), the controller
switched live from the continuous to the discrete design.

At 1 kHz with one extra sample the paper's 5 Hz corner is refused (the 115 Hz modes cannot
be held within 5 %, test_discrete_design.py); the node says so and names the lowest corner
that passes, and that corner is what runs. Over topics the identified eta, corner and
damping of every mode equal the offline figures (the exact sampled loop, the same
frequencies) to 1 %, and the switch does not jump.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import installed_executable
from loop_support import excitation_parameters, write_params
from loop_probe import LoopProbe

from iso_controller import topics
from iso_controller.core.control_law import ControlLaw
from iso_controller.core.design import isotropic_gains
from iso_controller.core.discrete_design import DesignRefused, design_discrete
from iso_controller.core.excitation import BaseExcitation
from iso_controller.core.frequency import sampled_transmissibility
from iso_controller.core.identify import (identify_modes, modal_sweep,
                                          periodic_modal_transmissibility)
from iso_controller.core.mechanism import mechanism_model
from iso_controller.core.plant import DiscretePlant
from iso_controller.core.rig import default_rig
from iso_controller.core.settings import ControllerSettings, build_controller
from iso_controller.core.simulated_rig import SimulatedRig

RATE_HZ = 1000.0
DELAY = 1
PERIOD = 500                 # sweep period, samples (0.5 s: 2 Hz resolution)
SETTLE = 4000                # samples after a change (4 s: the slowest pole, 1.4/s, is gone)
BAND_HZ = (1.0, 20.0)
CAPACITY = 20_000


def the_corner_that_passes(model, settings):
    """The refusal's lowest passing corner for the paper's design at this rate and delay."""
    gains = isotropic_gains(model.omega, model.c_over_k, 0.5, 2 * math.pi * 5.0, 1.0)
    law = ControlLaw.isotropic(model, gains, settings.filters())
    with pytest.raises(DesignRefused) as refused:
        design_discrete(model, law, RATE_HZ, DELAY, 5.0, 0.5, 1.0)
    assert refused.value.best_corner_hz is not None
    return refused.value.best_corner_hz


def offline_identification(model, settings, frequencies):
    """The design's own figures: the exact sampled loop's response (the displacement at
    the sample instants), identified the same way."""
    controller = build_controller(model, settings)
    t = sampled_transmissibility(DiscretePlant(model, RATE_HZ), controller, frequencies,
                                 plant_delay_samples=DELAY)
    return identify_modes(model, frequencies, np.einsum('kii->ki', t), settings,
                          band_hz=BAND_HZ)


def offline_run_identification(model, settings):
    """The same loop offline (the core's SimulatedRig, the stepper the simulator node runs,
    and the same sweep), identified from its base and payload readings exactly as the run
    over topics is. At 1 kHz the readings (interval means: the base's half-sample lag, the
    held force's ripple) identify a few % apart from the exact displacement response."""
    samples = SETTLE + 4 * PERIOD
    rig = SimulatedRig(default_rig(), RATE_HZ,
                       BaseExcitation(modal_sweep(model, PERIOD / RATE_HZ), RATE_HZ),
                       extra_delay_samples=DELAY)
    controller = build_controller(model, settings)
    base, payload = np.empty((samples, 6)), np.empty((samples, 6))
    for n in range(samples):
        reading = rig.reading()
        base[n], payload[n] = reading.base_accel, reading.payload_accel
        rig.apply(controller.step(reading.leg_force))
    f, t = periodic_modal_transmissibility(model, base[-2 * PERIOD:], payload[-2 * PERIOD:],
                                           RATE_HZ, PERIOD)
    return identify_modes(model, f, t, settings, band_hz=BAND_HZ)


def test_lockstep_at_1khz_with_one_sample_of_delay_equals_offline(
        ros_process, rclpy_context, tmp_path):
    model = mechanism_model(default_rig())
    paper = ControllerSettings(sample_rate_hz=RATE_HZ, lowpass_hz=300.0,
                               loop_delay_samples=DELAY)
    corner = the_corner_that_passes(model, paper)
    continuous = paper.replace(corner_frequency_hz=corner)
    discrete = continuous.replace(design='discrete')

    probe = LoopProbe(rclpy_context, CAPACITY, sample_rate_hz=RATE_HZ)
    try:
        ctl_params = write_params(tmp_path / 'ctl.yaml', 'iso_controller', {
            'input': 'frame', **{k: v for k, v in continuous.to_dict().items()
                                 if k in ('sample_rate_hz', 'lowpass_hz',
                                          'loop_delay_samples', 'corner_frequency_hz')}})
        controller = ros_process([installed_executable('iso_controller', 'iso_controller_node'),
                                  '--ros-args', '--params-file', str(ctl_params)])
        probe.wait_for_publisher(topics.ACTUATOR_COMMAND_TOPIC)
        sim_params = write_params(tmp_path / 'sim.yaml', 'iso_plant_sim', {
            'sample_rate_hz': RATE_HZ, 'extra_delay_samples': DELAY,
            'wait_for_subscribers': 2, 'publish_legs': False, 'publish_imu': False,
            'clock_every': 0,
            **excitation_parameters(modal_sweep(model, PERIOD / RATE_HZ))})
        sim = ros_process([installed_executable('iso_plant_sim', 'iso_plant_sim'),
                           '--ros-args', '--params-file', str(sim_params)])
        probe.wait_for_sample(1000, timeout=120.0)

        # The paper's corner under the discrete design is refused, with the corner that
        # passes; the old values are kept.
        result, = probe.set_parameters('iso_controller', corner_frequency_hz=5.0)
        assert result.successful, result.reason          # the continuous design takes it
        result, = probe.set_parameters('iso_controller', design='discrete')
        assert not result.successful
        assert 'refused' in result.reason and f'{corner:.3g} Hz' in result.reason, \
            result.reason
        result, = probe.set_parameters('iso_controller', design='turbo')
        assert not result.successful and 'design must be one of' in result.reason
        assert probe.get_parameters('iso_controller', 'design') == ['continuous']

        # Back to the corner that passes, then the discrete design, live.
        result, = probe.set_parameters('iso_controller', corner_frequency_hz=corner)
        assert result.successful, result.reason
        probe.wait_for_sample(probe.last_index + SETTLE)
        steady_start = probe.last_index - 2 * PERIOD
        result, = probe.set_parameters('iso_controller', design='discrete')
        assert result.successful, result.reason
        switch = probe.last_index
        start = switch + SETTLE
        probe.wait_for_sample(start + 2 * PERIOD - 1, timeout=180.0)

        # No jump: the largest step around the switch is no larger than the steps either
        # law takes by itself over a sweep period (the sweep's fast end dominates them).
        before = probe.command[steady_start:steady_start + PERIOD]
        around = probe.command[switch - 200:switch + 400]
        after = probe.command[start:start + PERIOD]
        for part in (before, around, after):
            assert not np.isnan(part).any(), 'samples lost'
        step = [np.max(np.abs(np.diff(p, axis=0))) for p in (before, around, after)]
        assert step[1] < 1.5 * max(step[0], step[2]), step

        # Identified over topics, two whole sweep periods, against offline.
        window = slice(start, start + 2 * PERIOD)
        f, t = periodic_modal_transmissibility(model, probe.base_accel[window],
                                               probe.payload_accel[window], RATE_HZ, PERIOD)
        measured = identify_modes(model, f, t, discrete, band_hz=BAND_HZ)
        offline = offline_run_identification(model, discrete)
        for name in ('eta', 'corner_hz', 'damping_ratio'):
            got, want = getattr(measured, name), getattr(offline, name)
            np.testing.assert_allclose(got, want, rtol=0.01, err_msg=name)
        # and the exact sampled loop, that is the design: within 5 % of eta 0.5, the
        # corner, zeta 1
        exact = offline_identification(model, discrete, f[(f >= 1.0) & (f <= 20.0)])
        np.testing.assert_allclose(exact.corner_hz, corner, rtol=0.05)
        np.testing.assert_allclose(exact.damping_ratio, 1.0, rtol=0.05)
        np.testing.assert_allclose(exact.eta, 0.5, rtol=0.05)
        assert controller.poll() is None and sim.poll() is None
        print({'corner_hz': corner, 'steps N': step, **{
            f'{name} {label}': getattr(found, name).round(4).tolist()
            for name in ('eta', 'corner_hz', 'damping_ratio')
            for label, found in (('topics', measured), ('offline run', offline),
                                 ('exact', exact))}})
    finally:
        probe.close()
