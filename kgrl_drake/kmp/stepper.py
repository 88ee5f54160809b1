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

State-driven case (vector inputs s (N, I), e.g. the robot's position): the current input
x selects the reference point n nearest to it (:meth:`RecedingHorizonStepper.nearest`),
and the window of n is either the h reference points nearest to s_n (``window="nearest"``,
the default for vector inputs: n itself first, then by distance) or the next h in the
order of the reference (``window="order"``). K, K^ and K_ then change from window to window;
all of them, and the maps above, are still built once per window, so a step costs a
nearest-point search plus the solve (:meth:`RecedingHorizonStepper.step_at`). The command
is E[eta(s_n)], at the reference point where the constraints are imposed and checked.

Derivative rows ``G_v, c_v`` (g_v^T eta_dot(s_i) >= c_v at the window's points, scalar
inputs): the window's map of [eta; eta_dot] at its points is written out explicitly,
y = y0 + Y1 xi + H_ext F alpha with H_ext = [[K A Sigma, Sigma A Db], [Da A Sigma,
(Dab - Da A Db) / g]] and F = blockdiag(G, G_v) (``docs/lc-ns-kmp.md``), so Q = F^T H_ext F,
q = F^T y - C, and the command and its derivative at s_n are rows of y. Both are checked
(``StepResult.command_dot``).

Step bound ``max_step`` (a per-output bound on the change of the command between
consecutive steps, |eta_j(s_n) - p_j| <= max_step_j with p = ``previous_command``, the
command the caller executed last): these are 2 position rows per bounded output at the
window's first point, g = +e_j, c = p_j - max_step_j and g = -e_j, c = -p_j - max_step_j
in the g^T eta >= c convention of Eq. (16). Only c depends on the call. Their columns of
the output map at s_n are H_00 E (E = [+e_j, -e_j, ...], H_00 the command point's block of
H, or of H_ext), their block of Q is E^T H_00 E and their cross block with the window's
rows is (H F)_0^T E = C2^T E (H is symmetric), so the augmented Q, the command and
derivative maps are built once per window, and a call only sets q's and c's new entries
from p. The command is checked on these rows like on the others. With s = t and a policy
period dt, max_step = v dt bounds the executed commands' finite-difference speed
(command_n - command_{n-1}) / dt by v, which derivative rows alone do not: each step
solves a new window with a new xi.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Callable

import numpy as np

from kgrl_drake.kmp._checks import (as_float_array, check_constraints, check_points,
                                    check_reference, is_whole)
from kgrl_drake.kmp._linalg import Gt_apply, SpdFactor, blockdiag, psd_part
from kgrl_drake.kmp.errors import NonFiniteError, QpSolveError, ShapeError, XiSizeError
from kgrl_drake.kmp.kernels import SquaredExponential, block_kernel
from kgrl_drake.kmp.lcns import (check_derivative_constraints, check_settings,
                                 derivative_kernels, extended_output_map, raise_if_infeasible,
                                 stacked_rows)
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
    ``alpha``: the window's multipliers (F_w,). ``command_dot``: with derivative rows, the
    derivative d eta/ds of the prediction at s_n, checked against them (else None).
    ``window``: the window's reference indices
    (the rows of ``alpha`` are point-major: window position * (F + F_v) + f, a point's F
    position rows before its F_v derivative rows; ``LcNsKmp.alpha_`` instead stacks
    [alpha_p; alpha_v]); pass the whole result as the next
    step's ``warm_start`` to map the active set between any two windows.
    """

    command: np.ndarray
    solved: bool
    n_active: int
    alpha: np.ndarray
    window: np.ndarray | None = None
    command_dot: np.ndarray | None = None
    #: With ``max_step`` and a ``previous_command``: the multipliers of the step rows
    #: (2 per bounded output j: eta_j >= p_j - max_step_j, then -eta_j >= -p_j - max_step_j);
    #: else None.
    alpha_step: np.ndarray | None = None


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
    # With derivative rows: command_dot = d0 + D1 xi + D2 alpha, checked on G_v0 / c_v0.
    d0: np.ndarray | None = None
    D1: np.ndarray | None = None
    D2: np.ndarray | None = None
    Gv0: np.ndarray | None = None
    cv_0: np.ndarray | None = None
    # With max_step: the command point's blocks of H (D, D) that map a position multiplier
    # at s_n to the command (H00) and to its derivative (Hd0, derivative rows only), and
    # the maps with the step rows appended (built on first use, module docstring).
    H00: np.ndarray | None = None
    Hd0: np.ndarray | None = None
    stepped: "_Maps | None" = None


@dataclass
class _Window:
    sel: slice | np.ndarray     # the window's reference points; sel[0] is the command point
    idx: np.ndarray             # the same as indices
    maps: _Maps
    fallback: np.ndarray | None = None       # unmodulated constrained command (checked)
    fallback_alpha: np.ndarray | None = None
    fallback_dot: np.ndarray | None = None


class RecedingHorizonStepper:
    """LC-NS-KMP over a sliding window of ``horizon`` reference points (Algorithm 1).

    Parameters are those of :class:`~kgrl_drake.kmp.lcns.LcNsKmp` (``beta`` defaults to 1
    here), plus ``horizon`` h >= 1, ``precompute`` (True: build every window in
    ``__init__``; False: build a window on first use and keep it) and ``window``:
    ``"order"`` (points n .. n+h-1, the default for scalar inputs s (N,)) or
    ``"nearest"`` (the h reference points nearest to s_n, the default for vector inputs
    s (N, I); see the module docstring).

    ``solver``: ``"active-set"`` (the default here, kept for compatibility), ``"osqp"``
    (Drake ``MathematicalProgram`` + OSQP, the default of ``LcNsKmpSystem``) or
    ``"clarabel"``; each runs along :data:`kgrl_drake.kmp.qp.FALLBACK_CHAIN` and all give
    the same command to 1e-7. Every step solves on a working set of the window's rows
    (:func:`kgrl_drake.kmp.qp.solve_working_set`), warm-started from the previous step's
    active set, so the solver sees the few rows that bind (``kgrl bench kmp`` times both
    solvers per step). :meth:`with_solver` switches the solver and shares the windows.

    ``max_step`` (output_size,): optional per-output bound on the change of the command
    from the caller's ``previous_command`` (``step(n, xi, previous_command=p)``),
    |eta_j(s_n) - p_j| <= max_step_j; entries > 0, ``inf`` leaves an output unbounded
    (module docstring). None (the default) builds nothing for it: the steps are those of a
    stepper without the option, bit for bit.

    ``step(n, xi)`` is pure in n: the only state kept between calls is the built windows
    and the Drake programs, so a LeafSystem can hold n and the last command in its Context
    (and passes that command as ``previous_command``).

    Failure behaviour: if the QP fails, or the command violates a constraint of s_n by more
    than 1e-7 (checked on the command itself) even after an exact re-solve on its rows,
    ``step`` returns ``solved=False`` with the window's unmodulated constrained prediction
    (LC-KMP: no null space, A = (K + lam Sigma)^{-1}; xi is ignored), precomputed and
    checked the same way; if that fallback could not be verified, it raises
    ``QpSolveError``. Infeasible constraints raise :class:`InfeasibleConstraintsError` in
    ``__init__``. The step rows depend on the call, so the QP of a step may be infeasible
    with them (a previous command farther than max_step from every command the other rows
    allow): the step then fails the same way, ``solved=False``; the fallback is computed
    without the step rows and need not meet them, so a caller holds its previous command
    (as ``LcNsKmpSystem`` does), which meets them trivially.
    """

    def __init__(self, s, mu, sigma, *, horizon: int, l: float = 2.0, lam: float = 1.0,
                 beta: float = 1.0, G=None, c=None, solver: str = "active-set",
                 with_velocity: bool = False, kernel: Callable | None = None,
                 precompute: bool = True, window: str | None = None, G_v=None, c_v=None,
                 max_step=None):
        s, mu, sigma = check_reference(s, mu, sigma)
        if not is_whole(horizon):
            raise ShapeError("horizon", f"must be an int >= 1, got {horizon!r}")
        self.horizon = int(horizon)
        if window is None:
            window = "order" if s.ndim == 1 else "nearest"
        if window not in ("order", "nearest"):
            raise ShapeError("window", f"must be 'order' or 'nearest', got {window!r}")
        self.window = window
        (self.lam, self.beta, self.l, self.kernel, self.with_velocity,
         self.solver) = check_settings(mu, l=l, lam=lam, beta=beta, kernel=kernel,
                                       with_velocity=with_velocity, solver=solver, s=s)
        self.gamma = self.lam + self.beta
        D = mu.shape[1]
        self.s, self.mu, self.sigma = s, mu, sigma
        self._D = D
        self._O = D // 2 if self.with_velocity else D
        self.G, self.c = check_constraints(G, c, len(s), D)
        if self.G is not None:
            raise_if_infeasible(self.G, self.c, s)
        self.G_v, self.c_v = check_derivative_constraints(
            G_v, c_v, s, with_velocity=self.with_velocity, kernel=self.kernel, n_out=D)
        if self.G_v is not None and self.G is None:
            self.G, self.c = np.zeros((len(s), 0, D)), np.zeros((len(s), 0))
        self.n_velocity_constraints = 0 if self.G_v is None else self.G_v.shape[1]
        self.n_constraints = 0 if self.G is None else self.G.shape[1]
        self._rows_per_point = self.n_constraints + self.n_velocity_constraints
        self.max_step, self._E, self._step_slack = self._check_max_step(max_step, D)
        if self.max_step is not None and self.G is None:
            self.G, self.c = np.zeros((len(s), 0, D)), np.zeros((len(s), 0))
        stationary = isinstance(self.kernel, SquaredExponential) or getattr(
            self.kernel, "stationary", False)
        scalar = s.ndim == 1 or s.shape[1] == 1
        steps = np.diff(s.reshape(-1)) if scalar else np.zeros(0)
        self._uniform = bool(stationary and scalar and window == "order" and len(s) > 1 and
                             np.all(steps > 0) and
                             np.allclose(steps, steps[0], rtol=1e-9, atol=0.0))
        self._shared: dict[int, tuple] = {}
        self._qps: dict[int, NonNegativeQp] = {}
        self._windows: list[_Window | None] = [None] * len(s)
        if precompute:
            for n in range(len(s)):
                self._window(n)

    @staticmethod
    def _check_max_step(max_step, D: int):
        """(max_step (D,), E (D, 2k), slack (2k,)) of the bounded outputs, or Nones."""
        if max_step is None:
            return None, None, None
        try:
            m = np.array(np.atleast_1d(max_step), dtype=float)
        except (TypeError, ValueError) as err:
            raise ShapeError("max_step", f"cannot be converted to a float array ({err})") \
                from None
        if m.shape != (D,):
            raise ShapeError("max_step", f"expected {D} values (one per output), got shape "
                                         f"{m.shape}")
        if np.isnan(m).any():
            raise NonFiniteError("max_step", f"NaN at index {int(np.flatnonzero(np.isnan(m))[0])}")
        if (m <= 0).any():
            raise ShapeError("max_step", f"every entry must be > 0 (inf: unbounded), got {m}")
        bounded = np.flatnonzero(np.isfinite(m))
        if not len(bounded):
            raise ShapeError("max_step", "every entry is inf; pass None for no step bound")
        E = np.zeros((D, 2 * len(bounded)))
        E[bounded, 0::2] = np.eye(len(bounded))
        E[bounded, 1::2] = -np.eye(len(bounded))
        m.setflags(write=False)
        return m, E, np.repeat(m[bounded], 2)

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

    @property
    def input_dim(self) -> int | None:
        """I for vector inputs s (N, I), None for scalar inputs s (N,)."""
        return None if self.s.ndim == 1 else self.s.shape[1]

    def nearest(self, x) -> int:
        """The index n of the reference input nearest to ``x`` (Euclidean distance; a
        number for scalar inputs, an (I,) vector for vector inputs)."""
        if self.s.ndim == 1:
            arr = as_float_array("x", x, (0, 1))
            if arr.size != 1:
                raise ShapeError("x", f"expected one number for the scalar inputs of s, got "
                                      f"shape {arr.shape}")
            return int(np.abs(self.s - float(arr.reshape(-1)[0])).argmin())
        xa = np.asarray(x, dtype=float) if isinstance(x, np.ndarray) else None
        if xa is None or xa.shape != self.s.shape[1:] or not np.isfinite(xa).all():
            xa = check_points("x", np.reshape(as_float_array("x", x, (1, 2)), (1, -1)),
                              self.s, "1")[0]
        d = self.s - xa
        return int(np.einsum("ni,ni->n", d, d).argmin())

    def window_indices(self, n: int) -> np.ndarray:
        """The reference indices of window n; the first is n, where the command is."""
        return self._window(int(n)).idx.copy()

    def _select(self, n: int):
        """(selector, indices) of window n."""
        if self.window == "order":
            stop = min(n + self.horizon, self.n_steps)
            return slice(n, stop), np.arange(n, stop)
        d = self.s - self.s[n]
        dist = np.einsum("ni,ni->n", d, d) if d.ndim == 2 else d * d
        dist[n] = -1.0                                   # n first, then by distance
        idx = np.argsort(dist, kind="stable")[:self.horizon]
        return idx, idx

    # ---- precomputation ---------------------------------------------------------------
    def _kern(self, a, b):
        return block_kernel(self.kernel, a, b, self._O, self.with_velocity)

    def _kernels(self, sel):
        """(K_w, K^_w, K_) for the window; shared across full windows on a uniform grid."""
        sw = self.s[sel]
        h = len(sw)
        if self._uniform and h in self._shared:
            return self._shared[h]
        mats = (self._kern(sw, sw), self._kern(sw, sw[:1]), self._kern(sw[:1], sw[:1]))
        if self._uniform:
            self._shared[h] = mats
        return mats

    def _window(self, n: int) -> _Window:
        """Build window n: its maps for gamma = lam + beta and its fallback command."""
        win = self._windows[n]
        if win is not None:
            return win
        sel, idx = self._select(n)
        maps = self._maps(sel, self.gamma, self.beta)
        win = _Window(sel, idx, maps)
        # The fallback is LC-KMP without null space (A = (K + lam Sigma)^{-1}, xi unused):
        # with beta = 0 those are the maps above.
        if not self._rows_per_point:
            win.fallback, win.fallback_alpha = maps.c0, np.zeros(0)
        else:
            fb = maps if self.beta == 0 else self._maps(sel, self.lam, 0.0)
            res = self._solve(fb, np.zeros(self._D), None)
            if res is None:
                fb = self._maps(sel, self.lam, 0.0, robust=True)
                res = self._solve(fb, np.zeros(self._D), None)
            if res is not None:
                win.fallback, win.fallback_alpha, win.fallback_dot = res
        self._windows[n] = win
        return win

    def _maps(self, sel, g: float, b: float, robust: bool = False) -> _Maps:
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
        if self.G_v is not None:
            return self._maps_derivative(sel, g, b, robust)
        D, F = self._D, self.n_constraints
        K, Khat, Klow = self._kernels(sel)
        sig_w = self.sigma[sel]
        h = len(sig_w)
        n0 = sel.start if isinstance(sel, slice) else int(sel[0])     # the command point
        Sig = blockdiag(sig_w)
        mu_w = self.mu[sel].reshape(-1)
        Klow_inv = np.linalg.inv(Klow)
        fac = SpdFactor(K + g * Sig)
        Z0 = Sig if robust else Sig[:, :D]                  # Sigma (or its first block)
        nz = Z0.shape[1]
        parts = [Z0, Khat, mu_w[:, None]]
        if F and not robust:
            G_w = self.G[sel]                                # (h, F, D)
            parts.insert(0, self._sigma_g(sig_w, G_w))       # Sigma G, (hD, hF)
        Y = fac.half_solve(np.hstack(parts))
        k0 = h * F if F and not robust else 0
        XZ, XK, Xm = Y[:, k0:k0 + nz], Y[:, k0 + nz:k0 + nz + D], Y[:, -1]
        # m at the points of XZ's columns; xi moves it through Mxi = b Sigma A K^ K_^{-1}.
        m = (mu_w if robust else self.mu[n0]) - g * (XZ.T @ Xm)
        Mxi = b * ((XZ.T @ XK) @ Klow_inv)
        maps = _Maps(c0=m[:D], C1=Mxi[:D], robust=robust)
        H = psd_part(Sig - g * (XZ.T @ XZ)) if robust else None
        if self.max_step is not None:      # H_00 = Sigma_0 - g (Sigma A Sigma)_00
            maps.H00 = H[:D, :D] if robust else sig_w[0] - g * (XZ.T @ XZ)
        if not F:
            if self.max_step is not None:  # the step rows only
                maps.C2, maps.Q = np.zeros((D, 0)), np.zeros((0, 0))
                maps.q0, maps.Q1 = np.zeros(0), np.zeros((0, D))
                maps.G0, maps.c_0 = np.zeros((0, D)), np.zeros(0)
            return maps
        G_w = self.G[sel]
        maps.G0, maps.c_0 = self.G[n0], self.c[n0]
        C = self.c[sel].reshape(-1)
        if robust:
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
            Gt_mu = np.einsum("nfd,nd->nf", G_w, self.mu[sel]).reshape(-1)
            maps.q0 = Gt_mu - C - g * (XG.T @ Xm)
            maps.Q1 = b * ((XG.T @ XK) @ Klow_inv)
        maps.Q = 0.5 * (Q + Q.T)
        return maps

    def _maps_derivative(self, sel, g: float, b: float, robust: bool) -> _Maps:
        """The window's maps with derivative rows (module docstring): the explicit map
        of [eta; eta_dot] at the window's points from one Cholesky factor of K + g Sigma
        (``robust``: made PSD)."""
        D = self._D
        sw = self.s[sel]
        h = len(sw)
        n0 = sel.start if isinstance(sel, slice) else int(sel[0])
        K, Khat, Klow = self._kernels(sel)
        _, Db, Dab = derivative_kernels(self.kernel, sw, sw, D)
        Da_hat = derivative_kernels(self.kernel, sw, sw[:1], D)[0]              # (hD, D)
        Sig = blockdiag(self.sigma[sel])
        mu_w = self.mu[sel].reshape(-1)
        Klow_inv = np.linalg.inv(Klow)
        fac = SpdFactor(K + g * Sig)
        Y = fac.half_solve(np.hstack([Sig, Db, Khat, mu_w[:, None]]))
        hd = h * D
        Zs, Zd, XK, Xm = Y[:, :hd], Y[:, hd:2 * hd], Y[:, 2 * hd:2 * hd + D], Y[:, -1]
        H = extended_output_map(Sig, Zs, Zd, Dab, g)
        if robust:
            H = psd_part(H)
        # y = [eta; eta_dot] at the window's points: y0 + Y1 xi + H F alpha.
        y0 = np.concatenate([mu_w - g * (Zs.T @ Xm), Zd.T @ Xm])
        Y1 = np.vstack([b * (Zs.T @ XK), (b / g) * (Da_hat - Zd.T @ XK)]) @ Klow_inv
        Fb = stacked_rows(self.G[sel], self.G_v[sel])
        HF = H @ Fb
        # Rows of alpha point-major over [position rows, derivative rows] of each point.
        order = self._row_order(h)
        HF, Fb = HF[:, order], Fb[:, order]
        C = np.concatenate([self.c[sel].reshape(-1), self.c_v[sel].reshape(-1)])[order]
        maps = _Maps(c0=y0[:D], C1=Y1[:D], robust=robust)
        maps.C2, maps.d0, maps.D1, maps.D2 = HF[:D], y0[hd:hd + D], Y1[hd:hd + D], HF[hd:hd + D]
        maps.G0, maps.c_0 = self.G[n0], self.c[n0]
        maps.Gv0, maps.cv_0 = self.G_v[n0], self.c_v[n0]
        if self.max_step is not None:
            maps.H00, maps.Hd0 = H[:D, :D], H[hd:hd + D, :D]
        Q = Fb.T @ HF
        maps.Q = 0.5 * (Q + Q.T)
        maps.q0 = Fb.T @ y0 - C
        maps.Q1 = Fb.T @ Y1
        return maps

    def _row_order(self, h: int) -> np.ndarray:
        """Permutation from [all position rows; all derivative rows] to point-major rows
        (point i: its F position rows, then its F_v derivative rows)."""
        F, Fv = self.n_constraints, self.n_velocity_constraints
        pos = np.arange(h * F).reshape(h, F)
        der = h * F + np.arange(h * Fv).reshape(h, Fv)
        return np.hstack([pos, der]).reshape(-1)

    @staticmethod
    def _sigma_g(sig_w, G_w) -> np.ndarray:
        return blockdiag(np.swapaxes(SG_blocks(sig_w, G_w), 1, 2))

    def _stepped(self, maps: _Maps) -> _Maps:
        """``maps`` with the step rows appended (module docstring); q0 and c_0 hold the
        rows' terms for previous_command = 0 and max_step = 0 (:meth:`_with_previous`)."""
        if maps.stepped is None:
            E = self._E
            C2E = maps.C2.T @ E                                   # (H F)_0^T E
            Qe = E.T @ maps.H00 @ E
            st = copy.copy(maps)
            st.C2 = np.hstack([maps.C2, maps.H00 @ E])
            Q = np.block([[maps.Q, C2E], [C2E.T, 0.5 * (Qe + Qe.T)]])
            st.Q = Q
            st.q0 = np.concatenate([maps.q0, E.T @ maps.c0])
            st.Q1 = np.vstack([maps.Q1, E.T @ maps.C1])
            st.G0 = np.vstack([maps.G0, E.T])
            st.c_0 = np.concatenate([maps.c_0, np.zeros(E.shape[1])])
            if maps.D2 is not None:
                st.D2 = np.hstack([maps.D2, maps.Hd0 @ E])
            st.stepped = None
            maps.stepped = st
        return maps.stepped

    def _with_previous(self, stepped: _Maps, previous: np.ndarray) -> _Maps:
        """The step rows' c = E^T p - max_step for the previous command p: it enters c_0
        and, as q = F^T m - C, q0."""
        ce = self._E.T @ previous - self._step_slack
        k = len(ce)
        out = copy.copy(stepped)
        out.q0 = stepped.q0.copy()
        out.q0[-k:] -= ce
        out.c_0 = stepped.c_0.copy()
        out.c_0[-k:] = ce
        return out

    def _qp(self, size: int) -> NonNegativeQp:
        if size not in self._qps:
            self._qps[size] = NonNegativeQp(size, self.solver)
        return self._qps[size]

    def _solve(self, maps: _Maps, xi: np.ndarray, active):
        """The command and alpha of Eq. (16) for ``xi``, checked on the command itself:
        (command, alpha), or None when the QP fails or the command misses a constraint
        of s_n by more than ``ACCEPT_TOL`` (with derivative rows: (command, alpha,
        command_dot), the derivative checked the same way)."""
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
        if not (np.all(np.isfinite(out)) and
                (maps.G0 @ out - maps.c_0).min(initial=np.inf) >= -ACCEPT_TOL):
            return None
        if maps.D2 is None:
            return out, sol.alpha, None
        dot = maps.d0 + maps.D1 @ xi + maps.D2 @ sol.alpha
        if np.all(np.isfinite(dot)) and (maps.Gv0 @ dot - maps.cv_0).min() >= -ACCEPT_TOL:
            return out, sol.alpha, dot
        return None

    def with_solver(self, solver: str) -> "RecedingHorizonStepper":
        """This stepper with another dual-QP solver (``"osqp"``, ``"clarabel"`` or
        ``"active-set"``); the precomputed windows are shared."""
        other = copy.copy(self)
        other.solver = check_solver(solver)
        other._qps = {}
        return other

    # ---- the step ---------------------------------------------------------------------
    def step(self, n: int, xi, warm_start=None, previous_command=None) -> StepResult:
        """Algorithm 1 steps 8-12 at index n with null-space action ``xi`` (xi_size,).

        ``xi`` is the desired output at s_n (an absolute target, as in Eq. 13: xi = mu_n
        leaves the prediction almost unchanged). ``warm_start``: optionally the previous
        :class:`StepResult` (its active rows seed the solver on the reference points both
        windows share, whatever the windows), or the ``StepResult.alpha`` of step n-1 of
        ``window="order"`` windows (shifted by one point). A ``solved`` command meets the
        constraints of s_n to 1e-7, checked on the command.

        ``previous_command`` (output_size,): with ``max_step``, the command executed last;
        the command then also meets |eta_j(s_n) - previous_j| <= max_step_j to 1e-7
        (``StepResult.alpha_step``). None: no step rows (the first step of a trajectory).
        """
        if not is_whole(n, 0) or n >= self.n_steps:
            raise ShapeError("n", f"step index must be an int in [0, {self.n_steps}), got {n!r}")
        xi = as_float_array("xi", None if xi is None else np.atleast_1d(xi), (1, 2)).reshape(-1)
        if xi.shape != (self._D,):
            raise XiSizeError("xi", f"expected {self._D} values (one null-space action at "
                                    f"s_n), got shape {np.shape(xi)}")
        prev = None
        if previous_command is not None:
            if self.max_step is None:
                raise ShapeError("previous_command", "given, but this stepper has no "
                                                     "max_step (no step rows to build)")
            prev = np.asarray(previous_command, dtype=float)
            if prev.shape != (self._D,) or not np.all(np.isfinite(prev)):
                prev = as_float_array("previous_command", np.atleast_1d(previous_command),
                                      (1,))
                if prev.shape != (self._D,):
                    raise ShapeError("previous_command", f"expected {self._D} values, got "
                                                         f"shape {prev.shape}")
        win = self._window(int(n))
        maps = win.maps
        if not self._rows_per_point and prev is None:
            return StepResult(maps.c0 + maps.C1 @ xi, True, 0, np.zeros(0), win.idx)
        active = None
        F = self._rows_per_point
        if isinstance(warm_start, StepResult) and warm_start.window is not None:
            # The previous window's active rows, on the points this window shares with it.
            was = np.asarray(warm_start.alpha, float).reshape(len(warm_start.window), F) > 0
            pos = np.full(self.n_steps, -1)
            pos[win.idx] = np.arange(len(win.idx))
            here = pos[warm_start.window]
            keep = here >= 0
            act = np.zeros((len(win.idx), F), dtype=bool)
            act[here[keep]] = was[keep]
            active = act.reshape(-1)
        elif warm_start is not None:
            # alpha of window n-1 (points n-1 .. ): drop point n-1, pad the new last point.
            size = len(maps.q0)
            if isinstance(warm_start, StepResult):
                warm_start = warm_start.alpha
            # A hint of any length (its support is shifted onto this window), but numbers.
            prev_alpha = as_float_array("warm_start", np.ravel(warm_start), 1)[F:]
            active = np.zeros(size, dtype=bool)
            active[:min(len(prev_alpha), size)] = prev_alpha[:size] > 0
        if prev is None:
            res = self._solve(maps, xi, active)
            if res is None and not maps.robust:
                # Rounding broke the fast form of this window: rebuild it with an explicit
                # PSD output map, once, and keep it.
                win.maps = maps = self._maps(win.sel, self.gamma, self.beta, True)
                res = self._solve(maps, xi, active)
        else:
            res = self._solve_stepped(win, xi, active, prev, warm_start)
        if res is not None:
            out, alpha, dot = res
            n_active = int(np.count_nonzero(alpha))
            if prev is None:
                return StepResult(out, True, n_active, alpha, win.idx, dot)
            n_rows = len(win.maps.q0)
            return StepResult(out, True, n_active, alpha[:n_rows], win.idx, dot,
                              alpha[n_rows:])
        if win.fallback is None:
            raise QpSolveError(f"solver: window n={n} failed and its unmodulated constrained "
                               f"prediction could not be verified")
        return StepResult(win.fallback.copy(), False,
                          int(np.count_nonzero(win.fallback_alpha)), win.fallback_alpha.copy(),
                          win.idx, None if win.fallback_dot is None else win.fallback_dot.copy())

    def _solve_stepped(self, win: _Window, xi, active, prev, warm_start):
        """:meth:`_solve` with the step rows for the previous command ``prev`` appended
        (their multipliers last), with the same one-time robust rebuild of the window."""
        k = self._E.shape[1]
        act = np.zeros(len(win.maps.q0) + k, dtype=bool)
        if active is not None:
            act[:len(active)] = active
        seed = getattr(warm_start, "alpha_step", None)
        if seed is not None and len(seed) == k:
            act[-k:] = np.asarray(seed) > 0
        res = self._solve(self._with_previous(self._stepped(win.maps), prev), xi, act)
        if res is None and not win.maps.robust:
            win.maps = self._maps(win.sel, self.gamma, self.beta, True)
            res = self._solve(self._with_previous(self._stepped(win.maps), prev), xi, act)
        return res

    def step_at(self, x, xi, warm_start=None, previous_command=None) -> StepResult:
        """The state-driven step: :meth:`step` at the reference point nearest to the
        current input ``x`` (:meth:`nearest`; (I,) for vector inputs). ``xi`` is placed at
        that point and the command is E[eta] there; pass the previous result as
        ``warm_start`` (and, with ``max_step``, the executed command as
        ``previous_command``)."""
        return self.step(self.nearest(x), xi, warm_start=warm_start,
                         previous_command=previous_command)
