"""The stability gate: the poles of the whole sampled loop, for any realised law. No ROS.

Every law the suite runs (the continuous design discretised, the discrete design, the
decentralized baseline) is a DiscreteLaw run by a DiscreteController. The gate closes that
exact loop (simulate.ClosedLoop: the sampled 6-DOF plant of the model the law was built for,
the controller with its extrapolation of r, the command acting loop_delay_samples later and
held) and looks at its poles.

The base motion is the disturbance: it does not move the poles. A law passes when every pole
decays at least at GATE_DECAY_RATE (0.2/s): |z| <= exp(-rate / fs). The paper's design has
its slowest closed-loop poles near -zeta_a omega_c (eq. 28: 31/s for zeta 1 at 5 Hz); its
1 Hz high-pass adds poles near 1 Hz that decay at about 2/s at a 5 Hz corner.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .controller import DiscreteController
from .mechanism import MechanismModel
from .plant import DiscretePlant
from .simulate import ClosedLoop

__all__ = ['GATE_DECAY_RATE', 'LoopStability', 'loop_stability']

#: The gate's margin: every pole of the sampled loop decays at least this fast, 1/s
#: (|z| <= exp(-rate / fs), a time constant of at most 5 s). A slower pole leaves the loop
#: no room for the model's error (a few % of frequency moves such a pole across |z| = 1),
#: and its transient outlasts any measurement. The discrete design asks more of its own
#: designs (discrete_design.STABILITY_DECAY_RATE, 1/s): that is a design target, this the
#: line below which no law runs.
GATE_DECAY_RATE = 0.2


@dataclasses.dataclass(frozen=True)
class LoopStability:
    """The verdict on one sampled loop.

    radius: the largest |z| of its poles; limit: the largest the margin allows;
    decay_rate: -ln(radius) fs, 1/s (negative: growing); frequency_hz: the oscillation
    frequency of that pole, Hz; sample_rate_hz, loop_delay_samples: the loop judged."""

    radius: float
    limit: float
    decay_rate: float
    frequency_hz: float
    sample_rate_hz: float
    loop_delay_samples: int

    @property
    def stable(self) -> bool:
        return self.radius <= self.limit

    def describe(self) -> str:
        """One line: where the slowest pole is and what the margin asks for."""
        motion = 'grows' if self.decay_rate < 0 else 'decays'
        return (f'the sampled loop at {self.sample_rate_hz:g} Hz with '
                f'{self.loop_delay_samples} extra sample(s) of delay has its slowest pole at '
                f'|z| = {self.radius:.7g} ({self.frequency_hz:.3g} Hz, {motion} at '
                f'{abs(self.decay_rate):.3g}/s; the margin asks for decay at '
                f'{GATE_DECAY_RATE:g}/s or faster)')


def loop_stability(model: MechanismModel, controller: DiscreteController) -> LoopStability:
    """The poles of the sampled loop of `controller` (its law, extrapolation and loop delay)
    on `model` (module docstring)."""
    fs = float(controller.sample_rate_hz)
    delay = controller.loop_delay_samples
    poles = ClosedLoop(DiscretePlant(model, fs), controller, delay).eigenvalues()
    worst = poles[int(np.argmax(np.abs(poles)))]
    radius = float(abs(worst))
    decay = -math.log(radius) * fs if radius > 0 else math.inf
    return LoopStability(radius=radius, limit=math.exp(-GATE_DECAY_RATE / fs),
                         decay_rate=decay,
                         frequency_hz=abs(float(np.angle(worst))) * fs / (2 * math.pi),
                         sample_rate_hz=fs, loop_delay_samples=delay)
