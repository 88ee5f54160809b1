"""Kernels and the block kernel matrices K, k*, K^ and K_ of KMP.

A scalar kernel is any callable ``k(a (P,), b (Q,)) -> (P, Q)``. The block kernel of an
O-dimensional output is ``k(s_i, s_j) I_O`` (paper Sec. III-B, below Eq. 15). With
``with_velocity=True`` each output is ``[eta; d eta/ds]`` (2 O) and the block between inputs
a and b is the derivative kernel of Huang et al. (KMP, IJRR 2019)::

    [[ k(a,b) I_O,        dk/db(a,b) I_O     ],
     [ dk/da(a,b) I_O,    d2k/da db(a,b) I_O ]]

which is exact for eta(s) = Theta(s)^T w with Theta = [phi(s), phi'(s)] (no finite
differences). A kernel used with velocities must provide ``d_a``, ``d_b`` and ``d_ab`` with
the same signature as ``__call__``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SquaredExponential:
    """k(a, b) = exp(-l (a - b)^2), the paper's kernel (Sec. III-C, l = 2)."""

    l: float = 2.0

    def __post_init__(self):
        if not (np.isfinite(self.l) and self.l > 0):
            raise ValueError(f"l: kernel length parameter must be finite and > 0, got {self.l}")

    def __call__(self, a, b):
        d = np.subtract.outer(np.asarray(a, float), np.asarray(b, float))
        return np.exp(-self.l * d * d)

    def d_a(self, a, b):
        """dk/da."""
        d = np.subtract.outer(np.asarray(a, float), np.asarray(b, float))
        return -2.0 * self.l * d * np.exp(-self.l * d * d)

    def d_b(self, a, b):
        """dk/db."""
        d = np.subtract.outer(np.asarray(a, float), np.asarray(b, float))
        return 2.0 * self.l * d * np.exp(-self.l * d * d)

    def d_ab(self, a, b):
        """d^2 k / (da db)."""
        d = np.subtract.outer(np.asarray(a, float), np.asarray(b, float))
        return (2.0 * self.l - 4.0 * self.l ** 2 * d * d) * np.exp(-self.l * d * d)


def supports_velocity(kernel) -> bool:
    return all(callable(getattr(kernel, name, None)) for name in ("d_a", "d_b", "d_ab"))


def _scalar(kernel, fn, a, b) -> np.ndarray:
    out = np.asarray(fn(a, b), dtype=float)
    if out.shape != (len(a), len(b)):
        raise ValueError(f"kernel: {getattr(fn, '__name__', 'kernel')}(a, b) must return shape "
                         f"({len(a)}, {len(b)}), got {out.shape}")
    return out


def block_kernel(kernel, a, b, n_out: int, with_velocity: bool = False) -> np.ndarray:
    """Block kernel matrix between inputs ``a`` (P,) and ``b`` (Q,).

    Rows/columns are point-major: index ``p * D + d`` with D = n_out, or D = 2 n_out with
    velocity (position block first, then velocity). Shape (P D, Q D).
    """
    a = np.atleast_1d(np.asarray(a, float))
    b = np.atleast_1d(np.asarray(b, float))
    eye = np.eye(n_out)
    if not with_velocity:
        return np.kron(_scalar(kernel, kernel, a, b), eye)
    if not supports_velocity(kernel):
        raise ValueError("kernel: with_velocity=True needs a kernel with d_a, d_b and d_ab")
    k00 = _scalar(kernel, kernel, a, b)
    k01 = _scalar(kernel, kernel.d_b, a, b)
    k10 = _scalar(kernel, kernel.d_a, a, b)
    k11 = _scalar(kernel, kernel.d_ab, a, b)
    pairs = np.empty((len(a), 2, len(b), 2))
    pairs[:, 0, :, 0] = k00
    pairs[:, 0, :, 1] = k01
    pairs[:, 1, :, 0] = k10
    pairs[:, 1, :, 1] = k11
    return np.kron(pairs.reshape(2 * len(a), 2 * len(b)), eye)
