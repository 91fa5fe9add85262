"""Modal transmissibility of the closed loop: continuous (full 6-DOF) and sampled (exact).

Transmissibility here is the paper's q_Phi / d_Phi (eq. 12, 15, 27): payload motion over base
motion in modal coordinates, where the base motion d is mapped to the payload pose that moves
rigidly with it (T d = Phi d_Phi, eq. 7). Accelerations give the same ratio as displacements.
Entry [k, i, j] is mode i's response to a base motion exciting mode j at frequency k; a law
that matches the mechanism leaves the matrix diagonal.
"""

from __future__ import annotations

import numpy as np

from .control_law import ControlLaw
from .controller import DiscreteController
from .mechanism import MechanismModel
from .plant import DiscretePlant
from .simulate import ClosedLoop

__all__ = ['continuous_transmissibility', 'modal_excitation', 'sampled_transmissibility']


def modal_excitation(model: MechanismModel) -> np.ndarray:
    """(6, 6) base accelerations (columns) that excite one mode each: T a = Phi e_j."""
    return np.linalg.solve(model.T, model.Phi)


def continuous_transmissibility(model: MechanismModel, law: ControlLaw, frequencies_hz,
                                plant: MechanismModel | None = None) -> np.ndarray:
    """Modal transmissibility (F, 6, 6) of the full continuous 6-DOF loop.

    (M s^2 + D s + K - J^T G(s) (k + c s) J) e = -M T a_d, q_dd = s^2 e + T a_d.

    Args:
        model: the mechanism the law was designed for (used for the modal projection when
            `plant` is None).
        plant: the mechanism that is actually there (a different payload), if any.
    """
    true = plant or model
    s = 2j * np.pi * np.asarray(frequencies_hz, dtype=float)
    gain = law.leg_response(s)
    rig = true.rig
    excite = modal_excitation(true)
    phi_inv = np.linalg.inv(true.Phi)
    out = np.empty((s.size, 6, 6), dtype=complex)
    for k, sk in enumerate(s):
        dynamic = (true.M * sk ** 2 + true.D * sk + true.K
                   - true.J.T @ gain[k] @ ((rig.stiffness + rig.damping * sk) * true.J))
        e = np.linalg.solve(dynamic, -true.M @ true.T @ excite)
        accel = sk ** 2 * e + true.T @ excite
        out[k] = phi_inv @ accel
    return out


def sampled_transmissibility(plant: DiscretePlant, controller: DiscreteController | None,
                             frequencies_hz, plant_delay_samples: int = 0) -> np.ndarray:
    """Modal transmissibility (F, 6, 6) of the sampled loop at the sample instants, exact.

    Raises:
        ValueError: the sampled loop is unstable (no steady state exists).
    """
    loop = ClosedLoop(plant, controller, plant_delay_samples)
    # Without a high-pass the loop keeps a double marginal (z = 1) pole per mode that base
    # motion cannot excite (docs/control_law.md, on the high-pass), so only growth is
    # refused here (repeated, so rounding scatters them by ~sqrt(eps) around 1).
    if np.max(np.abs(loop.eigenvalues())) > 1.0 + 1e-6:
        raise ValueError('the sampled closed loop is unstable: max |eigenvalue| = '
                         f'{np.max(np.abs(loop.eigenvalues())):.6f}')
    model = plant.model
    excite = modal_excitation(model)
    phi_inv = np.linalg.inv(model.Phi)
    frequencies_hz = np.atleast_1d(np.asarray(frequencies_hz, dtype=float))
    out = np.empty((frequencies_hz.size, 6, 6), dtype=complex)
    for k, f_hz in enumerate(frequencies_hz):
        # The payload displacement, not the sampled acceleration: the acceleration jumps
        # with every held force step, so its value at a sample instant is not the motion.
        # q = e + T d with d = a / (j w)^2; per unit modal base displacement d_Phi = e_j.
        omega = 2.0 * np.pi * f_hz
        relative = loop.harmonic_state(f_hz, excite)[:6]
        out[k] = np.eye(6) + phi_inv @ relative * -(omega ** 2)
    return out
