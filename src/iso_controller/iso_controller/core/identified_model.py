"""Identification files: the identified modes written to JSON, and read back as a model the
controller builds its law from instead of the rig file's Psi and frequencies.

A file (docs/identification.md) is one JSON object; the controller needs only
``natural_frequencies_hz`` (6, ascending, Hz) and ``psi`` (6 x 6, rows legs, mass-normalised,
eq. 20). The rest says where the numbers came from and how good they are: ``*_std``, the
damping, the payload estimate, coherence, the record.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from .mechanism import MechanismModel
from .rig import MAX_JACOBIAN_CONDITION

__all__ = ['FORMAT', 'IdentificationFileError', 'IdentifiedMechanismModel',
           'identification_document', 'identified_mechanism_model', 'load_identification',
           'save_identification', 'validate_identification']

#: The `format` key of an identification file.
FORMAT = 'iso_identification/1'
#: A mass-normalised psi_i has |psi_i|^2 = w_i^2 / k (Psi^T Psi = Omega^2 / k); a column
#: outside this factor of it is not mass-normalised for these legs (units, wrong rig).
NORMALISATION_TOLERANCE = 2.0


class IdentificationFileError(ValueError):
    """An identification file that cannot give the controller a model; names the field."""


@dataclasses.dataclass(frozen=True)
class IdentifiedMechanismModel(MechanismModel):
    """A MechanismModel whose modes (omega, Psi, Phi = J^-1 Psi) were measured.

    The geometry (J, T) and the leg k and c are the rig file's; M, K and D stay the rig
    file's too (nothing in the law uses them). `source` names where the modes came from.
    """

    source: str = ''

    def psi_inverse(self) -> np.ndarray:
        # A measured Psi is not exactly k-orthogonal (Psi^T Psi = Omega^2 / k), so invert it.
        return np.linalg.inv(self.Psi)


def identified_mechanism_model(model: MechanismModel, natural_frequencies_hz, psi,
                               source: str = '') -> IdentifiedMechanismModel:
    """The rig file's model with its modes replaced by identified ones (validated)."""
    frequencies, psi = validate_identification(natural_frequencies_hz, psi, model)
    fields = {f.name: getattr(model, f.name) for f in dataclasses.fields(MechanismModel)}
    fields.update(omega=2 * np.pi * frequencies, Psi=psi, Phi=np.linalg.solve(model.J, psi))
    return IdentifiedMechanismModel(**fields, source=str(source))


def validate_identification(natural_frequencies_hz, psi, model: MechanismModel | None = None):
    """Check identified modes; return (frequencies (6,), psi (6, 6)) as float arrays.

    Raises:
        IdentificationFileError: naming the field and the fix.
    """
    try:
        frequencies = np.array(natural_frequencies_hz, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise IdentificationFileError("'natural_frequencies_hz' must be six numbers in Hz") \
            from None
    if frequencies.shape != (6,) or not np.all(np.isfinite(frequencies)) \
            or np.any(frequencies <= 0):
        raise IdentificationFileError(
            f"'natural_frequencies_hz' must be six positive finite numbers in Hz, got "
            f'{np.asarray(natural_frequencies_hz).tolist()}')
    if np.any(np.diff(frequencies) < 0):
        raise IdentificationFileError("'natural_frequencies_hz' must be ascending, with the "
                                      "columns of 'psi' in the same order")
    try:
        psi = np.array(psi, dtype=float)
    except (TypeError, ValueError):
        raise IdentificationFileError("'psi' must be a 6 x 6 array of numbers") from None
    if psi.shape != (6, 6) or not np.all(np.isfinite(psi)):
        raise IdentificationFileError(f"'psi' must be a finite 6 x 6 array (rows legs, "
                                      f'columns modes), got shape {psi.shape}')
    condition = np.linalg.cond(psi)
    if not condition < MAX_JACOBIAN_CONDITION:
        raise IdentificationFileError(
            f"'psi' is singular or badly conditioned (cond = {condition:.3g}): two modes have "
            'the same shape; identify again')
    if model is not None:
        share = np.sum(psi ** 2, axis=0) * model.rig.stiffness / (2 * np.pi * frequencies) ** 2
        bad = np.flatnonzero((share > NORMALISATION_TOLERANCE)
                             | (share < 1.0 / NORMALISATION_TOLERANCE))
        if bad.size:
            raise IdentificationFileError(
                f"'psi' column(s) {(bad + 1).tolist()} are not mass-normalised for this rig's "
                f'leg stiffness ({model.rig.stiffness:.4g} N/m): k |psi_i|^2 / w_i^2 = '
                f'{np.round(share[bad], 3).tolist()}, expected about 1; was the file made '
                'on this rig?')
    return frequencies, psi


def _plain(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def identification_document(identified, payload=None, rig_name: str = '',
                            payload_refusal: str = '') -> dict:
    """The file's content: a LegModalModel and optionally a PayloadEstimate, as plain data.

    `passed` says which parts passed their checks: the modes always (a file is written only
    for modes that passed), the payload when it is there; `payload_refusal` says why not."""
    doc = {
        'format': FORMAT,
        'rig': rig_name,
        'natural_frequencies_hz': identified.natural_frequencies_hz,
        'natural_frequencies_hz_std': identified.natural_frequencies_hz_std,
        'damping_ratios': identified.damping_ratios,
        'damping_ratios_std': identified.damping_ratios_std,
        'psi': identified.psi,
        'psi_std': identified.psi_std,
        'mode_groups': list(identified.mode_groups),
        'coherence': identified.coherence,
        'band_coherence': identified.band_coherence,
        'relative_residual': identified.relative_residual,
        'sample_rate_hz': identified.sample_rate_hz,
        'duration_s': identified.duration_s,
        'band_hz': list(identified.band_hz),
    }
    doc['passed'] = {'modes': True, 'payload': payload is not None}
    if payload is not None:
        doc.update(payload.as_dict())
    elif payload_refusal:
        doc['payload_refusal'] = str(payload_refusal)
    return {key: _plain(value) for key, value in doc.items()}


def save_identification(path, document: dict) -> Path:
    """Write an identification document as JSON (NaN written as null)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({k: _plain(v) for k, v in document.items()}, indent=1) + '\n')
    return path


def load_identification(path, model: MechanismModel | None = None) -> dict:
    """Read an identification file; its frequencies and psi validated (against `model`'s
    leg stiffness if given) and returned as arrays under the same keys.

    Raises:
        IdentificationFileError: the file is missing, not JSON, not this format, or its
            modes are unusable; the message names the file and the field.
    """
    path = Path(path)
    try:
        document = json.loads(path.read_text())
    except OSError as error:
        raise IdentificationFileError(f'cannot read identification file {path}: '
                                      f'{error.strerror or error}') from None
    except json.JSONDecodeError as error:
        raise IdentificationFileError(f'identification file {path} is not valid JSON: '
                                      f'{error}') from None
    if not isinstance(document, dict):
        raise IdentificationFileError(f'identification file {path} must hold a JSON object')
    if document.get('format') != FORMAT:
        raise IdentificationFileError(
            f"identification file {path}: 'format' is {document.get('format')!r}, expected "
            f"{FORMAT!r} (written by iso_demo --runs identification or identify_payload)")
    for key in ('natural_frequencies_hz', 'psi'):
        if key not in document:
            raise IdentificationFileError(f"identification file {path}: '{key}' is missing")
    try:
        frequencies, psi = validate_identification(document['natural_frequencies_hz'],
                                                   document['psi'], model)
    except IdentificationFileError as error:
        raise IdentificationFileError(f'identification file {path}: {error}') from None
    return {**document, 'natural_frequencies_hz': frequencies, 'psi': psi}
