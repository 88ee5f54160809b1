"""Kernels and the block kernel matrices K, k*, K^ and K_ of KMP.

A scalar kernel is any callable ``k(a, b) -> (P, Q)`` for inputs ``a`` (P,) and ``b`` (Q,),
or (P, I) and (Q, I) for vector inputs. The block kernel of an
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

from kgrl_drake.kmp.errors import NonFiniteError, ShapeError


@dataclass(frozen=True, eq=False)
class SquaredExponential:
    """k(a, b) = exp(-l ||a - b||^2), the paper's kernel (Sec. III-C, l = 2).

    Inputs are scalars (arrays (P,)) or vectors (arrays (P, I)). ``l`` is one number, or
    for vector inputs one length parameter per input dimension, shape (I,):
    k(a, b) = exp(-sum_i l_i (a_i - b_i)^2). The derivatives ``d_a``, ``d_b``, ``d_ab``
    (used by ``with_velocity`` and by derivative constraints) are those of a scalar input.
    """

    l: float | tuple = 2.0

    def __post_init__(self):
        try:
            arr = np.asarray(self.l, dtype=float)
        except (TypeError, ValueError):  # SquaredExponential("a") was float()'s own error
            raise ValueError(f"l: kernel length parameter must be a number or an (I,) array "
                             f"of numbers, got {self.l!r}") from None
        if arr.ndim > 1 or arr.size == 0:
            raise ValueError(f"l: kernel length parameter must be a number or an (I,) "
                             f"array, got shape {arr.shape}")
        if not (np.all(np.isfinite(arr)) and np.all(arr > 0)):
            raise ValueError(f"l: kernel length parameter must be finite and > 0, got {self.l}")
        object.__setattr__(self, "l", float(arr) if arr.ndim == 0 else
                           tuple(float(v) for v in arr))

    @property
    def per_dimension(self) -> bool:
        """True when ``l`` holds one value per input dimension."""
        return isinstance(self.l, tuple)

    @property
    def input_dim(self) -> int | None:
        """I for a per-dimension ``l``, else None (any input size)."""
        return len(self.l) if self.per_dimension else None

    def __eq__(self, other):
        return type(other) is type(self) and self.l == other.l

    def __hash__(self):
        return hash((type(self), self.l))

    def __call__(self, a, b):
        a, b = np.asarray(a, float), np.asarray(b, float)
        if a.ndim == 2 or b.ndim == 2:
            return np.exp(self._vector_exponent(a, b))
        if self.per_dimension and len(self.l) != 1:
            raise ValueError(f"l: {len(self.l)} length parameters need inputs of shape "
                             f"(P, {len(self.l)}), got scalar inputs")
        d = np.subtract.outer(a, b)
        l = self.l if not self.per_dimension else self.l[0]
        return np.exp(-l * d * d)

    def _vector_exponent(self, a, b):
        """-sum_i l_i (a_i - b_i)^2 for a (P, I), b (Q, I): (P, Q). For I = 1 and one l
        this is the same floating-point expression as the scalar path."""
        if a.ndim != 2 or b.ndim != 2 or a.shape[1] != b.shape[1]:
            raise ValueError(f"s: kernel inputs must both be (P, I) with the same I, got "
                             f"{a.shape} and {b.shape}")
        l = np.asarray(self.l, float)
        if l.ndim and len(l) != a.shape[1]:
            raise ValueError(f"l: {len(l)} length parameters for {a.shape[1]}-D inputs")
        l = np.broadcast_to(l, (a.shape[1],))
        out = None
        for i in range(a.shape[1]):          # one (P, Q) term per dimension, no (P, Q, I)
            d = np.subtract.outer(a[:, i], b[:, i])
            term = -l[i] * d * d
            out = term if out is None else np.add(out, term, out=out)
        return out

    def _scalar_l(self, name):
        if self.per_dimension:
            if len(self.l) != 1:
                raise ValueError(f"kernel: {name} is defined for a scalar input only")
            return self.l[0]
        return self.l

    def _scalar_d(self, a, b, name):
        a, b = np.asarray(a, float), np.asarray(b, float)
        if a.ndim == 2 or b.ndim == 2:
            if a.shape[-1:] != (1,) or b.shape[-1:] != (1,):
                raise ValueError(f"kernel: {name} is defined for a scalar input only, got "
                                 f"inputs of shape {a.shape} and {b.shape}")
            a, b = a.reshape(-1), b.reshape(-1)
        return np.subtract.outer(a, b), self._scalar_l(name)

    def d_a(self, a, b):
        """dk/da (scalar input)."""
        d, l = self._scalar_d(a, b, "d_a")
        return -2.0 * l * d * np.exp(-l * d * d)

    def d_b(self, a, b):
        """dk/db (scalar input)."""
        d, l = self._scalar_d(a, b, "d_b")
        return 2.0 * l * d * np.exp(-l * d * d)

    def d_ab(self, a, b):
        """d^2 k / (da db) (scalar input)."""
        d, l = self._scalar_d(a, b, "d_ab")
        return (2.0 * l - 4.0 * l ** 2 * d * d) * np.exp(-l * d * d)


def supports_velocity(kernel) -> bool:
    return all(callable(getattr(kernel, name, None)) for name in ("d_a", "d_b", "d_ab"))


def kernel_values(fn, a, b) -> np.ndarray:
    """``fn(a, b)`` as a float (len(a), len(b)) array, checked: a user's kernel that returns
    another shape, NaN or inf is refused here, naming the kernel, rather than deep in a
    factorisation or the QP."""
    out = np.asarray(fn(a, b), dtype=float)
    name = getattr(fn, "__name__", "kernel")
    if out.shape != (len(a), len(b)):
        raise ShapeError("kernel", f"{name}(a, b) must return shape ({len(a)}, {len(b)}), "
                                   f"got {out.shape}")
    if not np.all(np.isfinite(out)):
        bad = np.argwhere(~np.isfinite(out))[0]
        raise NonFiniteError("kernel", f"{name}(a, b) returned {out[tuple(bad)]} at "
                                       f"a[{bad[0]}], b[{bad[1]}]")
    return out


def block_kernel(kernel, a, b, n_out: int, with_velocity: bool = False) -> np.ndarray:
    """Block kernel matrix between inputs ``a`` (P,) and ``b`` (Q,), or (P, I) and (Q, I).

    Rows/columns are point-major: index ``p * D + d`` with D = n_out, or D = 2 n_out with
    velocity (position block first, then velocity). Shape (P D, Q D).
    """
    a = np.atleast_1d(np.asarray(a, float))
    b = np.atleast_1d(np.asarray(b, float))
    eye = np.eye(n_out)
    if not with_velocity:
        return np.kron(kernel_values(kernel, a, b), eye)
    if not supports_velocity(kernel):
        raise ValueError("kernel: with_velocity=True needs a kernel with d_a, d_b and d_ab")
    k00 = kernel_values(kernel, a, b)
    k01 = kernel_values(kernel.d_b, a, b)
    k10 = kernel_values(kernel.d_a, a, b)
    k11 = kernel_values(kernel.d_ab, a, b)
    pairs = np.empty((len(a), 2, len(b), 2))
    pairs[:, 0, :, 0] = k00
    pairs[:, 0, :, 1] = k01
    pairs[:, 1, :, 0] = k10
    pairs[:, 1, :, 1] = k11
    return np.kron(pairs.reshape(2 * len(a), 2 * len(b)), eye)
