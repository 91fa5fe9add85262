"""Rig description: the geometry, leg properties and payload of a 6-UPS isolator.

A rig file is YAML (see ``rigs/default_rig.yaml``). Coordinates are in the rig frame:
origin at the centre of the base joint circle, z up from base to payload (REP 103), SI units.
Every validation error names the field and says how to fix it, so a user editing a rig file
by hand gets told what is wrong instead of a traceback deep inside the model.
"""

from __future__ import annotations

import dataclasses
import math
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .yaml_file import load_yaml_file

__all__ = [
    'Rig',
    'RigError',
    'default_rig',
    'default_rig_path',
    'load_rig',
    'rig_from_dict',
    'validate_payload',
]

# Joints closer than this (m) are taken as coincident: a leg of zero length or two legs
# sharing a point make the Jacobian singular.
MIN_JOINT_SEPARATION = 1e-4
# cond(J) above this makes the modal transformation numerically meaningless and, physically,
# a stiffness matrix so ill-conditioned that the platform is near a singular pose.
MAX_JACOBIAN_CONDITION = 1e4


class RigError(ValueError):
    """A rig description or payload that cannot describe a working isolator."""


@dataclasses.dataclass(frozen=True)
class Rig:
    """A 6-UPS mechanism at its equilibrium pose.

    Attributes:
        base_joints: (6, 3) base joint centres B_i, m, rig frame.
        payload_joints: (6, 3) payload joint centres A_i, m, rig frame.
        stiffness: axial leg stiffness k, N/m (eq. 1).
        damping: axial leg damping c, N s/m (eq. 1).
        mass: payload mass, kg.
        center_of_mass: (3,) payload centre of mass, m, rig frame.
        inertia: (3, 3) payload inertia about its centre of mass, kg m^2, rig-frame axes.
        name: a label for logs and plots.
    """

    base_joints: np.ndarray
    payload_joints: np.ndarray
    stiffness: float
    damping: float
    mass: float
    center_of_mass: np.ndarray
    inertia: np.ndarray
    name: str = 'rig'

    @property
    def c_over_k(self) -> float:
        """Ratio c/k, s: the stiffness-proportional damping of eq. 5."""
        return self.damping / self.stiffness

    def with_payload(self, mass: float, center_of_mass, inertia) -> 'Rig':
        """Return this rig carrying another payload (validated like a rig file's)."""
        mass, com, inertia = validate_payload(mass, center_of_mass, inertia, self)
        return dataclasses.replace(self, mass=mass, center_of_mass=com, inertia=inertia)

    def to_dict(self) -> dict:
        """The rig as plain data, in the rig file's layout."""
        return {
            'name': self.name,
            'legs': {
                'base_joints': self.base_joints.tolist(),
                'payload_joints': self.payload_joints.tolist(),
                'stiffness': self.stiffness,
                'damping': self.damping,
            },
            'payload': {
                'mass': self.mass,
                'center_of_mass': self.center_of_mass.tolist(),
                'inertia': self.inertia.tolist(),
            },
        }


def default_rig_path() -> Path:
    """Path of the default rig file shipped with the package (docs/control_law.md, Model)."""
    return Path(str(resources.files('iso_controller') / 'rigs' / 'default_rig.yaml'))


def default_rig() -> Rig:
    """The default rig: 42/42/82/83/115/115 Hz, the paper's Sec. II.B mechanism."""
    return load_rig(default_rig_path())


def load_rig(path) -> Rig:
    """Load and validate a rig file.

    Raises:
        RigError: the file is missing, is not YAML, or describes an invalid rig; the
            message names the field and the fix.
    """
    path = Path(path)
    data = load_yaml_file(path, RigError, 'cannot read rig file {path}: {reason}',
                          'rig file {path} is not valid YAML: {reason}')
    try:
        return rig_from_dict(data)
    except RigError as err:
        raise RigError(f'rig file {path}: {err}') from None


def _section(data: Mapping, key: str) -> Mapping:
    value = data.get(key)
    if not isinstance(value, Mapping):
        raise RigError(f"'{key}' is missing or not a mapping; add a '{key}:' section")
    return value


def _array(data: Mapping, key: str, field: str, shape: tuple) -> np.ndarray:
    if key not in data:
        raise RigError(f"'{field}' is missing; give it as an array of shape {shape}")
    try:
        value = np.array(data[key], dtype=float)
    except (TypeError, ValueError):
        raise RigError(f"'{field}' must be numbers, an array of shape {shape}") from None
    if value.shape != shape:
        raise RigError(
            f"'{field}' has shape {value.shape}, expected {shape}"
            + ('; give one [x, y, z] row per leg' if shape == (6, 3) else ''))
    if not np.all(np.isfinite(value)):
        raise RigError(f"'{field}' contains NaN or infinity; give finite values")
    return value


def _number(value: Any, field: str, unit: str) -> float:
    # YAML 1.1 reads '3.033e6' (no dot, no sign in the exponent) as a string; accept it,
    # since that is how people write stiffnesses.
    if isinstance(value, bool):
        raise RigError(f"'{field}' must be a number in {unit}, got {value!r}")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise RigError(f"'{field}' must be a number in {unit}, got {value!r}") from None


def _positive(data: Mapping, key: str, field: str, unit: str) -> float:
    if key not in data:
        raise RigError(f"'{field}' is missing; give it in {unit}")
    value = _number(data[key], field, unit)
    if not math.isfinite(value) or value <= 0.0:
        raise RigError(f"'{field}' must be positive and finite (in {unit}), got {value}")
    return value


def validate_payload(mass, center_of_mass, inertia, rig: 'Rig | None' = None):
    """Check a payload; return (mass, center_of_mass (3,), inertia (3, 3)) as floats.

    The inertia must be symmetric positive definite and satisfy the triangle inequality
    of its principal moments (I_a + I_b >= I_c), which every real body does.
    """
    mass = _number(mass, 'payload.mass', 'kg')
    if not math.isfinite(mass) or mass <= 0.0:
        raise RigError(f"'payload.mass' must be positive and finite (kg), got {mass}")
    com = np.array(center_of_mass, dtype=float).reshape(-1)
    if com.shape != (3,) or not np.all(np.isfinite(com)):
        raise RigError("'payload.center_of_mass' must be three finite numbers [x, y, z] in m")
    inertia = np.array(inertia, dtype=float)
    if inertia.size == 9:
        inertia = inertia.reshape(3, 3)
    if inertia.shape != (3, 3) or not np.all(np.isfinite(inertia)):
        raise RigError("'payload.inertia' must be a finite 3x3 matrix in kg m^2")
    scale = max(np.max(np.abs(inertia)), np.finfo(float).tiny)
    if np.max(np.abs(inertia - inertia.T)) > 1e-9 * scale:
        raise RigError("'payload.inertia' is not symmetric; make I_xy = I_yx, I_xz = I_zx, "
                       'I_yz = I_zy')
    inertia = 0.5 * (inertia + inertia.T)
    principal = np.linalg.eigvalsh(inertia)
    if principal[0] <= 1e-12 * scale:
        raise RigError("'payload.inertia' is not positive definite (principal moments "
                       f'{np.round(principal, 6).tolist()} kg m^2); every moment must be > 0')
    if principal[0] + principal[1] < principal[2] * (1.0 - 1e-9):
        raise RigError("'payload.inertia' violates the triangle inequality: principal moments "
                       f'{np.round(principal, 6).tolist()} kg m^2, but the two smaller must add '
                       'up to at least the largest for a real body')
    if rig is not None:
        _check_com_inside(com, rig)
    return mass, com, inertia


def _check_com_inside(com: np.ndarray, rig: Rig) -> None:
    """A centre of mass far outside the mechanism means a unit or frame mistake."""
    joints = np.vstack([rig.base_joints, rig.payload_joints])
    centre = joints.mean(axis=0)
    size = np.max(np.linalg.norm(joints - centre, axis=1))
    if np.linalg.norm(com - centre) > 10.0 * size:
        raise RigError(
            f"'payload.center_of_mass' {com.tolist()} m is more than 10 mechanism radii "
            f'({10 * size:.3f} m) from the mechanism; check units (m) and frame (rig frame)')


def rig_from_dict(data: Any) -> Rig:
    """Build and validate a rig from parsed YAML (the rig file's layout)."""
    if not isinstance(data, Mapping):
        raise RigError('a rig file must be a mapping with legs: and payload: sections')
    legs = _section(data, 'legs')
    payload = _section(data, 'payload')
    base = _array(legs, 'base_joints', 'legs.base_joints', (6, 3))
    top = _array(legs, 'payload_joints', 'legs.payload_joints', (6, 3))
    stiffness = _positive(legs, 'stiffness', 'legs.stiffness', 'N/m')
    if 'damping' not in legs:
        raise RigError("'legs.damping' is missing; give it in N s/m (0 for none)")
    damping = _number(legs['damping'], 'legs.damping', 'N s/m')
    if not math.isfinite(damping) or damping < 0.0:
        raise RigError(f"'legs.damping' must be finite and >= 0 (N s/m), got {damping}")
    for field, key in (('payload.mass', 'mass'), ('payload.center_of_mass', 'center_of_mass'),
                       ('payload.inertia', 'inertia')):
        if key not in payload:
            raise RigError(f"'{field}' is missing")
    _check_joints(base, top)
    rig = Rig(base_joints=base, payload_joints=top, stiffness=stiffness,
              damping=damping, mass=1.0, center_of_mass=np.zeros(3),
              inertia=np.eye(3), name=str(data.get('name', 'rig')))
    mass, com, inertia = validate_payload(payload['mass'], payload['center_of_mass'],
                                          payload['inertia'], rig)
    rig = dataclasses.replace(rig, mass=mass, center_of_mass=com, inertia=inertia)
    _check_jacobian(rig)
    return rig


def _check_joints(base: np.ndarray, top: np.ndarray) -> None:
    for name, joints in (('legs.base_joints', base), ('legs.payload_joints', top)):
        for i in range(6):
            for j in range(i + 1, 6):
                if np.linalg.norm(joints[i] - joints[j]) < MIN_JOINT_SEPARATION:
                    raise RigError(
                        f"'{name}' rows {i + 1} and {j + 1} coincide; give each leg its own "
                        f'joint (at least {MIN_JOINT_SEPARATION * 1e3:g} mm apart)')
    for i in range(6):
        if np.linalg.norm(top[i] - base[i]) < MIN_JOINT_SEPARATION:
            raise RigError(f"leg {i + 1} has zero length: 'legs.base_joints' and "
                           f"'legs.payload_joints' row {i + 1} coincide")


def _check_jacobian(rig: Rig) -> None:
    # Imported here: mechanism imports this module for the Rig type.
    from .mechanism import leg_jacobian

    singular_values = np.linalg.svd(leg_jacobian(rig), compute_uv=False)
    condition = singular_values[0] / singular_values[-1] if singular_values[-1] > 0 else math.inf
    if not condition < MAX_JACOBIAN_CONDITION:
        raise RigError(
            f'the leg Jacobian is singular or badly conditioned (cond = {condition:.3g}, '
            f'limit {MAX_JACOBIAN_CONDITION:g}): the legs do not constrain all six DOF at this '
            'pose; check legs.base_joints and legs.payload_joints (leg order, angles)')
