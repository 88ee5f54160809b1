"""Receding-horizon LC-NS-KMP, paper Algorithm 1 steps 8-12.

At step n the reference window is {mu_i, Sigma_i}, i = n .. n+h-1 (it shrinks at the end
of the trajectory), with that window's constraints (step 9). The RL action xi is placed
at s_n (M = 1, so K_ = k(s_n, s_n) I = I for the SE kernel; step 10), alpha solves Eq. (16)
(step 11) and the command is E[eta(s_n)] of Eq. (17) (step 12).

Everything that does not depend on xi is computed in ``__init__``. Per window::

    Q            fixed                                    (F_w x F_w)
    q(xi)      = q0 + Q1 xi                               (dual QP linear term)
    command    = c0 + C1 xi + C2 alpha                    (Eq. 17 at s* = s_n)

Since s_n is the window's first reference point, Eq. (15) there is written with
K A = I - gamma Sigma A (from (K + gamma Sigma) A = I): c0 + C1 xi = m_0, the xi-modulated unconstrained
output m = mu - gamma Sigma A mu + beta Sigma A K^ K_^{-1} xi at s_n, and C2 = (H G)_0 with
H = K A Sigma = Sigma - gamma Sigma A Sigma; the dual QP is built from the same map
(q = G^T m - C, Q = G^T H G). The command is then checked against the constraints of s_n
(to 1e-7) before it is returned. With a uniform grid and a stationary kernel (the
time-driven case), K, K^ and K_ are the same for every full window and are built once.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Callable

import numpy as np

from kgrl_drake.kmp._checks import as_float_array, check_constraints, check_reference
from kgrl_drake.kmp._linalg import Gt_apply, SpdFactor, blockdiag, psd_part
from kgrl_drake.kmp.errors import QpSolveError, ShapeError, XiSizeError
from kgrl_drake.kmp.kernels import SquaredExponential, block_kernel
from kgrl_drake.kmp.lcns import check_settings, raise_if_infeasible
from kgrl_drake.kmp.qp import ACCEPT_TOL, NonNegativeQp, check_solver, solve_working_set


def SG_blocks(sig_w: np.ndarray, G_w: np.ndarray) -> np.ndarray:
    """Sigma_n g_{n,f} for every point and row: (h, F, D)."""
    return np.einsum("nde,nfe->nfd", sig_w, G_w)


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
class _Maps:
    """The affine maps of one window for one (gamma, beta) (module docstring)::

        command = c0 + C1 xi + C2 alpha,   q = q0 + Q1 xi,   Q fixed,

    and the constraint rows of the command point, ``G0`` (F, D) and ``c_0`` (F,)."""

    c0: np.ndarray
    C1: np.ndarray
    C2: np.ndarray | None = None
    Q: np.ndarray | None = None
    q0: np.ndarray | None = None
    Q1: np.ndarray | None = None
    G0: np.ndarray | None = None
    c_0: np.ndarray | None = None
    robust: bool = False


@dataclass
class _Window:
    start: int
    stop: int
    maps: _Maps
    fallback: np.ndarray | None = None       # unmodulated constrained command (checked)
    fallback_alpha: np.ndarray | None = None


class RecedingHorizonStepper:
    """LC-NS-KMP over a sliding window of ``horizon`` reference points (Algorithm 1).

    Parameters are those of :class:`~kgrl_drake.kmp.lcns.LcNsKmp` (``beta`` defaults to 1
    here), plus ``horizon`` h >= 1 and ``precompute`` (True: build every window in
    ``__init__``; False: build a window on first use and keep it).

    ``solver``: ``"active-set"`` (the default here, kept for compatibility), ``"osqp"``
    (Drake ``MathematicalProgram`` + OSQP, the default of ``LcNsKmpSystem``) or
    ``"clarabel"``; each runs along :data:`kgrl_drake.kmp.qp.FALLBACK_CHAIN` and all give
    the same command to 1e-7. Every step solves on a working set of the window's rows
    (:func:`kgrl_drake.kmp.qp.solve_working_set`), warm-started from the previous step's
    active set, so the solver sees the few rows that bind (``kgrl bench kmp`` times both
    solvers per step). :meth:`with_solver` switches the solver and shares the windows.

    ``step(n, xi)`` is pure in n: the only state kept between calls is the built windows
    and the Drake programs, so a LeafSystem can hold n and the last command in its Context.

    Failure behaviour: if the QP fails, or the command violates a constraint of s_n by more
    than 1e-7 (checked on the command itself) even after an exact re-solve on its rows,
    ``step`` returns ``solved=False`` with the window's unmodulated constrained prediction
    (LC-KMP: no null space, A = (K + lam Sigma)^{-1}; xi is ignored), precomputed and
    checked the same way; if that fallback could not be verified, it raises
    ``QpSolveError``. Infeasible constraints raise :class:`InfeasibleConstraintsError` in
    ``__init__``.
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
        """Build window n: its maps for gamma = lam + beta and its fallback command."""
        win = self._windows[n]
        if win is not None:
            return win
        start, stop = n, min(n + self.horizon, self.n_steps)
        maps = self._maps(start, stop, self.gamma, self.beta)
        win = _Window(start, stop, maps)
        # The fallback is LC-KMP without null space (A = (K + lam Sigma)^{-1}, xi unused):
        # with beta = 0 those are the maps above.
        if not self.n_constraints:
            win.fallback, win.fallback_alpha = maps.c0, np.zeros(0)
        else:
            fb = maps if self.beta == 0 else self._maps(start, stop, self.lam, 0.0)
            res = self._solve(fb, np.zeros(self._D), None)
            if res is None:
                fb = self._maps(start, stop, self.lam, 0.0, robust=True)
                res = self._solve(fb, np.zeros(self._D), None)
            if res is not None:
                win.fallback, win.fallback_alpha = res
        self._windows[n] = win
        return win

    def _maps(self, start: int, stop: int, g: float, b: float,
              robust: bool = False) -> _Maps:
        """The window's :class:`_Maps` from one Cholesky factor L L^T = K + g Sigma and one
        triangular solve Y = L^{-1} [Sigma G, K^, mu, Sigma]; products X^T Y of its blocks
        are x^T A y. The command is written at the reference point s_n (Eq. 15
        with K A = I - g Sigma A)::

            command = m_0 + (H G)_0 alpha,   H = K A Sigma = Sigma - g Sigma A Sigma,
            m       = mu - g Sigma A mu + b Sigma A K^ K_^{-1} xi,

        the same map whose rows at all points make the dual QP (q = G^T m - C,
        Q = G^T H G), so the command's constraint values are those the QP drives to >= 0.
        ``robust``: H is formed explicitly and made PSD (for a window whose rounding broke
        the fast form; the cost is one eigendecomposition of the window)."""
        D, F = self._D, self.n_constraints
        h = stop - start
        K, Khat, Klow = self._kernels(start, stop)
        sig_w = self.sigma[start:stop]
        Sig = blockdiag(sig_w)
        mu_w = self.mu[start:stop].reshape(-1)
        Klow_inv = np.linalg.inv(Klow)
        fac = SpdFactor(K + g * Sig)
        Z0 = Sig if robust else Sig[:, :D]                  # Sigma (or its first block)
        nz = Z0.shape[1]
        parts = [Z0, Khat, mu_w[:, None]]
        if F and not robust:
            G_w = self.G[start:stop]                         # (h, F, D)
            parts.insert(0, self._sigma_g(sig_w, G_w))       # Sigma G, (hD, hF)
        Y = fac.half_solve(np.hstack(parts))
        k0 = h * F if F and not robust else 0
        XZ, XK, Xm = Y[:, k0:k0 + nz], Y[:, k0 + nz:k0 + nz + D], Y[:, -1]
        # m at the points of XZ's columns; xi moves it through Mxi = b Sigma A K^ K_^{-1}.
        m = (mu_w if robust else self.mu[start]) - g * (XZ.T @ Xm)
        Mxi = b * ((XZ.T @ XK) @ Klow_inv)
        maps = _Maps(c0=m[:D], C1=Mxi[:D], robust=robust)
        if not F:
            return maps
        G_w = self.G[start:stop]
        maps.G0, maps.c_0 = self.G[start], self.c[start]
        C = self.c[start:stop].reshape(-1)
        if robust:
            H = psd_part(Sig - g * (XZ.T @ XZ))
            HG = np.einsum("imd,mfd->imf", H.reshape(h * D, h, D), G_w).reshape(h * D, h * F)
            maps.C2 = HG[:D]
            Q = Gt_apply(G_w, HG)
            maps.q0 = Gt_apply(G_w, m) - C
            maps.Q1 = Gt_apply(G_w, Mxi)
        else:
            XG = Y[:, :h * F]
            SG = parts[0]
            maps.C2 = SG[:D] - g * (XZ.T @ XG)
            GSG = blockdiag(np.einsum("nfd,ned->nfe", G_w, SG_blocks(sig_w, G_w)))
            Q = GSG - g * (XG.T @ XG)
            Gt_mu = np.einsum("nfd,nd->nf", G_w, self.mu[start:stop]).reshape(-1)
            maps.q0 = Gt_mu - C - g * (XG.T @ Xm)
            maps.Q1 = b * ((XG.T @ XK) @ Klow_inv)
        maps.Q = 0.5 * (Q + Q.T)
        return maps

    @staticmethod
    def _sigma_g(sig_w, G_w) -> np.ndarray:
        return blockdiag(np.swapaxes(SG_blocks(sig_w, G_w), 1, 2))

    def _qp(self, size: int) -> NonNegativeQp:
        if size not in self._qps:
            self._qps[size] = NonNegativeQp(size, self.solver)
        return self._qps[size]

    def _solve(self, maps: _Maps, xi: np.ndarray, active):
        """The command and alpha of Eq. (16) for ``xi``, checked on the command itself:
        (command, alpha), or None when the QP fails or the command misses a constraint
        of s_n by more than ``ACCEPT_TOL``."""
        cmd = maps.c0 + maps.C1 @ xi
        q = maps.q0 + maps.Q1 @ xi
        # Constraint generation on the window's rows: usually 0-3 of them bind, so the
        # solver sees a tiny QP (OSQP's iterations cost ~40 us each on the full window).
        Q = maps.Q
        sol = solve_working_set(q, lambda W: Q[np.ix_(W, W)],
                                lambda W, a: q + Q[:, W] @ a,
                                lambda Qw, qw, a0: self._qp(len(qw)).solve(Qw, qw, a0,
                                                                           a0 > 0),
                                initial=None if active is None else np.flatnonzero(active),
                                columns=lambda rows: Q[:, rows])
        if not sol.success:
            return None
        out = cmd + maps.C2 @ sol.alpha
        if np.all(np.isfinite(out)) and (maps.G0 @ out - maps.c_0).min() >= -ACCEPT_TOL:
            return out, sol.alpha
        return None

    def with_solver(self, solver: str) -> "RecedingHorizonStepper":
        """This stepper with another dual-QP solver (``"osqp"``, ``"clarabel"`` or
        ``"active-set"``); the precomputed windows are shared."""
        other = copy.copy(self)
        other.solver = check_solver(solver)
        other._qps = {}
        return other

    # ---- the step ---------------------------------------------------------------------
    def step(self, n: int, xi, warm_start=None) -> StepResult:
        """Algorithm 1 steps 8-12 at index n with null-space action ``xi`` (xi_size,).

        ``xi`` is the desired output at s_n (an absolute target, as in Eq. 13: xi = mu_n
        leaves the prediction almost unchanged). ``warm_start``: optionally the
        ``StepResult.alpha`` of step n-1; it is shifted by one point and seeds the solver.
        A ``solved`` command meets the constraints of s_n to 1e-7, checked on the command.
        """
        if isinstance(n, bool) or int(n) != n or not 0 <= n < self.n_steps:
            raise ShapeError("n", f"step index must be an int in [0, {self.n_steps}), got {n!r}")
        xi = as_float_array("xi", np.atleast_1d(xi), (1, 2)).reshape(-1)
        if xi.shape != (self._D,):
            raise XiSizeError("xi", f"expected {self._D} values (one null-space action at "
                                    f"s_n), got shape {np.shape(xi)}")
        win = self._window(int(n))
        maps = win.maps
        if not self.n_constraints:
            return StepResult(maps.c0 + maps.C1 @ xi, True, 0, np.zeros(0))
        active = None
        if warm_start is not None:
            # alpha of window n-1 (points n-1 .. ): drop point n-1, pad the new last point.
            size = len(maps.q0)
            prev = np.asarray(warm_start, float).reshape(-1)[self.n_constraints:]
            active = np.zeros(size, dtype=bool)
            active[:min(len(prev), size)] = prev[:size] > 0
        res = self._solve(maps, xi, active)
        if res is None and not maps.robust:
            # Rounding broke the fast form of this window: rebuild it with an explicit PSD
            # output map, once, and keep it.
            win.maps = maps = self._maps(win.start, win.stop, self.gamma, self.beta, True)
            res = self._solve(maps, xi, active)
        if res is not None:
            out, alpha = res
            return StepResult(out, True, int(np.count_nonzero(alpha)), alpha)
        if win.fallback is None:
            raise QpSolveError(f"solver: window n={n} failed and its unmodulated constrained "
                               f"prediction could not be verified")
        return StepResult(win.fallback.copy(), False,
                          int(np.count_nonzero(win.fallback_alpha)), win.fallback_alpha.copy())
