"""Fast exact simulation of discrete linear systems by lifting (blocks of samples at once).

A loop over samples in Python costs microseconds per sample; lifting K samples into one
matrix product makes the cost a few BLAS calls per block, with the same result up to
rounding. Used by the offline simulator and to initialise a controller after a law change.
"""

from __future__ import annotations

import numpy as np

__all__ = ['final_state', 'simulate_lti']


def _lifted(a: np.ndarray, b: np.ndarray, block: int):
    """A^K and [A^(K-1) B, ..., A B, B] for K = block."""
    n, m = b.shape
    powers = [np.eye(n)]
    for _ in range(block):
        powers.append(a @ powers[-1])
    reach = np.hstack([powers[block - 1 - k] @ b for k in range(block)]) if n else \
        np.zeros((0, block * m))
    return powers, reach


def final_state(a, b, inputs, x0, block: int = 64) -> np.ndarray:
    """State after x[k+1] = a x[k] + b u[k] over all rows of `inputs` (N, m), from x0."""
    inputs = np.asarray(inputs, dtype=float)
    x = np.array(x0, dtype=float)
    count = inputs.shape[0]
    if a.shape[0] == 0 or count == 0:
        return x
    whole = count // block
    if whole:
        powers, reach = _lifted(a, b, block)
        driven = reach @ inputs[:whole * block].reshape(whole, -1).T
        a_block = powers[block]
        for k in range(whole):
            x = a_block @ x + driven[:, k]
    for u in inputs[whole * block:]:
        x = a @ x + b @ u
    return x


def simulate_lti(a, b, c, d, inputs, x0=None, block: int = 32):
    """y[k] = c x[k] + d u[k], x[k+1] = a x[k] + b u[k] for k = 0..N-1.

    Args:
        inputs: (N, m) input sequence.
        x0: initial state (zeros when None).

    Returns:
        (outputs (N, p), final state).
    """
    a, b, c, d = (np.asarray(m, dtype=float) for m in (a, b, c, d))
    inputs = np.asarray(inputs, dtype=float)
    n, m, p = a.shape[0], b.shape[1], c.shape[0]
    x = np.zeros(n) if x0 is None else np.array(x0, dtype=float)
    count = inputs.shape[0]
    outputs = np.empty((count, p))
    whole = count // block
    if whole:
        powers, reach = _lifted(a, b, block)
        # Observability stack [C; CA; ...] and the block-Toeplitz map from inputs to outputs.
        observe = np.vstack([c @ powers[k] for k in range(block)])
        markov = [d] + [c @ powers[k] @ b for k in range(block - 1)]
        toeplitz = np.zeros((block * p, block * m))
        for i in range(block):
            for j in range(i + 1):
                toeplitz[i * p:(i + 1) * p, j * m:(j + 1) * m] = markov[i - j]
        u_blocks = inputs[:whole * block].reshape(whole, block * m).T
        driven = reach @ u_blocks
        states = np.empty((n, whole))
        a_block = powers[block]
        for k in range(whole):
            states[:, k] = x
            x = a_block @ x + driven[:, k]
        y_blocks = observe @ states + toeplitz @ u_blocks
        outputs[:whole * block] = y_blocks.T.reshape(whole * block, p)
    for k in range(whole * block, count):
        outputs[k] = c @ x + d @ inputs[k]
        x = a @ x + b @ inputs[k]
    return outputs, x
