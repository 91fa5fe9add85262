"""Base excitation: the disturbance a[n] (N, 6) that shakes the base, sample by sample.

One AxisExcitation per rig-frame axis [x, y, z, rx, ry, rz] of the base motion at the
rig-frame origin; amplitudes in m/s^2 (translation) or rad/s^2 (rotation).

Kinds:
  none    a = 0
  sine    a = A sin(2 pi f t)
  sweep   linear chirp a = A sin(2 pi (f0 t + (f1 - f0) t^2 / (2 T))), repeating every T.
          The paper's Sec. IV disturbance 0.1 sin(2 pi 200 t t) is this with A = 0.1,
          f0 = 0, f1 = 400 Hz, T = 1 s: its instantaneous frequency 400 t sweeps 0 to 400 Hz
          in 1 s (not 0 to 200 Hz, as the text says).
  random  Gaussian noise band-limited by a 4th-order Butterworth band-pass [f0, f1], with
          standard deviation A after the filter (approximately), from a seeded generator:
          the same seed gives the same samples however they are requested.
  step    a = A for t >= t_step, else 0.

Samples are a pure function of the absolute sample index, so a simulator and an offline
run produce the same disturbance.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import scipy.signal

__all__ = ['AXES', 'KINDS', 'AxisExcitation', 'BaseExcitation', 'ExcitationError']

AXES = ('x', 'y', 'z', 'rx', 'ry', 'rz')
KINDS = ('none', 'sine', 'sweep', 'random', 'step')
_RANDOM_CHUNK = 4096


class ExcitationError(ValueError):
    """An excitation setting that cannot be generated; the message names it."""


@dataclasses.dataclass(frozen=True)
class AxisExcitation:
    """The excitation of one axis. Frequencies in Hz, times in s, amplitude in SI."""

    kind: str = 'none'
    amplitude: float = 0.0
    frequency_hz: float = 10.0       # sine
    start_hz: float = 0.0            # sweep start, random band low edge (0: low-pass only)
    end_hz: float = 400.0            # sweep end, random band high edge
    duration_s: float = 1.0          # sweep period
    step_time_s: float = 0.0         # step
    seed: int = 0                    # random

    def check(self, sample_rate_hz: float, axis: str = '') -> None:
        where = f'axis {axis}: ' if axis else ''
        if self.kind not in KINDS:
            raise ExcitationError(f'{where}kind must be one of {list(KINDS)}, got {self.kind!r}')
        values = dataclasses.asdict(self)
        for name in ('amplitude', 'frequency_hz', 'start_hz', 'end_hz', 'duration_s',
                     'step_time_s'):
            if not math.isfinite(values[name]):
                raise ExcitationError(f'{where}{name} must be finite, got {values[name]}')
        nyquist = sample_rate_hz / 2
        if self.kind == 'sine' and not 0 < self.frequency_hz < nyquist:
            raise ExcitationError(f'{where}sine frequency_hz must be in (0, {nyquist:g}) Hz, '
                                  f'got {self.frequency_hz}')
        if self.kind == 'sweep':
            if not (0 <= self.start_hz < nyquist and 0 <= self.end_hz < nyquist):
                raise ExcitationError(f'{where}sweep start_hz and end_hz must be in '
                                      f'[0, {nyquist:g}) Hz')
            if self.duration_s <= 0:
                raise ExcitationError(f'{where}sweep duration_s must be positive')
        if self.kind == 'random' and not 0 <= self.start_hz < self.end_hz < nyquist:
            raise ExcitationError(f'{where}random band needs 0 <= start_hz < end_hz < '
                                  f'{nyquist:g} Hz, got [{self.start_hz}, {self.end_hz}]')


class BaseExcitation:
    """a[n] for all six axes at sample_rate_hz. `samples(start, count)` -> (count, 6)."""

    def __init__(self, axes: dict | None = None, sample_rate_hz: float = 10000.0):
        axes = dict(axes or {})
        unknown = sorted(set(axes) - set(AXES))
        if unknown:
            raise ExcitationError(f'unknown axis {unknown}; axes are {list(AXES)}')
        self.sample_rate_hz = float(sample_rate_hz)
        self.axes = tuple(axes.get(name, AxisExcitation()) for name in AXES)
        for name, axis in zip(AXES, self.axes):
            axis.check(self.sample_rate_hz, name)
        self._random = {i: _RandomStream(axis, self.sample_rate_hz, i)
                        for i, axis in enumerate(self.axes) if axis.kind == 'random'}

    @classmethod
    def paper_sweep(cls, axis: str = 'z', sample_rate_hz: float = 10000.0):
        """The paper's Sec. IV disturbance on one axis: 0.1 sin(2 pi 200 t^2), repeating."""
        return cls({axis: AxisExcitation('sweep', 0.1, start_hz=0.0, end_hz=400.0,
                                         duration_s=1.0)}, sample_rate_hz)

    def samples(self, start: int, count: int) -> np.ndarray:
        n = np.arange(int(start), int(start) + int(count))
        t = n / self.sample_rate_hz
        out = np.zeros((n.size, 6))
        for i, axis in enumerate(self.axes):
            if axis.kind == 'sine':
                out[:, i] = axis.amplitude * np.sin(2 * math.pi * axis.frequency_hz * t)
            elif axis.kind == 'sweep':
                tau = np.mod(t, axis.duration_s)
                rate = (axis.end_hz - axis.start_hz) / axis.duration_s
                out[:, i] = axis.amplitude * np.sin(
                    2 * math.pi * (axis.start_hz * tau + 0.5 * rate * tau ** 2))
            elif axis.kind == 'random':
                out[:, i] = self._random[i].samples(int(start), n.size)
            elif axis.kind == 'step':
                out[:, i] = np.where(t >= axis.step_time_s, axis.amplitude, 0.0)
        return out


class _RandomStream:
    """Seeded band-limited noise, generated in fixed chunks so any request order agrees."""

    def __init__(self, axis: AxisExcitation, sample_rate_hz: float, index: int):
        self._axis = axis
        if axis.start_hz > 0:
            self._sos = scipy.signal.butter(4, [axis.start_hz, axis.end_hz], 'bandpass',
                                            fs=sample_rate_hz, output='sos')
        else:
            self._sos = scipy.signal.butter(4, axis.end_hz, 'lowpass', fs=sample_rate_hz,
                                            output='sos')
        # Scale so that the filtered noise has standard deviation ~ amplitude.
        band = (axis.end_hz - axis.start_hz) / (sample_rate_hz / 2)
        self._gain = axis.amplitude / math.sqrt(max(band, 1e-12))
        self._seed = (int(axis.seed), int(index))
        self._restart()

    def _restart(self):
        self._rng = np.random.default_rng(self._seed)
        self._zi = np.zeros((self._sos.shape[0], 2))
        self._chunks: dict[int, np.ndarray] = {}
        self._next_chunk = 0

    def _chunk(self, k: int) -> np.ndarray:
        if k in self._chunks:
            return self._chunks[k]
        if k < self._next_chunk:           # evicted: regenerate from the start
            self._restart()
        while self._next_chunk <= k:
            white = self._rng.standard_normal(_RANDOM_CHUNK)
            values, self._zi = scipy.signal.sosfilt(self._sos, white, zi=self._zi)
            self._chunks[self._next_chunk] = self._gain * values
            self._chunks.pop(self._next_chunk - 2, None)   # keep two chunks
            self._next_chunk += 1
        return self._chunks[k]

    def samples(self, start: int, count: int) -> np.ndarray:
        out = np.empty(count)
        pos = 0
        while pos < count:
            k, offset = divmod(start + pos, _RANDOM_CHUNK)
            take = min(count - pos, _RANDOM_CHUNK - offset)
            out[pos:pos + take] = self._chunk(k)[offset:offset + take]
            pos += take
        return out
