"""Shared by the node tests: parameter files, the offline reference, per-mode identification
(the sweep, the identification and the spread are the core's, as the demo uses them)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from iso_controller.core.excitation import BaseExcitation
from iso_controller.core.identify import identify_modes, periodic_modal_transmissibility

SAMPLE_RATE_HZ = 10000.0
#: Period of the identification sweep (core.identify.modal_sweep, 0 to 250 Hz, repeating):
#: 0.5 s, so 2 Hz resolution.
SWEEP_PERIOD_S = 0.5
#: The band where a mode's corner, damping and eta are identified; 4x the design corner.
ISOLATION_BAND_HZ = (1.0, 20.0)


def write_params(path: Path, node: str, values: dict) -> Path:
    path.write_text(yaml.safe_dump({node: {'ros__parameters': values}}))
    return path


def excitation_parameters(axes: dict) -> dict:
    """ROS parameters excitation.<axis>.<field> for {axis: AxisExcitation}."""
    out = {}
    for axis, spec in axes.items():
        for field in ('kind', 'amplitude', 'frequency_hz', 'start_hz', 'end_hz', 'duration_s',
                      'step_time_s', 'seed'):
            out[f'excitation.{axis}.{field}'] = getattr(spec, field)
    return out


def base_excitation(axes: dict) -> BaseExcitation:
    return BaseExcitation(axes, SAMPLE_RATE_HZ)


def identify_window(model, settings, base_accel, payload_accel, band=ISOLATION_BAND_HZ):
    """Per-mode (corner Hz, damping, eta) from one steady window of whole sweep periods."""
    period = int(round(SWEEP_PERIOD_S * SAMPLE_RATE_HZ))
    f, t = periodic_modal_transmissibility(model, base_accel, payload_accel,
                                           SAMPLE_RATE_HZ, period)
    found = identify_modes(model, f, t, settings, band_hz=band)
    return found.corner_hz, found.damping_ratio, found.eta


def moved_joints(rig, millimetres: float, seed: int):
    """The rig with every joint moved by up to `millimetres` in each axis (a rig as built,
    not as its file says)."""
    from iso_controller.core.rig import Rig
    rng = np.random.default_rng(seed)
    offset = lambda: rng.uniform(-1, 1, (6, 3)) * millimetres * 1e-3   # noqa: E731
    return Rig(base_joints=rig.base_joints + offset(), payload_joints=rig.payload_joints
               + offset(), stiffness=rig.stiffness, damping=rig.damping, mass=rig.mass,
               center_of_mass=rig.center_of_mass, inertia=rig.inertia, name='as built')


def as_built(rig, millimetres: float, stiffness_scale: float, seed: int):
    """moved_joints, and legs `stiffness_scale` times as stiff as the file says."""
    import dataclasses
    return dataclasses.replace(moved_joints(rig, millimetres, seed),
                               stiffness=rig.stiffness * stiffness_scale)
