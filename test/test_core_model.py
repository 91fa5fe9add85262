"""The mechanism model and the design equations against the paper (Secs. II-III)."""

import math

import numpy as np
import pytest

from iso_controller.core.design import (DesignError, ModalGains, decentralized_damping,
                                        isotropic_gains, transmissibility_isotropic,
                                        transmissibility_pii)
from iso_controller.core.mechanism import mechanism_model, modal_decomposition
from iso_controller.core.rig import default_rig

ETA, CORNER, ZETA = 0.5, 2 * math.pi * 5.0, 1.0


@pytest.fixture(scope='module')
def model():
    return mechanism_model(default_rig())


def test_default_rig_has_the_papers_frequencies(model):
    # docs/control_law.md, Model; the paper's Sec. II.B quotes 42, 42, 82, 83, 115, 115 Hz.
    np.testing.assert_allclose(model.natural_frequencies_hz,
                               [42.08, 42.08, 82.03, 83.28, 114.65, 114.65], atol=0.01)


def test_section_II_B_decentralized_damping_is_reproduced(model):
    # Paper, Sec. II.B, eq. 14 with g_I = 300: 0.572 (42 Hz), 0.300 (82), 0.295 (83),
    # 0.220 (115), listed here in ascending mode order.
    damping = decentralized_damping(model.omega, 300.0, model.c_over_k)
    np.testing.assert_allclose(damping, [0.572, 0.572, 0.300, 0.295, 0.220, 0.220], atol=0.002)


def test_modal_identities(model):
    k = model.rig.stiffness
    omega2 = np.diag(model.omega ** 2)
    np.testing.assert_allclose(model.Phi.T @ model.M @ model.Phi, np.eye(6), atol=1e-12)
    np.testing.assert_allclose(model.Phi.T @ model.K @ model.Phi, omega2, rtol=1e-10,
                               atol=1e-9 * omega2.max())
    np.testing.assert_allclose(model.D, model.c_over_k * model.K, rtol=1e-12)
    np.testing.assert_allclose(model.Psi.T @ model.Psi, omega2 / k, atol=1e-12 * omega2.max())
    np.testing.assert_allclose(model.psi_inverse(), np.linalg.inv(model.Psi), rtol=1e-9,
                               atol=1e-9)
    assert model.psi_condition_number == pytest.approx(model.omega.max() / model.omega.min(),
                                                       rel=1e-9)
    # T = J_la^-1 J_lb moves the payload rigidly with the base: no leg extends.
    np.testing.assert_allclose(model.J @ model.T, model.Jb, atol=1e-15)


def _controller_matrix(model, phi, s):
    """P(s) = Psi N(s) Psi^-1 (eq. 20) for a given modal basis."""
    gains = isotropic_gains(model.omega, model.c_over_k, ETA, CORNER, ZETA)
    psi = model.J @ phi
    return psi @ np.diag(gains.controller(s)) @ np.linalg.inv(psi)


def test_P_is_symmetric_and_independent_of_the_basis_inside_repeated_pairs(model):
    s = 2j * math.pi * 7.0
    reference = _controller_matrix(model, model.Phi, s)
    np.testing.assert_allclose(reference, reference.T, rtol=1e-9, atol=1e-9 * abs(reference).max())
    rotated = model.Phi.copy()
    for first, angle in ((0, 0.7), (4, -1.9)):     # the 42 Hz pair and the 115 Hz pair
        c, s_ = math.cos(angle), math.sin(angle)
        pair = rotated[:, first:first + 2] @ np.array([[c, -s_], [s_, c]])
        rotated[:, first:first + 2] = pair
    # Still mass-normalised modes of the same mechanism.
    np.testing.assert_allclose(rotated.T @ model.M @ rotated, np.eye(6), atol=1e-12)
    assert not np.allclose(rotated, model.Phi)
    np.testing.assert_allclose(_controller_matrix(model, rotated, s), reference, rtol=1e-9,
                               atol=1e-9 * abs(reference).max())


def test_equal_frequencies_degenerate_to_decentralized_control(model):
    # Sec. III.D: a dynamically isotropic mechanism (all omega_i equal) needs no Psi.
    omega0 = 2 * math.pi * 80.0
    omega, phi = modal_decomposition(model.K / omega0 ** 2, model.K)
    np.testing.assert_allclose(omega, omega0, rtol=1e-12)
    gains = isotropic_gains(omega, model.c_over_k, ETA, CORNER, ZETA)
    for g in (gains.g_P, gains.g_I, gains.g_II):
        np.testing.assert_allclose(g, g[0], rtol=1e-12)
    psi = model.J @ phi
    p = psi @ np.diag(gains.controller(2j * math.pi * 3.0)) @ np.linalg.inv(psi)
    n0 = gains.controller(2j * math.pi * 3.0)[0]
    np.testing.assert_allclose(p, n0 * np.eye(6), atol=1e-9 * abs(n0))


def test_eq26_gains_turn_eq22_into_eq27_for_every_mode(model):
    gains = isotropic_gains(model.omega, model.c_over_k, ETA, CORNER, ZETA)
    s = 2j * math.pi * np.geomspace(0.01, 1000.0, 200)
    eq22 = transmissibility_pii(s, model.omega, model.c_over_k, gains)
    eq27 = transmissibility_isotropic(s, model.c_over_k, ETA, CORNER, ZETA)
    np.testing.assert_allclose(eq22, np.repeat(eq27[:, None], 6, axis=1), rtol=1e-10)
    # Eq. 27's values quoted in docs/control_law.md, Design.
    f = np.array([1.0, 5.0, 10.0, 50.0, 100.0])
    np.testing.assert_allclose(
        abs(transmissibility_isotropic(2j * math.pi * f, model.c_over_k, ETA, CORNER, ZETA)),
        [0.4808, 0.2500, 0.1000, 0.00495, 0.00125], rtol=3e-3)


# Paper Table 1 (eta 0.5, f_c 5 Hz, zeta 1), channels 1..6 = modes at 114.6, 114.6, 83.3,
# 82.0, 42.1, 42.1 Hz (Sec. II.B's frequencies, not Sec. IV's 42/42/80/81/110/110).
TABLE1_G_II = np.array([5.187e4, 5.187e4, 2.737e4, 2.655e4, 6.989e3, 6.989e3])
TABLE1_G_P = np.array([1.050e3, 1.050e3, 5.537e2, 5.371e2, 1.406e2, 1.406e2])
TABLE1_G_I = np.array([6.461e4, 6.460e4, 3.381e4, 3.278e4, 8.370e3, 8.370e3])


def test_table_1_against_eq26_with_its_corrections_written_down(model):
    gains = isotropic_gains(model.omega, model.c_over_k, ETA, CORNER, ZETA)
    order = [4, 5, 3, 2, 0, 1]                     # Table 1's channels in our ascending modes
    g_p, g_i, g_ii = gains.g_P[order], gains.g_I[order], gains.g_II[order]
    omega = model.omega[order]
    # g_P: Table 1 agrees with eq. 26.
    np.testing.assert_allclose(g_p, TABLE1_G_P, rtol=5e-3)
    # Correction 1: Table 1's g_II row is 10x too small against eq. 26.
    np.testing.assert_allclose(g_ii, 10.0 * TABLE1_G_II, rtol=5e-3)
    # Correction 2: Table 1's g_I row is omega^2 2 zeta/(eta omega_c) - 2 omega, not eq. 26
    # (eq. 26 subtracts omega^2 c/k). The two differ by 2 % for the 115 Hz modes.
    np.testing.assert_allclose(omega ** 2 * 2 * ZETA / (ETA * CORNER) - 2 * omega, TABLE1_G_I,
                               rtol=5e-3)
    assert np.all(np.abs(g_i[:2] / TABLE1_G_I[:2] - 1.0) > 0.015)


@pytest.mark.parametrize('eta, corner_hz, zeta, fragment', [
    (0.0, 5.0, 1.0, 'eta must be in (0, 1)'),
    (1.0, 5.0, 1.0, 'eta must be in (0, 1)'),
    (float('nan'), 5.0, 1.0, 'eta must be a finite number'),
    (0.5, -5.0, 1.0, 'corner frequency must be positive'),
    (0.5, 5.0, 0.0, 'damping ratio must be positive'),
    (0.5, 60.0, 1.0, 'needs a negative proportional gain g_P for the 42.08 Hz mode'),
    (0.5, 5.0, 1e-4, 'g_I would be negative'),
])
def test_designs_that_cannot_be_realised_are_refused(model, eta, corner_hz, zeta, fragment):
    with pytest.raises(DesignError, match=fragment.replace('(', r'\(').replace(')', r'\)')):
        isotropic_gains(model.omega, model.c_over_k, eta, 2 * math.pi * corner_hz, zeta)


def test_modal_gains_evaluate_the_pii_controller():
    gains = ModalGains(g_P=[2.0], g_I=[3.0], g_II=[5.0])
    s = 1j * 2.0
    assert gains.controller(s)[0] == pytest.approx(2.0 + 3.0 / s + 5.0 / s ** 2)
