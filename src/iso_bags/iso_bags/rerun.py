"""Offline re-run of a recorded sensor stream through the controller core (no ROS).

The controller node computes command n from sensor sample n with
``DiscreteController.step(leg_force)``, in the order the samples arrive, from reset; this
does the same on the bag's SensorFrame messages in bag order, so a re-run with the recorded
settings reproduces the recorded commands to rounding.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from iso_controller.core.settings import ControllerSettings, start_controller

from .arrays import ActuatorCommands, SensorFrames

__all__ = ['RerunResult', 'CommandDifference', 'rerun_controller', 'compare_commands']


@dataclasses.dataclass
class RerunResult:
    """Commands of the re-run: sample_index (N,), stamps_ns (N,), force (N, 6) N."""

    sample_index: np.ndarray
    stamps_ns: np.ndarray
    bag_time_ns: np.ndarray
    force: np.ndarray


@dataclasses.dataclass
class CommandDifference:
    """Re-run against recorded commands, matched by sample index.

    max_abs_n: largest |difference|, N; relative: max_abs_n / max |recorded| (dimensionless;
    max_abs_n itself if every recorded force is zero); rms_per_leg_n: rms difference per
    leg, N; matched / only_rerun / only_recorded: sample counts.
    """

    matched: int
    only_rerun: int
    only_recorded: int
    max_abs_n: float
    relative: float
    rms_per_leg_n: list

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def rerun_controller(frames: SensorFrames, model, settings: ControllerSettings,
                     use_applied_force: bool = True) -> RerunResult:
    """Feed the frames sample by sample through a controller started as the node starts it
    (settings.start_controller). A sample recorded twice (a lockstep resend) is run once, as
    the node answers a resend without stepping; r uses the frames' applied_force."""
    controller = start_controller(model, settings)
    _, first = np.unique(frames.sample_index, return_index=True)
    order = np.sort(first)
    force = np.empty((order.size, 6))
    for k, n in enumerate(order):
        applied = frames.applied_force[n] if use_applied_force else None
        force[k] = controller.step(frames.leg_force[n], applied, frames.base_accel[n])
    return RerunResult(frames.sample_index[order].copy(), frames.stamps_ns[order].copy(),
                       frames.bag_time_ns[order].copy(), force)


def compare_commands(rerun: RerunResult, recorded: ActuatorCommands) -> CommandDifference:
    """Difference of the re-run commands to the recorded ones (see CommandDifference)."""
    ours = {int(i): k for k, i in enumerate(rerun.sample_index)}
    theirs = {int(i): k for k, i in enumerate(recorded.sample_index)}
    common = sorted(set(ours) & set(theirs))
    if not common:
        return CommandDifference(0, len(ours), len(theirs), float('nan'), float('nan'),
                                 [float('nan')] * 6)
    a = rerun.force[[ours[i] for i in common]]
    b = recorded.force[[theirs[i] for i in common]]
    diff = a - b
    max_abs = float(np.max(np.abs(diff)))
    scale = float(np.max(np.abs(b)))
    return CommandDifference(
        matched=len(common), only_rerun=len(set(ours) - set(theirs)),
        only_recorded=len(set(theirs) - set(ours)), max_abs_n=max_abs,
        relative=max_abs / scale if scale > 0 else max_abs,
        rms_per_leg_n=[float(v) for v in np.sqrt(np.mean(diff ** 2, axis=0))])
