"""A fast exact solver for the LC-NS-KMP dual QP (paper Eq. 16, minimisation form):

    minimise  1/2 alpha^T Q alpha + q^T alpha     subject to  alpha >= 0,

with Q = G^T (K A Sigma) G symmetric positive semi-definite and q = G^T m - C
(:mod:`kgrl_drake.kmp.qp`). The gradient Q alpha + q is the vector of constraint residuals
g_{n,f}^T eta(s_n) - c_{n,f} at the reference points, so the KKT conditions

    alpha >= 0,   Q alpha + q >= 0,   alpha_i (Q alpha + q)_i = 0

say "every constraint holds, and only the active ones push". ``active`` below always means
that: the constraints with alpha_i > 0.

Why a dedicated solver: inside the receding-horizon stepper (Algorithm 1, steps 8-12) Q is
fixed per window and only q moves with xi, and usually 0-2 of the N*F constraints are
active. A Lawson-Hanson style primal active-set method then needs a handful of tiny
Cholesky solves, where a general-purpose solver (OSQP, Clarabel) pays its setup every call.

Method (:func:`solve_nnqp`):

1. Fast exit: ``q >= 0`` means alpha = 0 already satisfies KKT (no constraint binds).
2. Warm start from a given active set: solve the equality subproblem on it and drop
   members whose multiplier comes out non-positive, until all are positive.
3. Lawson-Hanson outer loop: free the constraint with the most negative gradient; solve
   Q_PP z = -q_P by Cholesky (LAPACK ``dpotrf``/``dpotrs``); if some z_i <= 0, step back
   along the segment to the first variable that hits zero and drop it (inner loop).
4. Singular Q (opposite rows g and -g, more rows than outputs at one point, redundant
   rows): when the entering column is linearly dependent on the free set, there is a
   direction d with Q d = 0 along which the objective falls linearly. The solver moves
   along d to the first variable that hits zero and swaps it out. If nothing stops the
   move, the dual is unbounded below, which means the primal constraints are infeasible:
   :class:`NnqpInfeasibleError` (a ``ValueError`` whose message says "infeasible") is
   raised with the rows involved.
5. One step of iterative refinement on the final free set, then a KKT check with the
   natural residual ``max |min(alpha, Q alpha + q)|``.

Failure reporting: the solver never loops forever (at most ``max_iter`` subproblem solves)
and never returns an unchecked answer. It **raises** :class:`NnqpNotConvergedError` (a
``RuntimeError``; the best iterate is attached as ``.alpha``) when the iteration limit is hit
or the final KKT check fails, and :class:`NnqpInfeasibleError` when the dual is unbounded.
The errors live in :mod:`kgrl_drake.kmp.errors`; :class:`kgrl_drake.kmp.qp.NonNegativeQp`
catches them and goes on along its fallback chain.

Symbol map: paper alpha -> ``alpha``; B1 = -1/2 Q; B2 = -q^T (Eq. 16).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg.lapack import dpotrf, dpotrs, dtrtrs

from kgrl_drake.kmp.errors import (NnqpError, NnqpInfeasibleError, NnqpNotConvergedError,
                                   NonFiniteError, ShapeError)

__all__ = [
    "NnqpError",
    "NnqpInfeasibleError",
    "NnqpNotConvergedError",
    "NnqpInfo",
    "kkt_residual",
    "solve_nnqp",
]

# A pivot (Schur complement) below this fraction of the entering diagonal entry means the
# entering column is (numerically) a combination of the free ones.
_SINGULAR_RTOL = 1e-11


@dataclass(frozen=True)
class NnqpInfo:
    """Diagnostics of one :func:`solve_nnqp` call (``return_info=True``)."""

    iterations: int      # subproblem (Cholesky) solves
    residual: float      # natural KKT residual max|min(alpha, Q alpha + q)|
    fast_exit: bool      # q >= 0: alpha = 0 without any solve
    warm_started: bool   # the given active set was kept, at least in part


def kkt_residual(Q: np.ndarray, q: np.ndarray, alpha: np.ndarray) -> float:
    """Natural KKT residual of min 1/2 a^T Q a + q^T a s.t. a >= 0: ``max |min(a, Qa+q)|``.

    It is zero exactly at the solution; it bounds primal infeasibility (alpha < 0), dual
    infeasibility (a gradient entry < 0, i.e. a violated LC-NS-KMP constraint) and the
    complementarity gap (a positive alpha_i whose gradient is not zero).
    """
    grad = Q @ alpha + q
    return float(np.abs(np.minimum(alpha, grad)).max(initial=0.0))


def _factor(M: np.ndarray):
    """Lower Cholesky factor of the SPD matrix M, or None if M is (numerically) singular."""
    L, info = dpotrf(M, lower=1, clean=0)
    if info != 0:
        return None
    if L.diagonal().min() ** 2 <= _SINGULAR_RTOL * M.diagonal().max():
        return None
    return L


def _independent(Q: np.ndarray, P: list[int], alpha: np.ndarray):
    """A free set whose columns of Q are independent: the members of P, largest alpha
    first, each kept only if its Schur complement against the kept ones is above
    _SINGULAR_RTOL of its diagonal (a column that depends on them adds nothing to the
    subproblem; its alpha is set to 0 by the caller). Returns (kept, L)."""
    kept: list[int] = []
    L = np.zeros((len(P), len(P)))   # the factor grows in place, not reallocated per row
    for i in sorted(P, key=lambda k: -alpha[k]):
        qii = float(Q[i, i])
        k = len(kept)
        y = dtrtrs(L[:k, :k], Q[kept, i], lower=1)[0] if kept else np.zeros(0)
        schur = qii - float(y @ y)
        if schur > _SINGULAR_RTOL * max(qii, 0.0) and qii > 0:
            L[k, :k] = y
            L[k, k] = np.sqrt(schur)
            kept.append(i)
    return kept, (np.ascontiguousarray(L[:len(kept), :len(kept)]) if kept else None)


def _solve(L: np.ndarray, b: np.ndarray) -> np.ndarray:
    x, info = dpotrs(L, b, lower=1)
    if info != 0:  # pragma: no cover - only for malformed arguments
        raise NnqpError(f"dpotrs failed with info={info}")
    return x


def _validate(Q, q, active):
    Q = np.asarray(Q, dtype=float)
    q = np.asarray(q, dtype=float)
    if q.ndim != 1:
        raise ShapeError("q", f"expected a 1-D vector, got shape {q.shape}")
    n = q.shape[0]
    if Q.shape != (n, n):
        raise ShapeError("Q", f"expected shape ({n}, {n}) to match q, got {Q.shape}")
    if not np.all(np.isfinite(q)):
        raise NonFiniteError("q", "non-finite entries")
    if not np.all(np.isfinite(Q)):
        raise NonFiniteError("Q", "non-finite entries")
    if n and np.any(np.diag(Q) < -1e-12 * max(1.0, float(np.abs(Q).max()))):
        i = int(np.argmin(np.diag(Q)))
        raise ShapeError("Q", f"not positive semi-definite (Q[{i},{i}] = {Q[i, i]:g} < 0)")
    if active is not None:
        active = np.asarray(active)
        if active.dtype != bool:
            if active.ndim != 1 or (active.size and not np.issubdtype(active.dtype, np.integer)):
                raise ShapeError("active", "expected a boolean mask of length n or integer "
                                           "indices")
            mask = np.zeros(n, dtype=bool)
            if active.size and (active.min() < 0 or active.max() >= n):
                raise ShapeError("active", f"indices must lie in [0, {n}), got "
                                           f"{active.tolist()}")
            mask[active] = True
            active = mask
        elif active.shape != (n,):
            raise ShapeError("active", f"expected a mask of shape ({n},), got {active.shape}")
    return Q, q, active


def solve_nnqp(Q: np.ndarray, q: np.ndarray, active=None, tol: float = 1e-10,
               max_iter: int | None = None, *, validate: bool = True,
               return_info: bool = False):
    """Solve min 1/2 alpha^T Q alpha + q^T alpha s.t. alpha >= 0 exactly (active set).

    Parameters
    ----------
    Q : (n, n) symmetric positive semi-definite (singular allowed). Only its diagonal is
        checked (a full PSD test would cost more than the solve); an indefinite Q may end
        in :class:`NnqpNotConvergedError`.
    q : (n,)
    active : optional warm start, a boolean mask (n,) or integer indices of the constraints
        expected to be active (alpha_i > 0), e.g. the previous step's ``active_mask``.
    tol : KKT tolerance, relative to ``max(1, |q|_inf)``: on return every gradient entry is
        >= -tol*scale (constraints hold to that) and the natural residual is <= 10*tol*scale.
    max_iter : limit on subproblem solves; default ``3 n + 20``.
    validate : check shapes and finiteness (about 10 us at n = 100); the stepper's hot path
        passes False for arrays it built itself.
    return_info : also return an :class:`NnqpInfo`.

    Returns
    -------
    (alpha, active_mask), or (alpha, active_mask, info) with ``return_info``. ``alpha`` is
    exactly zero off ``active_mask``.

    Raises
    ------
    NnqpInfeasibleError : the dual is unbounded below (infeasible LC-NS-KMP constraints).
    NnqpNotConvergedError : iteration limit or failed final KKT check (see module doc).
    ValueError : malformed Q, q or active.
    """
    if validate:
        Q, q, active = _validate(Q, q, active)
    elif active is not None and np.asarray(active).dtype != bool:
        mask = np.zeros(q.shape[0], dtype=bool)
        mask[np.asarray(active, dtype=int)] = True
        active = mask
    n = q.shape[0]
    if max_iter is None:
        max_iter = 3 * n + 20
    scale = max(1.0, float(np.abs(q).max(initial=0.0)))
    gtol = tol * scale
    alpha = np.zeros(n)
    warm = active is not None and bool(active.any())

    if not warm and (n == 0 or q.min() >= -gtol):
        # alpha = 0 satisfies KKT: no constraint binds (the common case in a stepper).
        res = float(-min(0.0, q.min(initial=0.0)))
        out = (alpha, np.zeros(n, dtype=bool))
        return out + (NnqpInfo(0, res, True, False),) if return_info else out

    diag_max = max(float(Q.diagonal().max()), 0.0)
    iterations = 0
    P: list[int] = []           # free set (active constraints), alpha[P] > 0, in order
    L = None                    # lower Cholesky factor of Q[P][:, P]
    kept_warm = False

    def sub(idx):
        return Q.take(idx, 0).take(idx, 1)

    if warm:
        P = [int(i) for i in np.flatnonzero(active)]
        while P:
            iterations += 1
            L = _factor(sub(P))
            if L is None:        # dependent warm set: start cold rather than guess
                P = []
                break
            z = _solve(L, -q.take(P))
            if z.min() > 0:
                alpha[P] = z
                kept_warm = True
                break
            P = [i for i, zi in zip(P, z) if zi > 0]
        if not P:
            L = None

    def not_converged(msg):
        res = kkt_residual(Q, q, alpha)
        return NnqpNotConvergedError(
            f"solve_nnqp: {msg} after {iterations} solves (n={n}, KKT residual {res:.3g})",
            alpha.copy(), res, iterations)

    excluded: set[int] = set()   # entering indices that were rejected at this iterate
    while True:
        # Q is symmetric: gathering its rows P (contiguous) is several times faster than
        # gathering columns, which dominated large dense solves.
        grad = q + alpha.take(P) @ Q.take(P, 0) if P else q
        w = -grad                     # w_j > 0: freeing alpha_j lowers the objective
        if P:
            w[P] = -np.inf
        if excluded:
            w[list(excluded)] = -np.inf
        j = int(w.argmax())
        if w[j] <= gtol:
            if not excluded:
                break
            # A rejected index may still want in: retry once the others are settled.
            wx = -grad[list(excluded)]
            excluded.clear()
            if wx.max() <= gtol:
                break
            continue
        if iterations >= max_iter:
            raise not_converged("iteration limit reached")
        iterations += 1

        # Block elimination of the entering column: y = L^-1 Q[P, j] and the Schur
        # complement (the curvature along the direction that frees alpha_j).
        qjj = float(Q[j, j])
        if P:
            y = dtrtrs(L, Q[P, j], lower=1)[0]
            schur = qjj - float(y @ y)
            independent = schur > _SINGULAR_RTOL * qjj
        else:
            independent = qjj > _SINGULAR_RTOL * diag_max
            schur = qjj
        if independent:
            k = len(P)
            Ln = np.zeros((k + 1, k + 1))
            if k:
                Ln[:k, :k] = L
                Ln[k, :k] = y
            Ln[k, k] = np.sqrt(schur)
            P, L = P + [j], Ln
        else:
            # Column j depends on the free columns: Q d = 0 for d = e_j - sum_i c_i e_i,
            # and the objective falls at rate w_j along d. Move until some alpha_i hits 0.
            c = dtrtrs(L, y, lower=1, trans=1)[0] if P else np.zeros(0)
            ctol = 1e-12 * max(1.0, float(np.abs(c).max(initial=0.0)))
            pos = np.flatnonzero(c > ctol)
            if pos.size == 0:
                ray = np.zeros(n)
                ray[j] = 1.0
                if P:
                    ray[P] = np.maximum(-c, 0.0)
                rows = sorted(int(i) for i in np.flatnonzero(ray > 0))
                raise NnqpInfeasibleError(
                    f"solve_nnqp: dual QP unbounded below, the constraints are infeasible; "
                    f"rows {rows} cannot hold together", rows, ray)
            aP = alpha.take(P)
            ratios = aP[pos] / c[pos]
            kk = int(ratios.argmin())
            t = float(ratios[kk])
            leaving = P[int(pos[kk])]
            alpha[P] = np.maximum(aP - t * c, 0.0)
            alpha[leaving] = 0.0
            alpha[j] = t
            P = [i for i in P if i != leaving] + [j]
            iterations += 1
            L = _factor(sub(P))
            if L is None:           # rounding made the swapped set dependent: thin it
                P, L = _independent(Q, P, alpha)
                alpha[np.setdiff1d(np.arange(n), P)] = 0.0  # O(n log n), not O(n |P|)
                if L is None:
                    raise not_converged("degenerate free set after a null-space swap")
            if t == 0.0:
                excluded.add(leaving)

        # Inner loop: move from the feasible alpha towards the subproblem minimiser z,
        # dropping variables that reach zero, until z is strictly positive.
        entering = j
        while True:
            z = _solve(L, -q.take(P))
            if z.min() > 0:
                alpha[P] = z
                if entering in P:
                    excluded.clear()
                break
            if iterations >= max_iter:
                raise not_converged("iteration limit reached in the inner loop")
            aP = alpha.take(P)
            neg = z <= 0
            with np.errstate(divide="ignore", invalid="ignore"):
                steps = aP[neg] / (aP[neg] - z[neg])
            t = float(np.clip(steps.min(), 0.0, 1.0))
            aP = aP + t * (z - aP)
            drop = aP <= 1e-14 * max(1.0, float(np.abs(aP).max()))
            drop[np.flatnonzero(neg)[int(np.argmin(steps))]] = True
            if entering in P and drop[P.index(entering)] and t == 0.0:
                excluded.add(entering)   # it re-enters only after the iterate moves
            alpha[P] = np.where(drop, 0.0, aP)
            P = [i for i, d in zip(P, drop) if not d]
            if not P:
                L = None
                break
            iterations += 1
            L = _factor(sub(P))
            if L is None:           # rounding made the free set dependent: thin it
                P, L = _independent(Q, P, alpha)
                alpha[np.setdiff1d(np.arange(n), P)] = 0.0  # O(n log n), not O(n |P|)
                if L is None:
                    break

    if P:
        # One step of iterative refinement: the subproblem gradient to round-off.
        r = -(q.take(P) + sub(P) @ alpha.take(P))
        zr = alpha.take(P) + _solve(L, r)
        if zr.min() > 0:
            alpha[P] = zr
    res = kkt_residual(Q, q, alpha)
    if res > 10.0 * gtol:
        raise not_converged("final KKT check failed")
    mask = alpha > 0
    out = (alpha, mask)
    return out + (NnqpInfo(iterations, res, False, kept_warm),) if return_info else out
