"""The control law in the form a sampled loop can run (docs/control_law.md, The realisable law).

The paper's law f = -P(s) f_s with P = Psi N Psi^-1 (eq. 17, 20) cannot be sampled: f_s
contains the force the actuators apply, so the loop is algebraic. Substituting f_s = f - r,
with r = k l + c l_dot the passive leg force (eq. 1), resolves it (eq. 10):

    f = Psi G(s) Psi^-1 r,   G_i = L N_i / (1 + L N_i) = 1 - H_i,   H_i = 1 / (1 + L N_i)

where L(s) is the loop's band-limiting filter (high-pass times low-pass, the same for every
channel, applied to N as the paper's rig applies it to the controller). We realise it as

    f = r - Psi y,   y_i = H_i(s) (Psi^-1 r)_i

because H_i ~ 1/(1 + g_P) ~ 1e-3 carries all the design: computing G and then 1 - G would
throw away three digits. The same structure gives the decentralized law (Psi = I, N = g_I/s).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import scipy.linalg
import scipy.signal

from .design import DesignError, ModalGains

__all__ = [
    'FilterSpec',
    'NO_FILTER',
    'ControlLaw',
    'DiscreteLaw',
    'filter_response',
    'loop_gain_tf',
]


@dataclasses.dataclass(frozen=True)
class FilterSpec:
    """Band-limiting filter L(s) of the loop: Butterworth high-pass times low-pass.

    Defaults are the paper's rig (Sec. V): 1 Hz high-pass, 600 Hz low-pass. The high-pass is
    2nd order because that is the least order that keeps a finite loop gain at DC against the
    double integrator of N_i: with it a sensor bias gives a bounded offset instead of a drift
    growing as t^2 (docs/control_law.md, on the high-pass). The low-pass keeps the
    controller away from the flexible-joint resonances above 300 Hz; its phase lag is the
    price, measured in the tests.
    A corner of 0 disables that filter.
    """

    highpass_hz: float = 1.0
    highpass_order: int = 2
    lowpass_hz: float = 600.0
    lowpass_order: int = 2

    def __post_init__(self):
        for name in ('highpass_hz', 'lowpass_hz'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f'{name} must be finite and >= 0 (0 disables), got {value}')
        for name in ('highpass_order', 'lowpass_order'):
            value = getattr(self, name)
            if not (isinstance(value, (int, np.integer)) and 1 <= value <= 8):
                raise ValueError(f'{name} must be an integer from 1 to 8, got {value!r}')
        if self.highpass_hz and self.lowpass_hz and self.highpass_hz >= self.lowpass_hz:
            raise ValueError(f'highpass_hz ({self.highpass_hz}) must be below lowpass_hz '
                             f'({self.lowpass_hz})')


NO_FILTER = FilterSpec(highpass_hz=0.0, lowpass_hz=0.0)


def _corner(f_hz: float, warp_rate_hz: float | None) -> float:
    """Corner in rad/s; pre-warped so that a bilinear transform at warp_rate_hz keeps it."""
    if warp_rate_hz is None:
        return 2.0 * math.pi * f_hz
    if f_hz >= 0.5 * warp_rate_hz:
        raise ValueError(f'filter corner {f_hz} Hz is not below the Nyquist frequency '
                         f'{0.5 * warp_rate_hz} Hz')
    return 2.0 * warp_rate_hz * math.tan(math.pi * f_hz / warp_rate_hz)


def _butter_ba(f_hz: float, order: int, kind: str, warp_rate_hz: float | None):
    """Analog Butterworth (b, a); (1, 1) when the filter is disabled (f_hz == 0)."""
    if f_hz <= 0.0:
        return np.ones(1), np.ones(1)
    return scipy.signal.butter(order, _corner(f_hz, warp_rate_hz), btype=kind, analog=True)


def filter_response(spec: FilterSpec, s) -> np.ndarray:
    """L(s) of the analog filter (no pre-warping)."""
    s = np.asarray(s, dtype=complex)
    response = np.ones(s.shape, dtype=complex)
    for f_hz, order, kind in ((spec.highpass_hz, spec.highpass_order, 'highpass'),
                              (spec.lowpass_hz, spec.lowpass_order, 'lowpass')):
        b, a = _butter_ba(f_hz, order, kind, None)
        response *= np.polyval(b, s) / np.polyval(a, s)
    return response


def loop_gain_tf(spec: FilterSpec, g_p: float, g_i: float, g_ii: float,
                 warp_rate_hz: float | None = None):
    """L(s) N(s) as (numerator, denominator, denominator roots), N = g_P + g_I/s + g_II/s^2.

    The high-pass zeros at s = 0 are cancelled against the integrators of N exactly, so the
    result is minimal: left in, they would be integrators that only rounding errors move.
    The denominator's roots are returned from its factors, more accurate than re-rooting.
    """
    numerator = np.trim_zeros(np.array([g_p, g_i, g_ii], dtype=float), 'b')
    if numerator.size == 0:
        return np.zeros(1), np.ones(1), np.zeros(0)
    s_power = (3 - numerator.size) - 2          # N = numerator(s) s^(trailing zeros) / s^2
    hp_b, hp_a = _butter_ba(spec.highpass_hz, spec.highpass_order, 'highpass', warp_rate_hz)
    if spec.highpass_hz > 0.0:
        s_power += spec.highpass_order          # Butterworth high-pass: k s^n / a(s)
        hp_b = hp_b[:hp_b.size - spec.highpass_order]
    lp_b, lp_a = _butter_ba(spec.lowpass_hz, spec.lowpass_order, 'lowpass', warp_rate_hz)
    num = np.polymul(np.polymul(hp_b, lp_b), numerator)
    den = np.polymul(hp_a, lp_a)
    roots = np.concatenate([np.roots(hp_a), np.roots(lp_a)]).astype(complex)
    if s_power >= 0:
        num = np.polymul(num, np.r_[1.0, np.zeros(s_power)])
    else:
        den = np.polymul(den, np.r_[1.0, np.zeros(-s_power)])
        roots = np.concatenate([roots, np.zeros(-s_power, complex)])
    return num, den, roots


def _sos_state_space(sos: np.ndarray):
    """(A, B, C, D) of a cascade of digital biquads, one 2-state block per section."""
    n = 2 * len(sos)
    a, b, c, d = np.zeros((n, n)), np.zeros((n, 1)), np.zeros((1, n)), np.ones((1, 1))
    # Transposed direct form II of each section, chained: section k's input is section
    # k-1's output, so its state update sees the upstream states through C and D.
    for k, section in enumerate(sos):
        b0, b1, b2 = section[:3] / section[3]
        _, a1, a2 = section[3:] / section[3]
        ak = np.array([[-a1, 1.0], [-a2, 0.0]])
        bk = np.array([[b1 - a1 * b0], [b2 - a2 * b0]])
        ck = np.array([[1.0, 0.0]])
        rows = slice(2 * k, 2 * k + 2)
        # x_k[n+1] = ak x_k + bk u_k,  u_k = c x + d u (the upstream output)
        a[rows, :] = bk @ c
        a[rows, rows] += ak
        b[rows] = bk @ d
        c = b0 * c
        c[:, rows] += ck
        d = b0 * d
    return a, b, c, d


@dataclasses.dataclass(frozen=True)
class ControlLaw:
    """f = r - Psi y, y_i = H_i(s) (Psi^-1 r)_i: a law in continuous time.

    Attributes:
        psi: (6, 6) leg-from-mode transform (identity for the decentralized law).
        psi_inv: its inverse.
        gains: the modal sub-controllers N_i.
        filters: the band-limiting L(s).
        active: False for the off mode (f = 0).
    """

    psi: np.ndarray
    psi_inv: np.ndarray
    gains: ModalGains
    filters: FilterSpec = FilterSpec()
    active: bool = True

    @classmethod
    def isotropic(cls, model, gains: ModalGains, filters: FilterSpec = FilterSpec()):
        """The paper's law for a MechanismModel (eq. 20)."""
        return cls(psi=model.Psi, psi_inv=model.psi_inverse(), gains=gains, filters=filters)

    @classmethod
    def decentralized(cls, gains: ModalGains, filters: FilterSpec = FilterSpec()):
        """The same H in every leg (eq. 9): Psi = I."""
        return cls(psi=np.eye(6), psi_inv=np.eye(6), gains=gains, filters=filters)

    @classmethod
    def off(cls):
        return cls(psi=np.eye(6), psi_inv=np.eye(6),
                   gains=ModalGains(np.zeros(6), np.zeros(6), np.zeros(6)),
                   filters=NO_FILTER, active=False)

    def mode_zpk(self, i: int, warp_rate_hz: float | None = None):
        """Continuous zeros, poles and gain of H_i(s) = 1 / (1 + L(s) N_i(s))."""
        num, den, den_roots = loop_gain_tf(self.filters, float(self.gains.g_P[i]),
                                           float(self.gains.g_I[i]),
                                           float(self.gains.g_II[i]), warp_rate_hz)
        total = np.polyadd(den, num)
        return den_roots, np.roots(total).astype(complex), den[0] / total[0]

    def closed_loop_poles(self, omega, c_over_k: float) -> np.ndarray:
        """Continuous closed-loop poles of every mode: (1 + L N_i) s^2 + (1 + c/k s) w_i^2 = 0.

        Returns an array (modes, order); the loop is stable when every real part is < 0.
        """
        poles = []
        for i, w in enumerate(np.asarray(omega, dtype=float)):
            num, den, _ = loop_gain_tf(self.filters, float(self.gains.g_P[i]),
                                       float(self.gains.g_I[i]), float(self.gains.g_II[i]))
            characteristic = np.polyadd(np.polymul(np.polyadd(den, num), [1.0, 0.0, 0.0]),
                                        np.polymul(den, [c_over_k * w * w, w * w]))
            poles.append(np.roots(characteristic))
        return np.array(poles)

    def leg_response(self, s) -> np.ndarray:
        """G(s) in leg space, (..., 6, 6): f = G(s) r."""
        s = np.asarray(s, dtype=complex)
        if not self.active:
            return np.zeros(s.shape + (6, 6), dtype=complex)
        loop = filter_response(self.filters, s)[..., None] * self.gains.controller(s)
        modal = 1.0 - 1.0 / (1.0 + loop)
        return np.einsum('ij,...j,jk->...ik', self.psi, modal, self.psi_inv)

    def mode_block(self, i: int, sample_rate_hz: float):
        """(A, B, C, D) of the digital H_i(z): the bilinear transform of H_i(s) with the filter
        corners pre-warped, as a cascade of biquads (one input, one output).

        Raises:
            DesignError: H_i(s) has a pole in the right half plane.
        """
        zeros, poles, gain = self.mode_zpk(i, sample_rate_hz)
        if np.any(poles.real >= 0.0):
            raise DesignError(f'the sub-controller of mode {i + 1} is unstable with these '
                              'filters (a pole of 1/(1 + L N) in the right half plane)')
        zd, pd, kd = scipy.signal.bilinear_zpk(zeros, poles, gain, sample_rate_hz)
        return _sos_state_space(scipy.signal.zpk2sos(zd, pd, kd, pairing='nearest'))

    def discretize(self, sample_rate_hz: float) -> 'DiscreteLaw':
        """Bilinear (Tustin) discretisation, filter corners pre-warped to their digital spec."""
        if not (math.isfinite(sample_rate_hz) and sample_rate_hz > 0.0):
            raise ValueError(f'sample rate must be positive, got {sample_rate_hz}')
        if not self.active:
            return DiscreteLaw.off(sample_rate_hz)
        blocks = [self.mode_block(i, sample_rate_hz) for i in range(6)]
        a = scipy.linalg.block_diag(*[blk[0] for blk in blocks])
        b = scipy.linalg.block_diag(*[blk[1] for blk in blocks])
        c = scipy.linalg.block_diag(*[blk[2] for blk in blocks])
        d = np.diag([blk[3][0, 0] for blk in blocks])
        # Fold Psi^-1 in and Psi out: f = r - Psi (C x + D Psi^-1 r).
        return DiscreteLaw(a=a, b=b @ self.psi_inv, c=-self.psi @ c,
                           d=np.eye(6) - self.psi @ d @ self.psi_inv,
                           sample_rate_hz=sample_rate_hz)


@dataclasses.dataclass(frozen=True)
class DiscreteLaw:
    """x[n+1] = a x[n] + B u[n];  f[n] = c x[n] + D u[n]: the law as the loop runs it.

    The input u is r[n] (6, N), then, where the law has them, the base plate's six-axis
    acceleration a_b[n] (b_base, d_base: SensorFrame.base_accel, m/s^2 and rad/s^2, the
    interval mean) and the force command sent at the previous sample f_sent[n-1] (b_sent,
    d_sent, N: after the force limit, a fade or ramp, an injection). The discrete design's
    predictors need them: the base acceleration to predict the passive force, the sent
    commands to drive their model of the mechanism with what the actuators really got."""

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    d: np.ndarray
    sample_rate_hz: float
    b_base: np.ndarray | None = None
    d_base: np.ndarray | None = None
    b_sent: np.ndarray | None = None
    d_sent: np.ndarray | None = None

    @classmethod
    def off(cls, sample_rate_hz: float):
        return cls(a=np.zeros((0, 0)), b=np.zeros((0, 6)), c=np.zeros((6, 0)),
                   d=np.zeros((6, 6)), sample_rate_hz=sample_rate_hz)

    @property
    def states(self) -> int:
        return self.a.shape[0]

    @property
    def uses_base_accel(self) -> bool:
        """True when the law takes the base acceleration beside r."""
        return self.b_base is not None

    @property
    def uses_sent_command(self) -> bool:
        """True when the law takes the previous sample's sent command."""
        return self.b_sent is not None

    def input_matrices(self):
        """(B, D) for the input u = [r, a_b (if used), f_sent[n-1] (if used)]."""
        bs, ds = [self.b], [self.d]
        if self.uses_base_accel:
            bs.append(self.b_base)
            ds.append(self.d_base)
        if self.uses_sent_command:
            bs.append(self.b_sent)
            ds.append(self.d_sent)
        return np.hstack(bs), np.hstack(ds)

    def step_matrix(self) -> np.ndarray:
        """[[a, B], [c, D]]: one product gives the next state and the output."""
        b, d = self.input_matrices()
        return np.block([[self.a, b], [self.c, d]])

    def response(self, z) -> np.ndarray:
        """Transfer matrix from r to f at z, shape z.shape + (6, 6): c (zI - a)^-1 b + d,
        with the law's own output as its sent command where it takes one (no limit, no
        fade), and no base acceleration."""
        z = np.asarray(z, dtype=complex)
        n = self.states
        out = np.empty(z.shape + (6, 6), dtype=complex)
        for index, zk in np.ndenumerate(z):
            if n == 0:
                out[index] = self.d
                continue
            resolvent = np.linalg.solve(zk * np.eye(n) - self.a,
                                        np.hstack([self.b] + ([self.b_sent]
                                                              if self.uses_sent_command
                                                              else [])))
            from_r = self.c @ resolvent[:, :6] + self.d
            if self.uses_sent_command:
                from_sent = (self.c @ resolvent[:, 6:] + self.d_sent) / zk
                from_r = np.linalg.solve(np.eye(6) - from_sent, from_r)
            out[index] = from_r
        return out
