"""Receding-horizon LC-NS-KMP, paper Algorithm 1 steps 8-12.

At step n the reference window is {mu_i, Sigma_i}, i = n .. n+h-1 (it shrinks at the end
of the trajectory), with that window's constraints (step 9). The RL action xi is placed
at s_n (M = 1, so K_ = k(s_n, s_n) I = I for the SE kernel; step 10), alpha solves Eq. (16)
(step 11) and the command is E[eta(s_n)] of Eq. (17) (step 12).

Everything that does not depend on xi is computed in ``__init__``. Per window::

    Q            fixed                                    (F_w x F_w)
    q(xi)      = q0 + Q1 xi                               (dual QP linear term)
    command    = c0 + C1 xi + C2 alpha                    (Eq. 17 at s* = s_n)

with c0 = k* A mu, C1 = (beta/gamma)(k^* - k* A K^) K_^{-1}, C2 = k* A Sigma G,
q0 = G^T K A mu - C and Q1 = beta G^T Sigma A K^ K_^{-1}. With a uniform grid and a
stationary kernel (the time-driven case), K, K^ and K_ are the same for every full window
and are built once.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import scipy.linalg as sla

from kgrl_drake.kmp._checks import as_float_array, check_constraints, check_reference
from kgrl_drake.kmp.errors import QpSolveError, ShapeError, XiSizeError
from kgrl_drake.kmp.kernels import SquaredExponential, block_kernel
from kgrl_drake.kmp.lcns import blockdiag, check_settings, raise_if_infeasible
from kgrl_drake.kmp.qp import (ACCEPT_TOL, NonNegativeQp, QpSolution, refine_active_set,
                              solve_working_set)


def SG_blocks(sig_w: np.ndarray, G_w: np.ndarray) -> np.ndarray:
    """Sigma_n g_{n,f} for every point and row: (h, F, D)."""
    return np.einsum("nde,nfe->nfd", sig_w, G_w)


def _cholesky(M: np.ndarray) -> np.ndarray:
    try:
        return np.linalg.cholesky(0.5 * (M + M.T))
    except np.linalg.LinAlgError:
        raise ShapeError("sigma", "K + gamma*Sigma is not positive definite in a window; give "
                                  "positive definite covariances or a larger lam") from None


def _robust_subsolve(Q: np.ndarray, q: np.ndarray) -> QpSolution:
    """Exact active-set iteration from alpha = 0, verified; OSQP then Clarabel otherwise."""
    alpha, _ = refine_active_set(Q, q, np.zeros(len(q)))
    min_res = float((Q @ alpha + q).min(initial=np.inf))
    if min_res >= -ACCEPT_TOL:
        return QpSolution(alpha, True, "active-set refinement", min_res)
    sol = NonNegativeQp(len(q), "osqp").solve(Q, q)
    return sol if sol.success else NonNegativeQp(len(q), "clarabel").solve(Q, q)


@dataclass
class StepResult:
    """One receding-horizon step.

    ``command``: E[eta(s_n)] (output_size,). ``solved``: False when the QP failed and
    ``command`` is the window's unmodulated constrained (LC-KMP) prediction, xi ignored,
    which was checked against the constraints. ``n_active``: constraints with alpha > 0.
    ``alpha``: the window's multipliers (F_w,).
    """

    command: np.ndarray
    solved: bool
    n_active: int
    alpha: np.ndarray


@dataclass
class _Window:
    start: int
    stop: int
    c0: np.ndarray
    C1: np.ndarray
    C2: np.ndarray | None = None
    Q: np.ndarray | None = None
    q0: np.ndarray | None = None
    Q1: np.ndarray | None = None
    fallback: np.ndarray | None = None       # unmodulated constrained command (checked)
    fallback_alpha: np.ndarray | None = None


class RecedingHorizonStepper:
    """LC-NS-KMP over a sliding window of ``horizon`` reference points (Algorithm 1).

    Parameters are those of :class:`~kgrl_drake.kmp.lcns.LcNsKmp` (``beta`` defaults to 1
    here), plus ``horizon`` h >= 1 and ``precompute`` (True: build every window in
    ``__init__``; False: build a window on first use and keep it).

    ``solver`` defaults to ``"active-set"`` here (not ``"osqp"`` as in ``LcNsKmp``): the
    exact active-set solver (:func:`kgrl_drake.kmp.active_set.solve_nnqp`, warm-started
    from the previous step's active set) is what meets the per-step budget
    (median <= 0.25 ms at h = 25, measured by ``kgrl bench kmp``; the Drake OSQP program costs a setup per call). It
    falls back to the Drake OSQP program when it does not converge, and
    ``solver="osqp"`` (or ``"clarabel"``) selects the Drake reference path, which the
    tests compare it against (to 1e-7).

    ``step(n, xi)`` is pure in n: the only state kept between calls is the built windows
    and the Drake programs, so a LeafSystem can hold n and the last command in its Context.

    Failure behaviour: if the QP fails (or its solution violates a constraint by more than
    1e-7), ``step`` returns ``solved=False`` with the window's unmodulated constrained
    prediction (LC-KMP: no null space, A = (K + lam Sigma)^{-1}; xi is ignored), which was
    precomputed and verified against the window's constraints; if that fallback could not
    be verified, it raises ``QpSolveError``. Infeasible
    constraints raise :class:`InfeasibleConstraintsError` in ``__init__``.
    """

    def __init__(self, s, mu, sigma, *, horizon: int, l: float = 2.0, lam: float = 1.0,
                 beta: float = 1.0, G=None, c=None, solver: str = "active-set",
                 with_velocity: bool = False, kernel: Callable | None = None,
                 precompute: bool = True):
        s, mu, sigma = check_reference(s, mu, sigma)
        if isinstance(horizon, bool) or int(horizon) != horizon or horizon < 1:
            raise ShapeError("horizon", f"must be an int >= 1, got {horizon!r}")
        self.horizon = int(horizon)
        (self.lam, self.beta, self.l, self.kernel, self.with_velocity,
         self.solver) = check_settings(mu, l=l, lam=lam, beta=beta, kernel=kernel,
                                       with_velocity=with_velocity, solver=solver)
        self.gamma = self.lam + self.beta
        D = mu.shape[1]
        self.s, self.mu, self.sigma = s, mu, sigma
        self._D = D
        self._O = D // 2 if self.with_velocity else D
        self.G, self.c = check_constraints(G, c, len(s), D)
        if self.G is not None:
            raise_if_infeasible(self.G, self.c, s)
        self.n_constraints = 0 if self.G is None else self.G.shape[1]
        steps = np.diff(s)
        stationary = isinstance(self.kernel, SquaredExponential) or getattr(
            self.kernel, "stationary", False)
        self._uniform = bool(stationary and len(s) > 1 and
                             np.allclose(steps, steps[0], rtol=1e-9, atol=0.0))
        self._shared: dict[int, tuple] = {}
        self._qps: dict[int, NonNegativeQp] = {}
        self._windows: list[_Window | None] = [None] * len(s)
        if precompute:
            for n in range(len(s)):
                self._window(n)

    @classmethod
    def from_reference(cls, ref, *, horizon: int, **kwargs) -> "RecedingHorizonStepper":
        """Build from a :class:`~kgrl_drake.kmp.gmm.ReferenceTrajectory`."""
        return cls(ref.s, ref.mu, ref.sigma, horizon=horizon, **kwargs)

    # ---- sizes ------------------------------------------------------------------------
    @property
    def n_steps(self) -> int:
        return len(self.s)

    @property
    def output_size(self) -> int:
        """O, or 2 O with velocity."""
        return self._D

    @property
    def xi_size(self) -> int:
        return self._D

    # ---- precomputation ---------------------------------------------------------------
    def _kern(self, a, b):
        return block_kernel(self.kernel, a, b, self._O, self.with_velocity)

    def _kernels(self, start: int, stop: int):
        """(K_w, K^_w, K_) for the window; shared across full windows on a uniform grid."""
        h = stop - start
        if self._uniform and h in self._shared:
            return self._shared[h]
        sw = self.s[start:stop]
        mats = (self._kern(sw, sw), self._kern(sw, sw[:1]), self._kern(sw[:1], sw[:1]))
        if self._uniform:
            self._shared[h] = mats
        return mats

    def _window(self, n: int) -> _Window:
        """Build window n with one Cholesky factorisation L L^T = K + gamma Sigma and one
        triangular solve Y = L^{-1} [Sigma G, K^, mu]: then k* A X = (L^{-1} K^)^T (L^{-1} X)
        because k* = K^^T (s_n is the window's first point and K is symmetric)."""
        win = self._windows[n]
        if win is not None:
            return win
        D, g, b = self._D, self.gamma, self.beta
        start, stop = n, min(n + self.horizon, self.n_steps)
        h = stop - start
        K, Khat, Klow = self._kernels(start, stop)
        sig_w = self.sigma[start:stop]
        Sig = blockdiag(sig_w)
        mu_w = self.mu[start:stop].reshape(-1)
        Klow_inv = np.linalg.inv(Klow)
        L = _cholesky(K + g * Sig)
        F = self.n_constraints
        if F:
            G_w = self.G[start:stop]                                     # (h, F, D)
            SG = self._sigma_g(sig_w, G_w)                               # (hD, hF)
            rhs = np.hstack([SG, Khat, mu_w[:, None]])
        else:
            rhs = np.hstack([Khat, mu_w[:, None]])
        Y = sla.solve_triangular(L, rhs, lower=True, check_finite=False)
        XG, XK, Xm = Y[:, :h * F], Y[:, h * F:h * F + D], Y[:, -1]
        win = _Window(start, stop, c0=XK.T @ Xm,
                      C1=(b / g) * (np.eye(D) - (XK.T @ XK) @ Klow_inv))
        if F:
            GSG = blockdiag(np.einsum("nfd,ned->nfe", G_w, SG_blocks(sig_w, G_w)))
            Q = GSG - g * (XG.T @ XG)
            win.Q = 0.5 * (Q + Q.T)
            Gt_mu = np.einsum("nfd,nd->nf", G_w, self.mu[start:stop]).reshape(-1)
            C = self.c[start:stop].reshape(-1)
            win.q0 = Gt_mu - C - g * (XG.T @ Xm)
            win.Q1 = b * ((XG.T @ XK) @ Klow_inv)
            win.C2 = XK.T @ XG
        self._fallback(win, K, Khat, Sig, sig_w, mu_w, L)
        self._windows[n] = win
        return win

    @staticmethod
    def _sigma_g(sig_w, G_w) -> np.ndarray:
        return blockdiag(np.swapaxes(SG_blocks(sig_w, G_w), 1, 2))

    def _fallback(self, win, K, Khat, Sig, sig_w, mu_w, L_gamma) -> None:
        """The unmodulated LC-KMP command (no null space, A = (K + lam Sigma)^{-1}),
        solved exactly by constraint generation with the active-set iteration, verified,
        and stored; OSQP, then Clarabel, if that iteration does not converge."""
        L = L_gamma if self.beta == 0 else _cholesky(K + self.lam * Sig)
        A_mu = sla.cho_solve((L, True), mu_w, check_finite=False)
        base = Khat.T @ A_mu
        if not self.n_constraints:
            win.fallback, win.fallback_alpha = base, np.zeros(0)
            return
        G_w = self.G[win.start:win.stop]
        h, F, D = G_w.shape
        SG = self._sigma_g(sig_w, G_w)

        def Gt(x):
            return np.einsum("nfd,ndk->nfk", G_w, x.reshape(h, D, -1)).reshape(h * F, -1)

        q = (Gt(mu_w - self.lam * (Sig @ A_mu)) - self.c[win.start:win.stop].reshape(-1, 1))[:, 0]

        def columns(rows):
            S = SG[:, rows]
            return Gt(S - self.lam * (Sig @ sla.cho_solve((L, True), S, check_finite=False)))

        sol = solve_working_set(q, columns, _robust_subsolve)
        if sol.success:
            win.fallback_alpha = sol.alpha
            win.fallback = base + Khat.T @ sla.cho_solve((L, True), SG @ sol.alpha,
                                                         check_finite=False)

    def _qp(self, size: int) -> NonNegativeQp:
        if size not in self._qps:
            self._qps[size] = NonNegativeQp(size, self.solver)
        return self._qps[size]

    # ---- the step ---------------------------------------------------------------------
    def step(self, n: int, xi, warm_start=None) -> StepResult:
        """Algorithm 1 steps 8-12 at index n with null-space action ``xi`` (xi_size,).

        ``xi`` is the desired output at s_n (an absolute target, as in Eq. 13: xi = mu_n
        leaves the prediction almost unchanged). ``warm_start``: optionally the
        ``StepResult.alpha`` of step n-1; it is shifted by one point and seeds the solver.
        """
        if isinstance(n, bool) or int(n) != n or not 0 <= n < self.n_steps:
            raise ShapeError("n", f"step index must be an int in [0, {self.n_steps}), got {n!r}")
        xi = as_float_array("xi", np.atleast_1d(xi), (1, 2)).reshape(-1)
        if xi.shape != (self._D,):
            raise XiSizeError("xi", f"expected {self._D} values (one null-space action at "
                                    f"s_n), got shape {np.shape(xi)}")
        win = self._window(int(n))
        cmd = win.c0 + win.C1 @ xi
        if not self.n_constraints:
            return StepResult(cmd, True, 0, np.zeros(0))
        q = win.q0 + win.Q1 @ xi
        guess = active = None
        if warm_start is not None:
            # alpha of window n-1 (points n-1 .. ): drop point n-1, pad the new last point.
            prev = np.asarray(warm_start, float).reshape(-1)[self.n_constraints:]
            guess = np.zeros(len(q))
            guess[:min(len(prev), len(q))] = prev[:len(q)]
            active = guess > 0
        sol = self._qp(len(q)).solve(win.Q, q, guess, active)
        if sol.success:
            alpha = sol.alpha
            return StepResult(cmd + win.C2 @ alpha, True, int(np.count_nonzero(alpha)), alpha)
        if win.fallback is None:
            raise QpSolveError(f"solver: window n={n} failed and its unmodulated constrained "
                               f"prediction could not be verified")
        return StepResult(win.fallback.copy(), False,
                          int(np.count_nonzero(win.fallback_alpha)), win.fallback_alpha.copy())
