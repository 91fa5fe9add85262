"""Kinematics, dynamics and modes of a 6-UPS mechanism at equilibrium (paper Sec. II.A).

Conventions (docs/control_law.md, Model):
    * pose q = [x, y, z, rx, ry, rz]: small translation of the payload's centre of mass (m)
      and small rotation vector (rad), rig-frame axes;
    * base motion d = [x, y, z, rx, ry, rz] of the base plate at the rig-frame origin O;
    * leg extension l = J_la q - J_lb d (eq. 2), n_i the unit vector from B_i to A_i;
    * massless legs, so M is the payload's rigid-body mass matrix (eq. 4).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.linalg

from .rig import Rig

__all__ = [
    'MechanismModel',
    'base_jacobian',
    'base_to_payload_transform',
    'leg_jacobian',
    'leg_unit_vectors',
    'mass_matrix',
    'mechanism_model',
    'modal_decomposition',
]


def _skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrix: _skew(a) @ b == np.cross(a, b)."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def leg_unit_vectors(rig: Rig) -> np.ndarray:
    """(6, 3) unit vectors n_i from base joint B_i to payload joint A_i."""
    legs = rig.payload_joints - rig.base_joints
    return legs / np.linalg.norm(legs, axis=1, keepdims=True)


def leg_jacobian(rig: Rig) -> np.ndarray:
    """J_la (6, 6): leg extension rates from the payload twist at its centre of mass.

    Row i is [n_i^T, ((A_i - C) x n_i)^T] (eq. 2).
    """
    n = leg_unit_vectors(rig)
    arms = rig.payload_joints - rig.center_of_mass
    return np.hstack([n, np.cross(arms, n)])


def base_jacobian(rig: Rig) -> np.ndarray:
    """J_lb (6, 6): leg shortening rates from the base twist at the rig-frame origin (eq. 2)."""
    n = leg_unit_vectors(rig)
    return np.hstack([n, np.cross(rig.base_joints, n)])


def base_to_payload_transform(rig: Rig) -> np.ndarray:
    """T = J_la^-1 J_lb (6, 6): the payload pose that moves rigidly with a base motion d.

    A base twist at O carried to the centre of mass C: v_C = v_O + w x (C - O). For that
    pose no leg extends, which is what makes T d the modal disturbance of eq. 7.
    """
    transform = np.eye(6)
    transform[0:3, 3:6] = -_skew(rig.center_of_mass)
    return transform


def mass_matrix(rig: Rig) -> np.ndarray:
    """M (6, 6) of the payload for q at its centre of mass (eq. 4, massless legs)."""
    mass = np.zeros((6, 6))
    mass[0:3, 0:3] = rig.mass * np.eye(3)
    mass[3:6, 3:6] = rig.inertia
    return mass


def modal_decomposition(mass: np.ndarray, stiffness: np.ndarray):
    """Mass-normalised modes of (M, K): Phi^T M Phi = I, Phi^T K Phi = Omega^2 (eq. 5).

    Returns:
        (omega, phi): natural frequencies in rad/s ascending, and Phi with one mode per
        column. Each column's largest component is made positive so the result does not
        depend on the eigen-solver's sign choice (it may still rotate a repeated pair).
    """
    eigenvalues, phi = scipy.linalg.eigh(stiffness, mass)
    if eigenvalues[0] <= 0.0:
        raise ValueError('the stiffness matrix is not positive definite: the mechanism has '
                         'a zero-stiffness direction at this pose')
    signs = np.sign(phi[np.argmax(np.abs(phi), axis=0), np.arange(phi.shape[1])])
    return np.sqrt(eigenvalues), phi * signs


@dataclasses.dataclass(frozen=True)
class MechanismModel:
    """Everything the controller and the simulator need to know about a mechanism.

    Attributes (SI units):
        rig: the description this model was computed from.
        J: J_la = J_lq (6, 6), legs x pose.
        Jb: J_lb (6, 6), legs x base twist.
        T: base-to-payload rigid transform J_la^-1 J_lb (6, 6).
        M, K, D: mass, stiffness k J^T J and damping c J^T J matrices (eq. 4).
        omega: natural frequencies, rad/s, ascending (6,).
        Phi: mass-normalised mode shapes, one per column (eq. 5).
        Psi: J Phi, leg forces x modes (eq. 20).
        leg_scale: (6,) factors on each leg's k and c (a mechanism whose legs differ from
            the rig file's one k and c, for simulating that), or None for all 1.
    """

    rig: Rig
    J: np.ndarray
    Jb: np.ndarray
    T: np.ndarray
    M: np.ndarray
    K: np.ndarray
    D: np.ndarray
    omega: np.ndarray
    Phi: np.ndarray
    Psi: np.ndarray
    leg_scale: np.ndarray | None = None

    @property
    def natural_frequencies_hz(self) -> np.ndarray:
        return self.omega / (2.0 * np.pi)

    @property
    def c_over_k(self) -> float:
        return self.rig.c_over_k

    @property
    def psi_condition_number(self) -> float:
        """cond(Psi) = omega_max / omega_min (Psi^T Psi = Omega^2 / k)."""
        return float(np.linalg.cond(self.Psi))

    def psi_inverse(self) -> np.ndarray:
        """Psi^-1 = k Omega^-2 Psi^T, exact and cheaper than a general inverse."""
        return self.rig.stiffness * (self.Psi.T / self.omega[:, None] ** 2)


def mechanism_model(rig: Rig, leg_scale=None) -> MechanismModel:
    """Compute J, M, K, D, the modes and Psi of a rig (eqs. 2, 4, 5, 20).

    leg_scale: (6,) factors on leg i's stiffness and damping, K = J^T diag(k s_i) J, for a
    simulated mechanism whose legs are not all alike (None: the rig file's k and c).
    """
    jac = leg_jacobian(rig)
    if leg_scale is None:
        jtj = jac.T @ jac
    else:
        leg_scale = np.asarray(leg_scale, dtype=float)
        if leg_scale.shape != (6,) or not np.all(leg_scale > 0):
            raise ValueError(f'leg_scale must be six positive factors, got {leg_scale}')
        jtj = jac.T @ (leg_scale[:, None] * jac)
    stiffness = rig.stiffness * jtj
    mass = mass_matrix(rig)
    omega, phi = modal_decomposition(mass, stiffness)
    return MechanismModel(rig=rig, J=jac, Jb=base_jacobian(rig),
                          T=base_to_payload_transform(rig), M=mass, K=stiffness,
                          D=rig.damping * jtj, omega=omega, Phi=phi, Psi=jac @ phi,
                          leg_scale=leg_scale)
