"""The closed loop: continuous 6-DOF against eq. 27, and what sampling does to it.

Figures stated by these tests (default rig, eta 0.5, f_c 5 Hz, zeta 1, filters 1 Hz 2nd-order
high-pass and 600 Hz 2nd-order low-pass unless said otherwise):
* the continuous 6-DOF loop without filters is eq. 27 for every mode to < 1e-6;
* the high-pass costs, against eq. 27: |T| at 1 Hz 1.275 instead of 0.481 (+8.5 dB, a bump
  just above the high-pass corner), at 5 Hz +7 %, at 10 Hz +0.9 %;
* sampled at 10 kHz with half-sample extrapolation, within 3 % of the same continuous loop
  up to 10 Hz for every mode; without extrapolation the 115 Hz modes read about 0.46 at
  10 Hz instead of 0.10;
* at 1 kHz (low-pass at 300 Hz, below Nyquist) the compensated loop is still far off.
"""

import math

import numpy as np
import pytest
import scipy.signal

from iso_controller.core.control_law import NO_FILTER, ControlLaw, FilterSpec, filter_response
from iso_controller.core.controller import DiscreteController
from iso_controller.core.design import (decentralized_gains, isotropic_gains,
                                        transmissibility_isotropic)
from iso_controller.core.frequency import (continuous_transmissibility,
                                           sampled_transmissibility)
from iso_controller.core.identify import identify_mode
from iso_controller.core.mechanism import mechanism_model
from iso_controller.core.plant import DiscretePlant
from iso_controller.core.rig import default_rig
from iso_controller.core.simulate import ClosedLoop, simulate

ETA, CORNER, ZETA = 0.5, 2 * math.pi * 5.0, 1.0
LOW_BAND = np.geomspace(0.5, 10.0, 25)


@pytest.fixture(scope='module')
def model():
    return mechanism_model(default_rig())


@pytest.fixture(scope='module')
def gains(model):
    return isotropic_gains(model.omega, model.c_over_k, ETA, CORNER, ZETA)


def diagonal(t):
    return np.einsum('kii->ki', t)


def test_continuous_6dof_loop_is_eq27_for_every_mode(model, gains):
    f = np.geomspace(0.1, 500.0, 80)
    t = continuous_transmissibility(model, ControlLaw.isotropic(model, gains, NO_FILTER), f)
    eq27 = transmissibility_isotropic(2j * math.pi * f, model.c_over_k, ETA, CORNER, ZETA)
    assert np.max(np.abs(diagonal(t) / eq27[:, None] - 1.0)) < 1e-6
    # Decoupled: no mode drives another.
    assert np.max(np.abs(t - diagonal(t)[:, :, None] * np.eye(6))) < 1e-9


def test_what_the_highpass_costs_against_eq27(model, gains):
    f = np.array([1.0, 5.0, 10.0])
    t = diagonal(continuous_transmissibility(model, ControlLaw.isotropic(model, gains), f))
    eq27 = abs(transmissibility_isotropic(2j * math.pi * f, model.c_over_k, ETA, CORNER, ZETA))
    ratio = np.abs(t) / eq27[:, None]
    np.testing.assert_allclose(ratio[0], 2.65, rtol=0.01)     # 1 Hz: +8.5 dB
    np.testing.assert_allclose(ratio[1], 1.073, rtol=0.005)   # 5 Hz: +7 %
    np.testing.assert_allclose(ratio[2], 1.009, rtol=0.003)   # 10 Hz: +0.9 %


def test_sampled_10khz_with_compensation_is_within_3_percent_of_continuous(model, gains):
    law = ControlLaw.isotropic(model, gains)
    continuous = diagonal(continuous_transmissibility(model, law, LOW_BAND))
    plant = DiscretePlant(model, 10_000.0)
    sampled = diagonal(sampled_transmissibility(
        plant, DiscreteController(law.discretize(10_000.0)), LOW_BAND))
    error = np.abs(sampled / continuous - 1.0)
    assert error.max() < 0.03, error.max(axis=0)
    # And it is the compensation that does it: without, the 115 Hz modes are 4-5x off.
    uncompensated = diagonal(sampled_transmissibility(
        plant, DiscreteController(law.discretize(10_000.0), delay_compensation=False), [10.0]))
    assert abs(uncompensated[0, 5]) == pytest.approx(0.46, abs=0.02)


def test_uncompensated_and_1khz_shortfalls_are_measured_not_hidden(model, gains):
    # 1 kHz: the 600 Hz low-pass is above Nyquist, so it is moved to 300 Hz.
    law = ControlLaw.isotropic(model, gains, FilterSpec(lowpass_hz=300.0))
    f = np.array([10.0, 100.0])
    continuous = np.abs(diagonal(continuous_transmissibility(model, law, f)))
    plant = DiscretePlant(model, 1000.0)
    ratio = {}
    for compensate in (False, True):
        t = diagonal(sampled_transmissibility(
            plant, DiscreteController(law.discretize(1000.0), delay_compensation=compensate), f))
        ratio[compensate] = np.abs(t) / continuous
    # Uncompensated, the 115 Hz modes transmit ~9x the design at 10 Hz (0.98 against 0.11)
    # and the 42 Hz modes ~5x: delay costs each mode theta omega_i^2 of damping term.
    assert np.all(ratio[False][0, 4:] > 8.0) and np.all(ratio[False][0, :2] > 4.0)
    # Extrapolation brings 10 Hz within 30 % but not isotropic (0.71 to 1.20 of the design)
    # and does not rescue isolation: at 100 Hz the 115 Hz modes transmit over 20x the
    # design, the 42 Hz modes over 5x.
    assert np.all(np.abs(ratio[True][0] - 1.0) < 0.3)
    assert np.ptp(ratio[True][0]) > 0.3
    assert np.all(ratio[True][1, 4:] > 20.0) and np.all(ratio[True][1, :2] > 5.0)


def test_direct_form_f_equals_minus_P_fs_is_unstable_when_sampled(model, gains):
    """f[n] = -P(z) f_s[n], with f_s[n] measuring the force applied over the last sample."""
    fs = 10_000.0
    plant = DiscretePlant(model, fs)
    psi, psi_inv = model.Psi, model.psi_inverse()
    blocks = []
    for i in range(6):
        b = [gains.g_P[i], gains.g_I[i], gains.g_II[i]]
        blocks.append(scipy.signal.cont2discrete((b, [1.0, 0.0, 0.0]), 1 / fs,
                                                 method='bilinear'))
    # Modal SISO controllers -> state space, then P = Psi N Psi^-1 on -f_s.
    ss = [scipy.signal.tf2ss(np.ravel(num), den) for num, den, _ in blocks]
    a_c = scipy.linalg.block_diag(*[s[0] for s in ss])
    b_c = scipy.linalg.block_diag(*[s[1] for s in ss]) @ psi_inv
    c_c = psi @ scipy.linalg.block_diag(*[s[2] for s in ss])
    d_c = psi @ np.diag([s[3][0, 0] for s in ss]) @ psi_inv
    n_p, n_c = plant.states, a_c.shape[0]
    # State [x_plant, x_ctrl, f_prev]; f_s = f_prev - R x; f = -(C x_c + D f_s).
    r = plant.r_matrix
    a = np.zeros((n_p + n_c + 6, n_p + n_c + 6))
    f_row = np.hstack([d_c @ r, -c_c, -d_c])           # f = -C x_c - D (f_prev - R x)
    a[:n_p, :] = plant.gamma_f @ f_row
    a[:n_p, :n_p] += plant.phi
    a[n_p:n_p + n_c, :n_p] = b_c @ r
    a[n_p:n_p + n_c, n_p:n_p + n_c] = a_c
    a[n_p:n_p + n_c, n_p + n_c:] = -b_c
    a[n_p + n_c:, :] = f_row
    spectral_radius = np.max(np.abs(np.linalg.eigvals(a)))
    assert spectral_radius > 100.0     # a pole near -g_P (~ -1000): unstable at any rate
    # The realisable form of the same law is stable.
    realisable = ClosedLoop(plant, DiscreteController(
        ControlLaw.isotropic(model, gains).discretize(fs)))
    assert realisable.is_stable()


def test_identified_design_per_mode_at_10khz(model, gains):
    f = np.geomspace(0.5, 200.0, 60)
    law = ControlLaw.isotropic(model, gains)
    loop_filter = filter_response(law.filters, 2j * math.pi * f)
    sampled = diagonal(sampled_transmissibility(
        DiscretePlant(model, 10_000.0), DiscreteController(law.discretize(10_000.0)), f))
    ids = [identify_mode(f, sampled[:, i], model.omega[i], model.c_over_k, loop_filter)
           for i in range(6)]
    for ident in ids:
        assert ident.eta == pytest.approx(ETA, rel=0.03)
        assert ident.corner_hz == pytest.approx(5.0, rel=0.03)
        assert ident.damping_ratio == pytest.approx(ZETA, rel=0.03)
    # The decentralized baseline identified the same way shows the paper's anisotropy.
    dec = ControlLaw.decentralized(decentralized_gains(300.0))
    t_dec = diagonal(continuous_transmissibility(model, dec, f))
    damping = [identify_mode(f, t_dec[:, i], model.omega[i], model.c_over_k,
                             filter_response(dec.filters, 2j * math.pi * f)).damping_ratio
               for i in range(6)]
    np.testing.assert_allclose(damping, [0.572, 0.572, 0.300, 0.295, 0.220, 0.220], atol=0.002)


def test_lifted_and_sample_by_sample_simulations_agree(model, gains):
    rng = np.random.default_rng(7)
    base = 0.1 * rng.standard_normal((4000, 6))
    law = ControlLaw.isotropic(model, gains).discretize(10_000.0)
    runs = []
    for lifted in (False, True):
        runs.append(simulate(DiscretePlant(model, 10_000.0),
                             DiscreteController(law, loop_delay_samples=1), base,
                             plant_delay_samples=1, lifted=lifted))
    for field in ('payload_accel', 'sensor_force', 'command'):
        a, b = getattr(runs[0], field), getattr(runs[1], field)
        assert np.max(np.abs(a - b)) < 1e-9 * np.max(np.abs(a)), field


def test_time_domain_steady_state_matches_the_sampled_frequency_response(model, gains):
    fs, f0 = 10_000.0, 20.0
    law = ControlLaw.isotropic(model, gains)
    plant = DiscretePlant(model, fs)
    controller = DiscreteController(law.discretize(fs))
    mode = 4                                            # a 115 Hz mode
    excite = np.linalg.solve(model.T, model.Phi[:, mode])
    t = np.arange(int(8.0 * fs)) / fs
    base = np.outer(np.sin(2 * math.pi * f0 * t), excite)
    run = simulate(plant, controller, base)
    # Steady-state relative displacement -> modal displacement transmissibility; use the
    # last second, fitted to sin/cos at f0.
    tail = slice(int(6.0 * fs), None)
    phi_inv = np.linalg.inv(model.Phi)
    # Payload acceleration in modal coordinates over base modal acceleration (= 1 * sin).
    accel_modal = run.payload_accel[tail] @ phi_inv.T
    # Reference: the base accelerometer reading, averaged over the interval like the
    # payload's (so both carry the same half-sample lag).
    def averaged(x):
        return 0.5 * (x + np.concatenate([[0.0], x[:-1]]))
    basis = np.stack([averaged(np.sin(2 * math.pi * f0 * t))[tail],
                      averaged(np.cos(2 * math.pi * f0 * t))[tail]], axis=1)
    coef = np.linalg.lstsq(basis, accel_modal[:, mode], rcond=None)[0]
    measured = coef[0] + 1j * coef[1]
    expected = diagonal(sampled_transmissibility(DiscretePlant(model, fs),
                                                 DiscreteController(law.discretize(fs)),
                                                 [f0]))[0, mode]
    # The FRF is the displacement at the sample instants; the accelerometer is the mean over
    # an interval. Both are exact for the sampled loop, but the held force leaves a ripple
    # between samples (the actuators cancel the springs to 0.1 %, the hold leaves ~0.6 % of
    # r as a sawtooth at 20 Hz), and the two readings see it differently: measured 1.6 %.
    assert abs(measured / expected - 1.0) < 0.025


def _run_with_swap(model, law_a, law_b, swap):
    fs = 10_000.0
    rng = np.random.default_rng(3)
    base = 0.05 * rng.standard_normal((6000, 6))
    plant = DiscretePlant(model, fs)
    controller = DiscreteController(law_a)
    first = simulate(plant, controller, base[:3000], lifted=False)
    swap(controller, law_b)
    second = simulate(plant, controller, base[3000:], lifted=False)
    return np.vstack([first.command, second.command])


def test_law_change_is_bumpless(model, gains):
    fs = 10_000.0
    law_a = ControlLaw.isotropic(model, gains).discretize(fs)
    other = isotropic_gains(model.omega, model.c_over_k, 0.3, 2 * math.pi * 8.0, 0.7)
    law_b = ControlLaw.isotropic(model, other).discretize(fs)
    commands = _run_with_swap(model, law_a, law_b, DiscreteController.swap_law)
    steps = np.abs(np.diff(commands, axis=0)).max(axis=1)
    typical = np.percentile(steps[2000:2999], 99)
    assert steps[2999] < 2.0 * typical

    def naive(controller, law):                        # what bumpless avoids
        controller.switch_law(law)
    jumpy = np.abs(np.diff(_run_with_swap(model, law_a, law_b, naive), axis=0)).max(axis=1)
    assert jumpy[2999] > 10.0 * typical


def test_off_mode_commands_nothing_and_reset_forgets(model, gains):
    fs = 10_000.0
    base = 0.1 * np.random.default_rng(1).standard_normal((500, 6))
    off = simulate(DiscretePlant(model, fs),
                   DiscreteController(ControlLaw.off().discretize(fs)), base)
    assert np.all(off.command == 0.0)
    controller = DiscreteController(ControlLaw.isotropic(model, gains).discretize(fs))
    run = simulate(DiscretePlant(model, fs), controller, base, lifted=False)
    assert np.abs(run.command).max() > 0.0
    controller.reset()
    assert controller.samples == 0 and np.all(controller.applied_force() == 0.0)
    with pytest.raises(ValueError, match='NaN or infinite'):
        controller.step([0, 0, float('nan'), 0, 0, 0])


def test_discretised_law_matches_the_continuous_law_where_the_design_lives(model, gains):
    # What matters is 1 - G = Psi H Psi^-1 ~ 1e-3: compare that, not G ~ 1.
    law = ControlLaw.isotropic(model, gains)
    discrete = law.discretize(10_000.0)
    for f_hz in (0.5, 5.0, 20.0):
        s = 2j * math.pi * f_hz
        residual_c = np.eye(6) - law.leg_response(s)
        residual_d = np.eye(6) - discrete.response(np.exp(s / 10_000.0))
        assert np.abs(residual_d - residual_c).max() < 5e-3 * np.abs(residual_c).max()


def test_model_free_fit_recovers_eq27():
    from iso_controller.core.identify import fit_second_order
    f = np.geomspace(0.5, 200.0, 80)
    c_over_k = 3.297e-5
    t = transmissibility_isotropic(2j * math.pi * f, c_over_k, 0.3, 2 * math.pi * 7.0, 0.6)
    noisy = t * (1 + 0.01 * np.random.default_rng(2).standard_normal(f.size))
    fit = fit_second_order(f, noisy, c_over_k)
    assert fit.eta == pytest.approx(0.3, rel=0.02)
    assert fit.corner_hz == pytest.approx(7.0, rel=0.02)
    assert fit.damping_ratio == pytest.approx(0.6, rel=0.02)


def test_lifted_run_leaves_the_controller_as_a_stepwise_run_does(model, gains):
    # A law change after a lifted run must replay the same input history, and the sample
    # count must be the number of samples run.
    law = ControlLaw.isotropic(model, gains).discretize(10_000.0)
    base = 0.1 * np.random.default_rng(5).standard_normal((25_000, 6))
    controllers = []
    for lifted in (False, True):
        controller = DiscreteController(law)
        simulate(DiscretePlant(model, 10_000.0), controller, base[:12_345], lifted=lifted)
        simulate(DiscretePlant(model, 10_000.0), controller, base[12_345:], lifted=lifted)
        controllers.append(controller)
    assert controllers[0].samples == controllers[1].samples == base.shape[0]
    a, b = (c.input_history() for c in controllers)
    assert np.max(np.abs(a - b)) < 1e-9 * np.max(np.abs(a))
