"""The payload from identified modes: mass, centre of mass and inertia without a CAD model.

With the geometry and the leg stiffness known (the rig file's joints and k), the mode shapes
fix the whole 6 x 6 mass matrix. Mass normalisation Phi^T M Phi = I (eq. 5) with
Phi = J^-1 Psi (eq. 20) gives

    M = Phi^-T Phi^-1 = J^T (Psi Psi^T)^-1 J,

invariant to the choice of basis within a repeated pair (Psi Psi^T is). J is taken about a
fixed reference point P (the rig-frame origin), not about the unknown centre of mass, so M is
the mass matrix for the twist at P:

    M_P = [[m I,      -m [c]x         ],
           [m [c]x,   I_C - m [c]x^2 ]]      c = C - P, [c]x the cross-product matrix,

from which m, C and the inertia I_C about the centre of mass (rig axes) are read.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .mechanism import leg_unit_vectors
from .rig import Rig, RigError, validate_payload

__all__ = ['PayloadEstimate', 'PayloadEstimateError', 'estimate_payload', 'identify_payload',
           'identify_modes_and_payload', 'mass_matrix_at',
           'payload_from_mass_matrix', 'reference_leg_jacobian']

#: The translational block of M_P must be m I: off-diagonal or unequal terms above this
#: fraction of m mean the modes do not belong to a rigid payload on these legs.
MAX_TRANSLATIONAL_ANISOTROPY = 0.05


class PayloadEstimateError(ValueError):
    """Mode shapes that do not describe a rigid payload on this mechanism; says why."""


def _skew(v) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def reference_leg_jacobian(rig: Rig, point=(0.0, 0.0, 0.0)) -> np.ndarray:
    """J_P (6, 6): leg extension rates from the payload twist at `point` (m, rig frame).
    Row i is [n_i^T, ((A_i - P) x n_i)^T] (eq. 2 about P instead of the centre of mass)."""
    n = leg_unit_vectors(rig)
    arms = rig.payload_joints - np.asarray(point, dtype=float)
    return np.hstack([n, np.cross(arms, n)])


def mass_matrix_at(psi, jacobian) -> np.ndarray:
    """M = J^T (Psi Psi^T)^-1 J (6, 6), kg and kg m^2, for mass-normalised Psi (eq. 5, 20)."""
    psi = np.asarray(psi, dtype=float)
    jacobian = np.asarray(jacobian, dtype=float)
    mass = jacobian.T @ np.linalg.solve(psi @ psi.T, jacobian)
    return 0.5 * (mass + mass.T)


@dataclasses.dataclass(frozen=True)
class PayloadEstimate:
    """A payload read off a mass matrix, SI units, rig frame; *_std one standard deviation.

    Attributes:
        mass: kg. center_of_mass: (3,) m. inertia: (3, 3) kg m^2 about the centre of mass.
        mass_matrix: (6, 6) M_P at the reference point.
        translational_anisotropy: max |M_P[:3,:3] - m I| / m, 0 for a rigid body.
    """

    mass: float
    center_of_mass: np.ndarray
    inertia: np.ndarray
    mass_matrix: np.ndarray
    translational_anisotropy: float
    mass_std: float = float('nan')
    center_of_mass_std: np.ndarray = dataclasses.field(
        default_factory=lambda: np.full(3, np.nan))
    inertia_std: np.ndarray = dataclasses.field(default_factory=lambda: np.full((3, 3), np.nan))

    def as_dict(self) -> dict:
        return {'mass': self.mass, 'mass_std': self.mass_std,
                'center_of_mass': self.center_of_mass.tolist(),
                'center_of_mass_std': self.center_of_mass_std.tolist(),
                'inertia': self.inertia.tolist(), 'inertia_std': self.inertia_std.tolist()}


def payload_from_mass_matrix(mass_matrix, point=(0.0, 0.0, 0.0)) -> PayloadEstimate:
    """Mass, centre of mass and inertia about it from M_P (module docstring), unchecked."""
    matrix = np.asarray(mass_matrix, dtype=float)
    translational = matrix[:3, :3]
    mass = float(np.trace(translational) / 3.0)
    anisotropy = float(np.max(np.abs(translational - mass * np.eye(3))) / abs(mass)) \
        if mass != 0 else float('inf')
    # -m [c]x is the upper-right block and m [c]x the lower-left: average the two.
    cross = 0.5 * (matrix[3:6, 0:3] - matrix[0:3, 3:6]) / mass
    offset = np.array([cross[2, 1] - cross[1, 2], cross[0, 2] - cross[2, 0],
                       cross[1, 0] - cross[0, 1]]) / 2.0
    skew = _skew(offset)
    inertia = matrix[3:6, 3:6] + mass * skew @ skew
    inertia = 0.5 * (inertia + inertia.T)
    return PayloadEstimate(mass=mass, center_of_mass=np.asarray(point, float) + offset,
                           inertia=inertia, mass_matrix=matrix,
                           translational_anisotropy=anisotropy)


def _checked(estimate: PayloadEstimate, rig: Rig) -> PayloadEstimate:
    if not np.all(np.isfinite(estimate.mass_matrix)) \
            or np.min(np.linalg.eigvalsh(estimate.mass_matrix)) <= 0:
        raise PayloadEstimateError(
            'non-physical mass matrix: M = J^T (Psi Psi^T)^-1 J is not positive definite; the '
            'identified mode shapes do not belong to this mechanism (check the rig file joints)')
    if estimate.translational_anisotropy > MAX_TRANSLATIONAL_ANISOTROPY:
        raise PayloadEstimateError(
            f'non-physical mass matrix: its translational block differs from m I by '
            f'{estimate.translational_anisotropy:.1%} of m (limit '
            f'{MAX_TRANSLATIONAL_ANISOTROPY:.0%}); a rigid payload has the same mass in every '
            'direction. The mode shapes or the rig file geometry/stiffness are wrong')
    try:
        validate_payload(estimate.mass, estimate.center_of_mass, estimate.inertia, rig)
    except RigError as error:
        raise PayloadEstimateError(f'non-physical mass matrix: {error}') from None
    return estimate


def estimate_payload(psi, rig: Rig, psi_samples=None,
                     point=(0.0, 0.0, 0.0)) -> PayloadEstimate:
    """The payload carried by mass-normalised leg-space modes Psi on the rig's legs.

    Args:
        psi: (6, 6) identified Psi (rows legs, columns modes).
        rig: the geometry (joints) the modes were measured on; its payload is not used.
        psi_samples: (S, 6, 6) independent estimates of Psi (the identification's segment
            fits) for the standard deviations: their spread / sqrt(S).
        point: reference point P of the Jacobian, m, rig frame.

    Raises:
        PayloadEstimateError: a mass matrix no rigid payload has (not positive definite,
            a direction-dependent mass, an impossible inertia), with the reason.
    """
    jacobian = reference_leg_jacobian(rig, point)
    estimate = _checked(payload_from_mass_matrix(mass_matrix_at(psi, jacobian), point), rig)
    if psi_samples is None or len(psi_samples) < 2:
        return estimate
    samples = [payload_from_mass_matrix(mass_matrix_at(p, jacobian), point)
               for p in psi_samples]
    root = np.sqrt(len(samples))
    return dataclasses.replace(
        estimate,
        mass_std=float(np.std([s.mass for s in samples], ddof=1) / root),
        center_of_mass_std=np.std([s.center_of_mass for s in samples], axis=0, ddof=1) / root,
        inertia_std=np.std([s.inertia for s in samples], axis=0, ddof=1) / root)


def identify_modes_and_payload(applied_force, leg_force, sample_rate_hz: float, model,
                               band_hz=(10.0, 300.0), limits=None, base_accel=None):
    """(LegModalModel, PayloadEstimate or None, refusal) from one injection record on the rig
    of `model` (its geometry and leg stiffness; its payload is what is being replaced).

    The two parts pass or fail on their own. The modes (Psi, frequencies, damping: all the
    law needs) come from the data alone; the payload also needs the rig file's joints and
    leg stiffness, so a rig unlike its file can give good modes and a refused payload. Then
    the payload is None and `refusal` says why ('' when it passed). base_accel: the base
    accelerometers over the record, for a floor that moves (identify_leg_modes).

    Raises:
        IdentificationError: the data cannot give the modes; the message says why.
    """
    from .modal_identification import RefusalLimits, identify_leg_modes

    identified = identify_leg_modes(applied_force, leg_force, sample_rate_hz, model, band_hz,
                                    limits or RefusalLimits(), base_accel=base_accel)
    try:
        payload = estimate_payload(identified.psi, model.rig, identified.psi_segments)
    except PayloadEstimateError as error:
        return identified, None, str(error)
    return identified, payload, ''


def identify_payload(applied_force, leg_force, sample_rate_hz: float, model,
                     band_hz=(10.0, 300.0), limits=None):
    """(LegModalModel, PayloadEstimate): identify_modes_and_payload with both parts needed.

    Raises:
        IdentificationError, PayloadEstimateError: the data or the modes cannot give a
            payload; the message says why.
    """
    identified, payload, refusal = identify_modes_and_payload(
        applied_force, leg_force, sample_rate_hz, model, band_hz, limits)
    if payload is None:
        raise PayloadEstimateError(refusal)
    return identified, payload
