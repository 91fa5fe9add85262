"""Shared by the node tests: parameter files, the offline reference, per-mode identification."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import yaml

from iso_controller.core.control_law import filter_response
from iso_controller.core.excitation import AXES, AxisExcitation, BaseExcitation
from iso_controller.core.frequency import modal_excitation
from iso_controller.core.identify import (identify_mode,
                                          periodic_modal_transmissibility)

SAMPLE_RATE_HZ = 10000.0
#: The periodic identification sweep: 0 to 250 Hz in 0.5 s, repeating (2 Hz resolution).
SWEEP_PERIOD_S = 0.5
SWEEP_END_HZ = 250.0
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


def modal_sweep(model, peak: float = 0.05) -> dict:
    """The periodic sweep along the base direction that excites every mode equally."""
    direction = modal_excitation(model) @ np.ones(6)
    direction = peak * direction / np.abs(direction).max()
    return {axis: AxisExcitation('sweep', float(direction[i]), start_hz=0.0,
                                 end_hz=SWEEP_END_HZ, duration_s=SWEEP_PERIOD_S)
            for i, axis in enumerate(AXES)}


def base_excitation(axes: dict) -> BaseExcitation:
    return BaseExcitation(axes, SAMPLE_RATE_HZ)


def identify_window(model, settings, base_accel, payload_accel, band=ISOLATION_BAND_HZ):
    """Per-mode (corner Hz, damping, eta) from one steady window of whole sweep periods."""
    period = int(round(SWEEP_PERIOD_S * SAMPLE_RATE_HZ))
    f, t = periodic_modal_transmissibility(model, base_accel, payload_accel,
                                           SAMPLE_RATE_HZ, period)
    loop_filter = filter_response(settings.filters(), 2j * math.pi * f)
    found = [identify_mode(f, t[:, i], model.omega[i], model.c_over_k, loop_filter,
                           band_hz=band) for i in range(6)]
    return (np.array([m.corner_hz for m in found]), np.array([m.damping_ratio for m in found]),
            np.array([m.eta for m in found]))


def spread(values) -> float:
    values = np.asarray(values)
    return float((values.max() - values.min()) / values.mean())
