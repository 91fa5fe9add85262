"""One ~/identify_payload run of the controller node, without ROS: the injection's progress,
the fit in a worker thread (seconds of numpy that must not stop the loop), the outcome.

The node starts a run after fading the law out and handing the injection to the controller
(DiscreteController.inject), polls it from a timer, and applies the payload it estimates
(core/payload_estimate.py) through set_payload's validation, or, when the payload is
refused, the identified modes themselves (all the law needs).
"""

from __future__ import annotations

import threading
import time

from .core.modal_identification import IdentificationError
from .core.payload_estimate import identify_modes_and_payload

__all__ = ['IdentificationRun']


class IdentificationRun:
    """States: injecting -> fitting -> fitted, or refused (message says why); the node then
    sets applied / estimated, or refused if neither the payload nor the modes can be used.
    A fitted run may carry modes without a payload (payload None, payload_refusal why).

    Args:
        model: the MechanismModel whose geometry and leg stiffness the estimate uses.
        sample_rate_hz, band_hz: the record's rate and the excited band, Hz.
        samples: how many samples the injection lasts.
        held_samples: the supervisor's held-sample count at the start (a hold during the
            injection breaks the record: the run is refused).
        timeout_s: wall time the injection may take before the run is given up.
    """

    def __init__(self, model, sample_rate_hz: float, band_hz, samples: int, held_samples: int,
                 timeout_s: float, estimate_only: bool = False, output_file: str = ''):
        self.model = model
        self.sample_rate_hz = float(sample_rate_hz)
        self.band_hz = tuple(band_hz)
        self.samples = int(samples)
        self.held_at_start = int(held_samples)
        self.deadline = time.monotonic() + float(timeout_s)
        self.estimate_only = bool(estimate_only)
        self.output_file = str(output_file)
        self.state = 'injecting'
        self.message = f'injecting {self.samples} samples of random force'
        self.identified = None
        self.payload = None            # None with identified modes: the estimate was refused
        self.payload_refusal = ''      # why the payload was refused ('' when it passed)
        self.base_measured = False     # the fit had the base accelerations (a moving floor)
        self.law_restored = False
        self._worker = None
        self._outcome = None

    @property
    def finished(self) -> bool:
        return self.state in ('applied', 'estimated', 'refused')

    def refuse(self, reason: str) -> None:
        self.state, self.message = 'refused', reason

    def poll(self, controller, held_samples: int) -> None:
        """Advance: the injection finished or was broken; the fit finished."""
        if self.state == 'injecting':
            if controller.injection_interrupted:
                self.refuse('interrupted: the controller restarted (a fault or a resume) '
                            'during the injection; old payload kept')
            elif held_samples > self.held_at_start:
                self.refuse(f'interrupted: {held_samples - self.held_at_start} samples were '
                            'held (missing or invalid sensors) during the injection, so the '
                            'record has gaps; old payload kept')
            elif controller.injection_record() is not None:
                applied, sensed, base = controller.injection_record()
                self.state, self.message = 'fitting', 'fitting the leg-space modes'
                self.base_measured = base is not None
                self._worker = threading.Thread(target=self._fit, args=(applied, sensed, base),
                                                name='identify_payload', daemon=True)
                self._worker.start()
            elif time.monotonic() > self.deadline:
                self.refuse('timed out: the injection did not finish (samples stopped '
                            'arriving?); old payload kept')
        elif self.state == 'fitting' and not self._worker.is_alive():
            error, identified, payload, refusal = self._outcome
            if error is not None:
                self.refuse(f'{error}; old payload kept')
                return
            self.identified, self.payload, self.payload_refusal = identified, payload, refusal
            self.state = 'fitted'
            modes = 'modes ' + ', '.join(f'{f:.2f}' for f in
                                         identified.natural_frequencies_hz) + ' Hz' + (
                ' (base accelerations measured)' if self.base_measured else '')
            if payload is None:
                self.message = f'{modes}; payload estimate refused: {refusal}'
            else:
                self.message = (f'{modes}; mass {payload.mass:.4g} +- {payload.mass_std:.2g} '
                                'kg, centre of mass ['
                                + ', '.join(f'{v * 1e3:.2f}' for v in payload.center_of_mass)
                                + '] mm')

    def _fit(self, applied, sensed, base=None) -> None:
        try:
            self._outcome = (None, *identify_modes_and_payload(
                applied, sensed, self.sample_rate_hz, self.model, self.band_hz,
                base_accel=base))
        except IdentificationError as error:
            self._outcome = (error, None, None, '')
        except Exception as error:       # noqa: BLE001 - a worker must report, not vanish
            self._outcome = (f'the fit failed: {type(error).__name__}: {error}', None, None,
                             '')
