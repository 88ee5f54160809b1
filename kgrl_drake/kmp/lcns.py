"""KMP, LC-KMP, NS-KMP and LC-NS-KMP: paper Eq. (15) and (16), corrected as derived in
``docs/lc-ns-kmp.md`` (A = (K + gamma Sigma)^{-1}, gamma = lambda + beta).

Prediction (Eq. 15)::

    E[eta(s*)] = k* A mu + k* A Sigma G alpha + (beta/gamma) (k^* - k* A K^) K_^{-1} xi

alpha >= 0 solves the dual QP (Eq. 16) of :mod:`kgrl_drake.kmp.qp` with
Q = G^T K A Sigma G and q = G^T m - C, m the unconstrained prediction at the references.

Implementation identities (from (K + gamma Sigma) A = I, so K A = I - gamma Sigma A):
``K A Sigma = Sigma - gamma Sigma A Sigma`` (symmetric, used for Q), and
``m = mu - gamma Sigma A mu + beta Sigma A K^ K_^{-1} xi``. The last term shows the
uncertainty-awareness: xi acts through Sigma, so it moves the output where Sigma is large.

Which problem is solved:

- ``xi is None``: no null-space term, A = (K + lambda Sigma)^{-1} (beta is not used): KMP
  without constraints, LC-KMP with ``G, c``.
- ``xi`` given: the full LC-NS-KMP with gamma = lambda + beta. With beta = 0 it reduces to
  LC-KMP; with xi = 0 it is LC-KMP with regularisation gamma (the primal's beta term
  pulls w to 0); without constraints it is NS-KMP.

Derivative constraints ``G_v, c_v``: g_v^T eta_dot(s_n) >= c_v on the derivative
eta_dot = d eta/ds of the position output (scalar inputs), through the analytic derivative
kernel (Da = dk/da, Db = dk/db, Dab = d2k/da db between the references). With u_v = G_v
alpha_v the weights gain z = A (Sigma G alpha_p - Db u_v / gamma) and the prediction gains
(1/gamma) dk/db(s*, s) u_v; at the references::

    eta     = m      + Sigma G alpha_p - gamma Sigma z
    eta_dot = m_dot  + Da z + Dab u_v / gamma

which is linear in alpha = [alpha_p; alpha_v] with the symmetric PSD map
H_ext = [[K A Sigma, Sigma A Db], [Da A Sigma, (Dab - Da A Db) / gamma]]; the dual QP
(Eq. 16) keeps its form with Q = F^T H_ext F, F = blockdiag(G, G_v) (derivation:
``docs/lc-ns-kmp.md``).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import scipy.linalg as sla

from kgrl_drake.kmp._checks import (as_float_array, check_constraints, check_points,
                                    check_positive, check_reference, format_input)
from kgrl_drake.kmp._linalg import (Gt_apply, SpdFactor, blockdiag, blockdiag_apply,
                                    pivoted_cholesky, psd_part)
from kgrl_drake.kmp.errors import (InfeasibleConstraintsError, KmpInputError, NonFiniteError,
                                   QpSolveError, ShapeError, XiSizeError)
from kgrl_drake.kmp.kernels import SquaredExponential, block_kernel, kernel_values, supports_velocity
from kgrl_drake.kmp.qp import (ACCEPT_TOL, UNCERTIFIED, NonNegativeQp, QpSolution, check_solver,
                               solve_working_set)

# With more dual rows than this, LcNsKmp solves the QP on a working set (see
# LcNsKmp._solve_working_set); rows added per round at most.
WORKING_SET_MIN_ROWS = 100
WORKING_SET_BATCH = 200
# The working set starts from the support found on a low-rank model of the same dual QP
# (LcNsKmp._support_guess): k ~ V V^T by pivoted Cholesky to this relative tolerance, used
# only while its rank stays below this fraction of N.
GUESS_RTOL = 1e-14
GUESS_MAX_RANK_FRACTION = 1.0 / 3.0
# A working-set QP with more rows than this and no warm start goes to the chosen solver.
COLD_ROWS_FOR_SOLVER = 50
# A query input within this (relative) distance of a reference input is that reference
# point: it gets the output at the references, the one the constraints are checked on.
REFERENCE_MATCH_RTOL = 1e-12


@dataclass
class _Fit:
    """Everything of one gamma that does not depend on xi: the factor of K + gamma Sigma,
    A mu, m0 = K A mu = mu - gamma Sigma A mu (the unconstrained output at the references)
    and the columns of P = K A Sigma G = Sigma G - gamma Sigma A Sigma G (the output's
    response to alpha at the references), built on demand and cached.

    ``H``: None, or the explicit H = K A Sigma made positive semi-definite
    (:func:`~kgrl_drake.kmp._linalg.psd_part`), then P = H G. Built only when rounding in
    an ill-conditioned K + gamma Sigma broke the fast path: with a PSD H the dual Q = G^T
    H G is PSD and the output m + H G alpha has exactly the constraint values the QP
    sees."""

    gamma: float
    fac: SpdFactor
    A_mu: np.ndarray
    m0: np.ndarray
    # Columns of X = L^{-1} Sigma G (L L^T = K + gamma Sigma): X_store[:, X_index[row]].
    X_index: dict = field(default_factory=dict)
    X_store: np.ndarray | None = None
    P_cols: dict = field(default_factory=dict)
    Q: np.ndarray | None = None        # the full symmetrised Q = G^T P, on demand
    H: np.ndarray | None = None
    # Y (p, NF) with Y^T Y ~ Q from a low-rank kernel (LcNsKmp._support_guess); False if
    # not available for this problem, None before the first use.
    guess_Y: np.ndarray | bool | None = None
    # The explicit forms of H tried so far (make_robust), the current one last.
    forms: list = field(default_factory=list)

    #: The explicit forms of H, in the order they are tried. Each is exact in exact
    #: arithmetic; they round differently. "product" is K (A Sigma): where Sigma >> K the
    #: "difference" Sigma - gamma Sigma A Sigma cancels two large terms, and its rounding
    #: left eigenvalues that psd_part clipped, so the dual solved was another problem
    #: (measured: Sigma with 1e-12 and 1e6 on one diagonal, l = 30: outputs 24 % of their
    #: size off the exact optimum; the product 9e-5). The difference is kept for where the
    #: product's solve fails (a rotated Sigma, indefinite by rounding, l = 0.1).
    ROBUST_FORMS = ("product", "difference")

    def next_form(self) -> str | None:
        return next((f for f in self.ROBUST_FORMS if f not in self.forms), None)

    def make_robust(self, sigma: np.ndarray, K: np.ndarray, form: str) -> None:
        """Switch to an explicit PSD H = K A Sigma of ``form`` (drops the caches)."""
        if form == "product":
            H = K @ self.fac.solve(blockdiag(sigma))
        else:
            Z = self.fac.half_solve(blockdiag(sigma))          # L^{-1} Sigma
            H = blockdiag(sigma) - self.gamma * (Z.T @ Z)
        self.H = psd_part(H)
        self.forms.append(form)
        self.P_cols, self.Q = {}, None


@dataclass
class _DerivativeFit(_Fit):
    """A :class:`_Fit` of a model with derivative constraints: also the unconstrained
    derivative at the references ``m0_dot = Da A mu`` and, once rounding broke the fast
    path, the explicit PSD map ``H_ext`` (2 N D square) of [eta; eta_dot] at the references
    (module docstring); ``H`` is then its position block."""

    Da: np.ndarray | None = None
    Db: np.ndarray | None = None
    Dab: np.ndarray | None = None
    m0_dot: np.ndarray | None = None
    H_ext: np.ndarray | None = None

    ROBUST_FORMS = ("difference",)   # the extended map, from the factor's own solves

    def make_robust(self, sigma: np.ndarray, K: np.ndarray, form: str) -> None:
        S = blockdiag(sigma)
        Z = self.fac.half_solve(S)                             # L^{-1} Sigma
        Y = self.fac.half_solve(self.Db)                       # L^{-1} Db
        self.H_ext = psd_part(extended_output_map(S, Z, Y, self.Dab, self.gamma))
        nd = len(S)
        self.H = self.H_ext[:nd, :nd]
        self.forms.append(form)
        self.P_cols, self.Q = {}, None


def point_infeasibility(G: np.ndarray, c: np.ndarray) -> list[int]:
    """Reference points n whose own rows G[n] eta >= c[n] have no solution eta (an LP per
    distinct (G_n, c_n); most problems share one row set)."""
    from scipy.optimize import linprog

    bad = []
    cache: dict[bytes, bool] = {}
    for n in range(G.shape[0]):
        if G.shape[1] == 0:
            continue
        key = G[n].tobytes() + c[n].tobytes()
        if key not in cache:
            # A witness first: the least-norm solution of G_n eta = c_n meets every row
            # when the rows are independent (a box, a half-plane); the LP decides the rest.
            eta = np.linalg.lstsq(G[n], c[n], rcond=None)[0]
            if np.all(G[n] @ eta >= c[n] - 1e-12 * max(1.0, float(np.abs(c[n]).max()))):
                cache[key] = False
                continue
            o = G.shape[2]
            # Feasibility LP: min 0 s.t. -G_n eta <= -c_n, eta free.
            res = linprog(np.zeros(o), A_ub=-G[n], b_ub=-c[n], bounds=[(None, None)] * o,
                          method="highs")
            cache[key] = res.status == 2          # 2: infeasible
        if cache[key]:
            bad.append(n)
    return bad


def raise_if_infeasible(G: np.ndarray, c: np.ndarray, s: np.ndarray | None = None,
                        offset: int = 0, field: str = "G", what: str = "eta") -> None:
    bad = point_infeasibility(G, c)
    if bad:
        F = G.shape[1]
        rows = [(n + offset) * F + f for n in bad for f in range(F)]
        where = ", ".join(f"n={n + offset}" + (f" (s={format_input(s[n])})" if s is not None
                                                 else "")
                          for n in bad[:5])
        more = f" and {len(bad) - 5} more" if len(bad) > 5 else ""
        raise InfeasibleConstraintsError(
            field, f"constraints are infeasible at reference point(s) {where}{more}: no "
                   f"output satisfies g_(n,f)^T {what} >= c_(n,f) for f = 0..{F - 1} there",
            points=[n + offset for n in bad], rows=rows)



def check_length(l, s: np.ndarray):
    """The kernel's l: a number > 0, or for vector inputs s (N, I) an (I,) array of them
    (one per input dimension). Returns a float or a tuple of floats."""
    if np.ndim(l) == 0:
        return check_positive("l", l)
    arr = as_float_array("l", l, 1)
    if s.ndim == 1:
        raise ShapeError("l", f"per-dimension length parameters need vector inputs s (N, I); "
                              f"s is 1-D, give one number, got shape {arr.shape}")
    if arr.shape != (s.shape[1],):
        raise ShapeError("l", f"expected shape ({s.shape[1]},) (one per input dimension of s), "
                              f"got {arr.shape}")
    if np.any(arr <= 0):
        raise KmpInputError("l", f"must be > 0, got {arr.tolist()}")
    return tuple(float(v) for v in arr)


def check_settings(mu, *, l, lam, beta, kernel, with_velocity, solver, s=None):
    """Validate the settings shared by :class:`LcNsKmp` and the receding-horizon stepper.

    Returns ``(lam, beta, l, kernel, with_velocity, solver)``; ``kernel`` defaults to
    ``SquaredExponential(l)``. With velocity outputs ``mu`` must hold [position; velocity],
    and the input ``s`` must be a scalar (N,) or (N, 1): d eta/ds of a vector input is
    not one output.
    """
    lam = check_positive("lam", lam)
    beta = check_positive("beta", beta, allow_zero=True)
    l = check_length(l, np.zeros(0) if s is None else s)
    kernel = SquaredExponential(l) if kernel is None else kernel
    if not callable(kernel):
        raise ShapeError("kernel", f"must be callable, got {type(kernel).__name__}")
    if with_velocity not in (True, False):  # bool("no") is True
        raise ShapeError("with_velocity", f"expected True or False, got {with_velocity!r}")
    with_velocity = bool(with_velocity)
    if with_velocity and s is not None and s.ndim == 2 and s.shape[1] != 1:
        raise ShapeError("with_velocity", f"needs a scalar input s (N,); d eta/ds is not "
                                          f"defined for the {s.shape[1]}-D inputs of s")
    if with_velocity and not supports_velocity(kernel):
        raise ShapeError("kernel", "with_velocity=True needs d_a, d_b and d_ab methods")
    D = mu.shape[1]
    if with_velocity and D % 2:
        raise ShapeError("mu", f"with_velocity=True needs [position; velocity] columns "
                               f"(an even number), got {D}")
    return lam, beta, l, kernel, with_velocity, check_solver(solver)

def check_derivative_constraints(G_v, c_v, s: np.ndarray, *, with_velocity: bool, kernel,
                                 n_out: int):
    """Validate derivative rows g_v^T eta_dot(s_n) >= c_v (shared by :class:`LcNsKmp` and
    the stepper): (G_v (N, F_v, D), c_v (N, F_v)) or (None, None). Each point's rows must
    be feasible on their own."""
    if G_v is None and c_v is None:
        return None, None
    if G_v is None or c_v is None:
        raise ShapeError("G_v" if G_v is None else "c_v", "G_v and c_v must be given together")
    if s.ndim == 2 and s.shape[1] != 1:
        raise ShapeError("G_v", f"derivative constraints need a scalar input s (N,); d eta/ds "
                                f"is not defined for the {s.shape[1]}-D inputs of s")
    if with_velocity:
        raise ShapeError("G_v", "with_velocity=True already outputs d eta/ds as columns of "
                                "mu: constrain them with G")
    if not supports_velocity(kernel):
        raise ShapeError("kernel", "derivative constraints G_v need d_a, d_b and d_ab methods")
    try:
        Gv, cv = check_constraints(G_v, c_v, len(s), n_out)
    except (ShapeError, NonFiniteError) as err:  # the same checks, named for G_v / c_v
        raise type(err)(err.field + "_v", str(err).split(": ", 1)[1]) from None
    raise_if_infeasible(Gv, cv, s, field="G_v", what="eta_dot")
    return Gv, cv


def derivative_kernels(kernel, a: np.ndarray, b: np.ndarray, n_out: int):
    """(Da, Db, Dab): dk/da, dk/db and d2k/da db between the scalar inputs ``a`` and
    ``b``, each kron I_{n_out} (the derivative kernels of the module docstring)."""
    eye = np.eye(n_out)
    return tuple(np.kron(np.asarray(fn(a, b), float), eye)
                 for fn in (kernel.d_a, kernel.d_b, kernel.d_ab))


def extended_output_map(S: np.ndarray, Z: np.ndarray, Y: np.ndarray, Dab: np.ndarray,
                        gamma: float) -> np.ndarray:
    """H_ext = [[K A Sigma, Sigma A Db], [Da A Sigma, (Dab - Da A Db) / gamma]], the map of
    [eta; eta_dot] at the references (module docstring), from Z = L^{-1} Sigma and
    Y = L^{-1} Db with L L^T = K + gamma Sigma (K A Sigma = Sigma - gamma Sigma A Sigma).
    Symmetric; not made PSD here."""
    return np.block([[S - gamma * (Z.T @ Z), Z.T @ Y],
                     [Y.T @ Z, (Dab - Y.T @ Y) / gamma]])


def stacked_rows(G: np.ndarray, G_v: np.ndarray) -> np.ndarray:
    """F = blockdiag(G_bar, G_v_bar) with G_bar = blockdiag(G_n^T): (2 N D, N (F + F_v)),
    the columns [all position rows; all derivative rows]."""
    Gp, Gv = blockdiag(np.swapaxes(G, 1, 2)), blockdiag(np.swapaxes(G_v, 1, 2))
    return np.block([[Gp, np.zeros((len(Gp), Gv.shape[1]))],
                     [np.zeros((len(Gv), Gp.shape[1])), Gv]])


class LcNsKmp:
    """LC-NS-KMP fitted once to a reference trajectory, predicted many times (Eq. 15/16).

    Parameters
    ----------
    s, mu, sigma:
        Reference inputs (N,) strictly increasing, or vectors (N, I) pairwise distinct (a
        state-driven KMP: queries are then (Q, I), ``s_xi`` (M, I)), means (N, D),
        covariances (N, D, D), with
        D = O, or D = 2 O when ``with_velocity=True``: then ``mu[n] = [position; velocity]``
        and ``sigma[n]`` is the joint 2O x 2O covariance of both (e.g. GMR on
        demonstrations augmented with their time derivatives).
    l, kernel:
        Squared-exponential kernel exp(-l ||s_i - s_j||^2) unless ``kernel`` is given; for
        vector inputs ``l`` may be an (I,) array, exp(-sum_i l_i (s_i - s_j)_i^2). Any
        callable ``kernel(a, b) -> (P, Q)`` on inputs (P,)/(Q,) or (P, I)/(Q, I) (with
        ``d_a``, ``d_b``, ``d_ab``
        methods for velocities, see :mod:`kgrl_drake.kmp.kernels`).
    lam, beta:
        lambda (> 0) and the null-space weight beta (>= 0); gamma = lam + beta.
    G, c:
        Constraints g_{n,f}^T eta(s_n) >= c_{n,f}: G (N, F, D), c (N, F), or G (F, D), c (F,)
        shared by every point. Rows act on the full output (position and velocity).
    solver:
        ``"osqp"`` (default), ``"clarabel"`` or ``"active-set"`` for the dual QP (Eq. 16).
    working_set:
        Solve the dual QP by constraint generation: a Drake QP over a growing working set of
        rows (those violated so far), exact at convergence, and only the needed columns of Q
        are built. ``None`` (default): on when N F > 100. ``False``: the full dense QP, the
        reference path.
    G_v, c_v:
        Derivative (velocity) constraints g_v^T eta_dot(s_n) >= c_v on d eta/ds of the
        position output: G_v (N, F_v, D) or (F_v, D), c_v (N, F_v) or (F_v,). Scalar inputs
        s and ``with_velocity=False`` only (with ``with_velocity=True`` the velocity is an
        output column: constrain it with ``G``). May be mixed with ``G, c`` in one QP;
        ``alpha_`` is then [alpha_p (N F); alpha_v (N F_v)], and the full dense QP is
        solved. :meth:`predict_with_derivative` returns eta_dot, checked at the references.
    """

    def __init__(self, s, mu, sigma, *, l: float = 2.0, lam: float = 1.0, beta: float = 0.0,
                 G=None, c=None, solver: str = "osqp", with_velocity: bool = False,
                 kernel: Callable | None = None, working_set: bool | None = None,
                 G_v=None, c_v=None):
        s, mu, sigma = check_reference(s, mu, sigma)
        (self.lam, self.beta, self.l, self.kernel, self.with_velocity,
         self.solver) = check_settings(mu, l=l, lam=lam, beta=beta, kernel=kernel,
                                       with_velocity=with_velocity, solver=solver, s=s)
        D = mu.shape[1]
        self.s, self.mu, self.sigma = s, mu, sigma
        self.n_points = len(s)
        self.output_size = D
        self.n_outputs = D // 2 if self.with_velocity else D  # O of the block kernel
        self.G, self.c = check_constraints(G, c, self.n_points, D)
        self.G_v, self.c_v = self._check_derivative_constraints(G_v, c_v)
        self.n_velocity_constraints = 0 if self.G_v is None else self.G_v.shape[1]
        if self.G_v is not None and self.G is None:
            self.G, self.c = np.zeros((self.n_points, 0, D)), np.zeros((self.n_points, 0))
        self.n_constraints = 0 if self.G is None else self.G.shape[1]
        nf = self.n_points * self.n_constraints
        if working_set not in (None, True, False):  # bool("no") is True
            raise ShapeError("working_set", f"expected True, False or None, got {working_set!r}")
        self.working_set = (nf > WORKING_SET_MIN_ROWS) if working_set is None else bool(working_set)
        if self.G_v is not None:
            if working_set:
                raise ShapeError("working_set", "derivative rows G_v couple all points, so "
                                                "they are solved as the full dense QP; leave "
                                                "working_set unset or False")
            self.working_set = False
        self._K = self._kern(s, s)
        self._mu_flat = mu.reshape(-1)
        if self.G is not None:
            self._C = self.c.reshape(-1) if self.G_v is None else \
                np.concatenate([self.c.reshape(-1), self.c_v.reshape(-1)])
            # Sigma_n g_{n,f}: the non-zero block of column n*F+f of Sigma G_bar.
            self._SGblocks = np.einsum("nde,nfe->nfd", sigma, self.G)
        self._fits: dict[float, _Fit] = {}
        self._qps: dict[tuple[int, str], NonNegativeQp] = {}
        self.alpha_: np.ndarray | None = None
        self.last_status_: str | None = None

    def _check_derivative_constraints(self, G_v, c_v):
        return check_derivative_constraints(G_v, c_v, self.s, with_velocity=self.with_velocity,
                                            kernel=self.kernel, n_out=self.output_size)

    @property
    def _has_rows(self) -> bool:
        """Whether the dual QP has rows (position or derivative constraints)."""
        return bool(self.n_constraints or self.n_velocity_constraints)

    @property
    def _n_rows(self) -> tuple[int, int]:
        """Dual rows (position N F, derivative N F_v)."""
        return self.n_points * self.n_constraints, self.n_points * self.n_velocity_constraints

    @classmethod
    def from_reference(cls, ref, **kwargs) -> "LcNsKmp":
        """Fit to a :class:`~kgrl_drake.kmp.gmm.ReferenceTrajectory` (keywords as ``__init__``)."""
        if not all(hasattr(ref, name) for name in ("s", "mu", "sigma")):
            raise TypeError(f"ref: expected a ReferenceTrajectory, got {type(ref).__name__}")
        return cls(ref.s, ref.mu, ref.sigma, **kwargs)

    # ---- kernel helpers ---------------------------------------------------------------
    def _kern(self, a, b) -> np.ndarray:
        return block_kernel(self.kernel, a, b, self.n_outputs, self.with_velocity)

    def _kern_apply(self, a, b, x: np.ndarray) -> np.ndarray:
        """block_kernel(a, b) @ x for x (len(b) D,): with a plain kernel the block kernel is
        k(a, b) kron I_D, so this is k(a, b) @ x.reshape(len(b), D), without the kron."""
        if self.with_velocity:
            return self._kern(a, b) @ x
        kab = kernel_values(self.kernel, np.atleast_1d(a), np.atleast_1d(b))
        return (kab @ x.reshape(kab.shape[1], -1)).reshape(-1)

    # G_bar = blockdiag(G_n) with G_n = [g_n1 .. g_nF] (D x F); rows of alpha are n*F + f.
    def _Gt(self, x: np.ndarray) -> np.ndarray:
        """G_bar^T x for x (ND,) or (ND, k); with derivative rows x stacks [eta; eta_dot]
        (2 ND) and the result [G^T eta; G_v^T eta_dot]."""
        if self.G_v is None:
            return Gt_apply(self.G, x)
        nd = self.n_points * self.output_size
        return np.concatenate([Gt_apply(self.G, x[:nd]), Gt_apply(self.G_v, x[nd:])])

    def _SigmaG_alpha(self, alpha: np.ndarray) -> np.ndarray:
        """Sigma G_bar alpha (ND,)."""
        N, F, D = self.G.shape
        return np.einsum("nfd,nf->nd", self._SGblocks, alpha.reshape(N, F)).reshape(N * D)

    def _SigmaG_cols(self, rows: np.ndarray) -> np.ndarray:
        """Columns ``rows`` of Sigma G_bar, (ND, len(rows))."""
        N, F, D = self.G.shape
        out = np.zeros((N, D, len(rows)))
        n, f = np.divmod(rows, F)
        out[n, :, np.arange(len(rows))] = self._SGblocks[n, f]
        return out.reshape(N * D, len(rows))

    def _X(self, fit: _Fit, rows) -> np.ndarray:
        """Columns ``rows`` of X = L^{-1} Sigma G (cached, one triangular solve for all the
        missing ones): Q = G^T Sigma G - gamma X^T X."""
        rows = [int(i) for i in rows]
        index = fit.X_index
        missing = list(dict.fromkeys(i for i in rows if i not in index))
        if missing:
            new = fit.fac.half_solve(self._SigmaG_cols(np.array(missing, dtype=int)))
            used = len(index)
            store = fit.X_store
            if store is None or store.shape[1] < used + len(missing):
                grown = np.empty((new.shape[0], max(2 * (used + len(missing)), 64)))
                if used:
                    grown[:, :used] = store[:, :used]
                fit.X_store = store = grown
            store[:, used:used + len(missing)] = new
            index.update(zip(missing, range(used, used + len(missing))))
        if not rows:
            return np.zeros((self.n_points * self.output_size, 0))
        return fit.X_store[:, [index[i] for i in rows]]

    def _P(self, fit: _Fit, rows) -> np.ndarray:
        """Columns ``rows`` of P = K A Sigma G = H G (ND, k), H = Sigma - gamma Sigma A Sigma
        (or the explicit PSD H): how the output at the references moves with alpha."""
        rows = [int(i) for i in rows]
        missing = np.array([i for i in rows if i not in fit.P_cols], dtype=int)
        if missing.size and fit.H is not None:
            N, F, D = self.G.shape
            n, f = np.divmod(missing, F)
            H3 = fit.H.reshape(N * D, N, D)
            P = np.einsum("ikd,kd->ik", H3[:, n, :], self.G[n, f])
        elif missing.size:
            SG = self._SigmaG_cols(missing)
            P = SG - fit.gamma * blockdiag_apply(self.sigma, fit.fac.solve(SG))
        if missing.size:
            fit.P_cols.update(zip(missing.tolist(), P.T))
        if not rows:
            return np.zeros((self.n_points * self.output_size, 0))
        return np.column_stack([fit.P_cols[i] for i in rows])

    def _Q_cols(self, fit: _Fit, rows) -> np.ndarray:
        """Columns of Q = G^T K A Sigma G = G^T P (not symmetrised)."""
        return self._Gt(self._P(fit, rows))

    def _gram(self, fit: _Fit, rows, cols=None) -> np.ndarray:
        """Q[rows][:, cols] (cols defaults to rows, then symmetrised). Fast form:
        G^T Sigma G (block diagonal: rows of one point) minus gamma X^T X, one triangular
        solve per column; with the explicit PSD H: G^T H G."""
        rows = np.asarray(rows, dtype=int)
        square = cols is None
        cols = rows if square else np.asarray(cols, dtype=int)
        if fit.H is not None:
            Q = self._Q_cols(fit, cols)[rows]
        else:
            F = self.n_constraints
            (nr, fr), (nc, fc) = np.divmod(rows, F), np.divmod(cols, F)
            GSG = (self.G[nr, fr] @ self._SGblocks[nc, fc].T) * (nr[:, None] == nc[None, :])
            Q = GSG - fit.gamma * (self._X(fit, rows).T @ self._X(fit, cols))
        return 0.5 * (Q + Q.T) if square else Q

    def _fit(self, gamma: float) -> _Fit:
        """The :class:`_Fit` of ``gamma`` (built once)."""
        if gamma not in self._fits:
            M = self._K.copy()                       # K + gamma Sigma, blocks in place
            N, D = self.n_points, self.output_size
            idx = np.arange(N)
            M.reshape(N, D, N, D)[idx, :, idx, :] += gamma * self.sigma
            fac = SpdFactor(M)
            A_mu = fac.solve(self._mu_flat)
            m0 = self._mu_flat - gamma * blockdiag_apply(self.sigma, A_mu)
            if self.G_v is None:
                self._fits[gamma] = _Fit(gamma, fac, A_mu, m0)
            else:
                Da, Db, Dab = self._derivative_kernels()
                self._fits[gamma] = _DerivativeFit(gamma, fac, A_mu, m0, Da=Da, Db=Db,
                                                   Dab=Dab, m0_dot=Da @ A_mu)
        return self._fits[gamma]

    def _derivative_kernels(self):
        """Da, Db, Dab (ND square): dk/da, dk/db, d2k/da db between the references."""
        return derivative_kernels(self.kernel, self.s, self.s, self.output_size)

    def _d_apply(self, fn, a, b, x: np.ndarray) -> np.ndarray:
        """(fn(a, b) kron I_D) @ x for a scalar-kernel derivative ``fn``."""
        kab = np.asarray(fn(a, b), float)
        return (kab @ x.reshape(kab.shape[1], -1)).reshape(-1)

    def _Gbar(self, G: np.ndarray) -> np.ndarray:
        """Dense G_bar = blockdiag(G_n^T) (ND, NF)."""
        return blockdiag(np.swapaxes(G, 1, 2))

    def dual_qp(self, gamma: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The full dual QP (Q (NF, NF), q0 (NF,)) of Eq. (16) for xi = 0 (gamma defaults
        to lam + beta), of the rows as the model holds them: each divided by its length."""
        gamma = self.lam + self.beta if gamma is None else check_positive("gamma", gamma)
        if not self._has_rows:
            return np.zeros((0, 0)), np.zeros(0)
        fit = self._fit(gamma)
        m0 = fit.m0 if self.G_v is None else np.concatenate([fit.m0, fit.m0_dot])
        return self._full_Q(fit).copy(), self._Gt(m0) - self._C

    def _full_Q(self, fit: _Fit) -> np.ndarray:
        if fit.Q is None and self.G_v is not None:
            fit.Q = self._full_Q_derivative(fit)
        if fit.Q is None:
            fit.Q = self._gram(fit, np.arange(self.n_points * self.n_constraints))
        return fit.Q

    def _full_Q_derivative(self, fit: _DerivativeFit) -> np.ndarray:
        """Q = F^T H_ext F over [position rows; derivative rows] (module docstring): fast
        form with X = L^{-1} Sigma G, Y = L^{-1} Db G_v, or the explicit PSD H_ext."""
        if fit.H_ext is not None:
            Fb = stacked_rows(self.G, self.G_v)
            Q = Fb.T @ fit.H_ext @ Fb
        else:
            Gv = self._Gbar(self.G_v)
            nf = self._n_rows[0]
            Qpp = self._gram(fit, np.arange(nf)) if nf else np.zeros((0, 0))
            X = self._X(fit, np.arange(nf))
            Y = fit.fac.half_solve(fit.Db @ Gv)
            Qpv = X.T @ Y
            Qvv = (Gv.T @ fit.Dab @ Gv - Y.T @ Y) / fit.gamma
            Q = np.block([[Qpp, Qpv], [Qpv.T, Qvv]])
        return 0.5 * (Q + Q.T)

    def _xi_terms(self, xi, s_xi, fit: _Fit):
        """z = K_^{-1} xi and A K^ z for the null-space targets."""
        D = self.output_size
        if s_xi is None:
            raise XiSizeError("s_xi", "required when xi is given (inputs of the null-space "
                                      "targets, shape (M,) or (M, I))")
        s_xi = check_points("s_xi", s_xi, self.s, "M")
        if not len(s_xi):  # the kernel's reshape failed on it with a bare ValueError
            raise XiSizeError("s_xi", "has no points; for no null-space targets pass xi=None "
                                      "and no s_xi")
        xi = as_float_array("xi", xi, (1, 2))
        if xi.ndim == 1:
            if xi.size != len(s_xi) * D:
                raise XiSizeError("xi", f"expected {len(s_xi)} x {D} values for "
                                        f"{len(s_xi)} null-space point(s), got shape {xi.shape}")
            xi = xi.reshape(len(s_xi), D)
        if xi.shape != (len(s_xi), D):
            raise XiSizeError("xi", f"expected shape ({len(s_xi)}, {D}) to match s_xi "
                                    f"{s_xi.shape} and the output size {D}, got {xi.shape}")
        K_low = self._kern(s_xi, s_xi)
        try:
            z = sla.solve(K_low, xi.reshape(-1), assume_a="pos")
        except (np.linalg.LinAlgError, sla.LinAlgError):
            raise XiSizeError("s_xi", "the null-space kernel matrix K_ is singular (repeated "
                                      "s_xi?)") from None
        A_Kz = fit.fac.solve(self._kern_apply(self.s, s_xi, z))
        return s_xi, z, A_Kz

    # ---- the dual QP ------------------------------------------------------------------
    def _qp(self, size: int, solver: str | None = None) -> NonNegativeQp:
        solver = solver or self.solver
        if (size, solver) not in self._qps:
            self._qps[size, solver] = NonNegativeQp(size, solver)
        return self._qps[size, solver]

    def _guess_map(self, gamma: float) -> np.ndarray | None:
        """Y (p, NF) with Y^T Y = G^T H~ G, the dual Q of the same problem with the kernel
        matrix k replaced by a pivoted-Cholesky factor V V^T (relative tolerance
        GUESS_RTOL): then, with Sigma invertible, H~ = K~ A~ Sigma = V~ (gamma I +
        V~^T Sigma^{-1} V~)^{-1} V~^T with V~ = V kron I_D (Woodbury), so Y = R^{-1} V~^T G
        for R R^T = gamma I + V~^T Sigma^{-1} V~. None where that does not apply (velocity
        kernels, singular Sigma, a kernel of high numerical rank)."""
        if self.with_velocity or not self.n_constraints:
            return None
        N, D, F = self.n_points, self.output_size, self.n_constraints
        V = pivoted_cholesky(self._K[::D, ::D], GUESS_RTOL,
                             max(1, int(GUESS_MAX_RANK_FRACTION * N)))
        if V is None or V.shape[1] == 0:
            return None
        try:
            Sinv = np.linalg.inv(self.sigma)                           # (N, D, D)
            Vt = np.kron(V, np.eye(D))                                 # (N D, r D)
            SiV = np.einsum("nde,nep->ndp", Sinv, Vt.reshape(N, D, -1)).reshape(N * D, -1)
            R = sla.cholesky(gamma * np.eye(Vt.shape[1]) + Vt.T @ SiV, lower=True,
                             check_finite=True)
        except (np.linalg.LinAlgError, ValueError):
            return None
        Z = sla.solve_triangular(R, Vt.T, lower=True, check_finite=False)   # R^{-1} V~^T
        Y = np.einsum("pnd,nfd->pnf", Z.reshape(-1, N, D), self.G).reshape(-1, N * F)
        return Y if np.all(np.isfinite(Y)) else None

    def _support_guess(self, fit: _Fit, q: np.ndarray):
        """(rows, alpha) of the dual QP min 1/2 a^T Y^T Y a + q^T a, a >= 0, on the low-rank
        model of :meth:`_guess_map` (its rounds cost O(p N F), no solve with K + gamma Sigma),
        or None. Only a start for the exact working set: the answer does not depend on it."""
        if fit.guess_Y is None:
            Y = self._guess_map(fit.gamma)
            fit.guess_Y = False if Y is None else Y
        Y = fit.guess_Y
        if Y is False:
            return None

        def gram(W):
            Yw = Y[:, W]
            Qw = Yw.T @ Yw
            return 0.5 * (Qw + Qw.T)

        sol = solve_working_set(q, gram, lambda W, a: q + Y.T @ (Y[:, W] @ a),
                                lambda Qw, qw, a0: self._qp(len(qw), "active-set").solve(
                                    Qw, qw, a0, a0 > 0),
                                WORKING_SET_BATCH, sequences=self._sequences)
        if not np.any(sol.alpha > 0):
            return None
        rows = np.flatnonzero(sol.alpha > 0)
        return rows, sol.alpha[rows]

    @property
    def _sequences(self) -> int:
        """F for :func:`~kgrl_drake.kmp.qp.solve_working_set` for a scalar input (N,) or
        (N, 1) (the same path, bit for bit; with increasing s rows n and n + 1 of one
        constraint are neighbours), else 0: for vector inputs n carries no neighbourhood.
        Only the order in which rows enter depends on it, not the answer."""
        return self.n_constraints if self.s.ndim == 1 or self.s.shape[1] == 1 else 0

    def _solve_working_set(self, fit: _Fit, q: np.ndarray, m: np.ndarray) -> QpSolution:
        """Constraint generation (:func:`kgrl_drake.kmp.qp.solve_working_set`): Q is built
        on the working set only (cached per gamma across predictions), and each round's
        residuals are those of the output itself (:meth:`_output`).

        With a scalar input, rows enter where the violation peaks along s (local minima of
        the residual of each constraint f over the points n): with a smooth kernel one push
        at a peak also
        lifts its neighbours, so adding the most violated rows wholesale would fill W with
        near-duplicate rows that never become active. Each round's small QP is solved by
        the exact active-set solver, warm-started from the last round's alpha (the
        :data:`~kgrl_drake.kmp.qp.FALLBACK_CHAIN` of ``"active-set"`` behind it): a Drake
        solve per round costs more than the whole warm-started solve. Only a cold start on
        more than ``COLD_ROWS_FOR_SOLVER`` rows (vector inputs, where every violated row
        enters at once) goes to the chosen ``solver`` first. The answer is exact either
        way."""
        nf = len(q)

        def residual(W, a):
            alpha = np.zeros(nf)
            alpha[W] = a
            return self._output(fit, m, alpha)[1]

        grown = {"W": np.zeros(0, dtype=int), "Q": np.zeros((0, 0))}

        def gram(W):
            # W only grows (old rows first): add the new rows' blocks to the last Q_WW.
            old, new = grown["W"], W[len(grown["W"]):]
            B = self._gram(fit, old, new)
            grown["Q"] = np.block([[grown["Q"], B], [B.T, self._gram(fit, new)]])
            grown["W"] = W.copy()
            return grown["Q"]

        # Rows entering at the residual's peaks take several rounds; the guess saves them.
        # Without an order along s all violated rows enter at once and no guess is needed.
        guess = self._support_guess(fit, q) if self._sequences else None
        def subsolve(Q, qw, a0):
            # Warm or small: the exact active-set solver. A cold start on many rows goes to
            # the chosen solver first (its iterate's support is then polished exactly):
            # Lawson-Hanson would add the rows one by one.
            cold = not np.any(a0) and len(qw) > COLD_ROWS_FOR_SOLVER
            return self._qp(len(qw), self.solver if cold else "active-set").solve(
                Q, qw, a0, a0 > 0)

        return solve_working_set(q, gram, residual, subsolve,
                                 WORKING_SET_BATCH,
                                 initial=None if guess is None else guess[0],
                                 initial_alpha=None if guess is None else guess[1],
                                 columns=lambda rows: self._Q_cols(fit, rows),
                                 sequences=self._sequences)

    def _raise_unsolved(self, sol: QpSolution) -> None:
        raise_if_infeasible(self.G, self.c, self.s)
        if sol.ray is not None and self.G_v is not None:
            rows = np.flatnonzero(sol.ray > 0)
            raise InfeasibleConstraintsError(
                "G_v", f"position and derivative constraints are jointly infeasible through "
                       f"the kernel; rows {rows[:10].tolist()} of [G rows (n*F+f); G_v rows "
                       f"(N*F + n*F_v+f)] cannot hold together (certificate: d >= 0 on them "
                       f"with Q d = 0 and q^T d < 0)", points=(), rows=rows)
        if sol.ray is not None:
            # Every point is feasible alone, but not jointly (a rank-deficient kernel). The
            # ray d >= 0 (Q d ~ 0, q^T d < 0) passed qp.certify_ray: its rows cannot hold
            # together.
            rows = np.flatnonzero(sol.ray > 0)
            F = self.n_constraints
            points = sorted(set((rows // F).tolist()))
            # Where Sigma_n = 0 the null space is empty: the output is pinned to the mean
            # there, which is the cause to name, not the kernel.
            pinned = [n for n in points if n < self.n_points
                      and not np.any(self.sigma[n])]
            cause = (f"; sigma is zero at points {pinned[:10]}, so the output cannot move "
                     f"there" if pinned else "")
            raise InfeasibleConstraintsError(
                "G", f"constraints are jointly infeasible through the kernel (each point is "
                     f"feasible alone){cause}; rows n*F+f {rows[:10].tolist()} cannot hold "
                     f"together (certificate: d >= 0 on them with Q d = 0 and q^T d < 0; "
                     f"points {points[:10]})",
                points=(), rows=rows)
        size = float(np.abs(sol.alpha).max(initial=0.0))
        why = (f"; the multipliers reach {size:.2g}: the constraints push where the output "
               f"barely moves (nearly infeasible through the kernel, too close to certify)"
               if size > 1e6 else "")
        worst = (f"worst constraint residual {sol.min_residual:.3g}"
                 if np.isfinite(sol.min_residual) else "no answer to check")
        raise QpSolveError(f"solver: {self.solver} found no verified solution, and the "
                           f"constraints are not certified infeasible ({worst}{why}; "
                           f"{sol.status})", sol.min_residual, sol.status)

    def _output(self, fit: _Fit, m: np.ndarray, alpha: np.ndarray):
        """The output at the references, eta = m + H G alpha (Eq. 15 at s* = s_n, written
        with K A = I - gamma Sigma A so that it is the map the dual QP was built from), its
        constraint values G^T eta - C, and A Sigma G alpha (None for alpha = 0). With
        derivative rows: [eta; eta_dot], their constraint values and the weight increment
        z (module docstring)."""
        if self.G_v is not None:
            return self._output_derivative(fit, m, alpha)
        if not np.any(alpha):
            eta = m.copy()
            return eta, self._Gt(eta) - self._C, None
        v = self._SigmaG_alpha(alpha)                                  # Sigma G alpha
        support = np.flatnonzero(alpha)
        if all(int(i) in fit.X_index for i in support):
            # A v = L^{-T} (X alpha) with the cached columns of X = L^{-1} Sigma G: one
            # triangular solve, and the same X the working-set Q was built from.
            ASGa = fit.fac.half_solve_t(self._X(fit, support) @ alpha[support])
        else:
            ASGa = fit.fac.solve(v)
        if fit.H is not None:
            N, F, D = self.G.shape
            eta = m + fit.H @ np.einsum("nfd,nf->nd", self.G, alpha.reshape(N, F)).reshape(-1)
        else:
            eta = m + v - fit.gamma * blockdiag_apply(self.sigma, ASGa)
        return eta, self._Gt(eta) - self._C, ASGa

    def _output_derivative(self, fit: _DerivativeFit, m: np.ndarray, alpha: np.ndarray):
        if not np.any(alpha):
            y = m.copy()
            return y, self._Gt(y) - self._C, None
        N = self.n_points
        nf = self._n_rows[0]
        ap, av = alpha[:nf], alpha[nf:]
        u_v = np.einsum("nfd,nf->nd", self.G_v, av.reshape(N, -1)).reshape(-1)   # G_v alpha_v
        gp = np.einsum("nfd,nf->nd", self.G, ap.reshape(N, -1)).reshape(-1)      # G alpha_p
        v = blockdiag_apply(self.sigma, gp)                                        # Sigma G alpha_p
        z = fit.fac.solve(v - (fit.Db @ u_v) / fit.gamma)
        if fit.H_ext is not None:
            y = m + fit.H_ext @ np.concatenate([gp, u_v])
        else:
            y = m + np.concatenate([v - fit.gamma * blockdiag_apply(self.sigma, z),
                                    fit.Da @ z + (fit.Dab @ u_v) / fit.gamma])
        return y, self._Gt(y) - self._C, z

    def _solve_alpha(self, fit: _Fit, m: np.ndarray):
        """alpha of Eq. (16) and the output at the references, checked on that output:
        (alpha, eta (ND,), A Sigma G alpha or None). When rounding in an ill-conditioned K + gamma Sigma breaks the
        solve or makes the output disagree with the dual residual, the fit switches to an
        explicit PSD output map (:meth:`_Fit.make_robust`) and solves again; if the output
        still violates a constraint, :class:`QpSolveError` says by how much."""
        q = self._Gt(m) - self._C
        worst, feasible = np.inf, None
        while True:
            if self.working_set:
                sol = self._solve_working_set(fit, q, m)
            else:
                # An ill-conditioned fit fails the chosen solver and, nearly always, the
                # fallbacks too (N = 120, D = 3 with speed rows: OSQP and Clarabel took 2.4 s
                # before the robust map solved it in 0.1 s), so the chain runs on the robust map.
                sol = self._qp(len(q)).solve(self._full_Q(fit), q, first_only=fit.H is None)
            self.last_status_ = sol.status if fit.H is None else \
                f"{sol.status} (explicit PSD output map, {fit.forms[-1]} form)"
            if sol.success:
                eta, r, ASGa = self._output(fit, m, sol.alpha)
                if r.min() >= -ACCEPT_TOL:
                    # An explicit form whose optimum no solver certified: the next form
                    # may certify one; this feasible answer is kept in case none does.
                    if fit.H is None or not sol.status.startswith(UNCERTIFIED) \
                            or fit.next_form() is None:
                        return sol.alpha, eta, ASGa
                    feasible = feasible or (sol.alpha, eta, ASGa, self.last_status_)
                else:
                    worst = min(worst, float(r.min()))
            form = None if sol.ray is not None else fit.next_form()
            if form is None:
                break
            fit.make_robust(self.sigma, self._K, form)
        if feasible:
            self.last_status_ = feasible[3]
            return feasible[:3]
        if not sol.success:
            # Certified infeasible, or no explicit form left to try.
            self._raise_unsolved(sol)
        raise QpSolveError(
            f"solver: the dual QP was solved ({sol.status}) but the output violates the "
            f"constraints by {-worst:.3g}, also with an explicit PSD output map: "
            f"K + gamma*Sigma is too ill-conditioned; raise lam or the smallest covariance",
            worst, sol.status)

    def _reference_matches(self, sq: np.ndarray):
        """(query indices, reference indices) of the queries at a reference input."""
        if not len(sq):
            return np.zeros(0, int), np.zeros(0, int)
        if self.s.ndim == 2:
            # Vector inputs: the nearest reference by the largest coordinate difference.
            dist = np.abs(np.subtract.outer(sq[:, 0], self.s[:, 0]))           # (Q, N)
            for i in range(1, self.s.shape[1]):
                np.maximum(dist, np.abs(np.subtract.outer(sq[:, i], self.s[:, i])), out=dist)
            near = dist.argmin(axis=1)
            tol = REFERENCE_MATCH_RTOL * max(1.0, float(np.abs(self.s).max()))
            hit = dist[np.arange(len(sq)), near] <= tol
            return np.flatnonzero(hit), near[hit]
        idx = np.clip(np.searchsorted(self.s, sq), 1, self.n_points - 1) if \
            self.n_points > 1 else np.zeros(len(sq), int)
        near = np.where(np.abs(self.s[idx - 1] - sq) < np.abs(self.s[idx] - sq), idx - 1, idx) \
            if self.n_points > 1 else idx
        tol = REFERENCE_MATCH_RTOL * max(1.0, float(np.abs(self.s).max()))
        hit = np.abs(self.s[near] - sq) <= tol
        return np.flatnonzero(hit), near[hit]

    def predict(self, s_query, xi=None, s_xi=None) -> np.ndarray:
        """E[eta(s*)] at ``s_query`` (Q,) (or (Q, I) for vector inputs), Eq. (15): returns
        (Q, D). ``xi`` (M, D) are the null-space targets at ``s_xi`` (M,) (or (M, I));
        ``xi=None`` predicts without null space (KMP /
        LC-KMP with lambda). Sets ``alpha_`` (NF,) and raises
        :class:`InfeasibleConstraintsError` when the constraints cannot hold.

        With constraints, the output at a query that is a reference input is the output
        the constraints were checked on (to ``ACCEPT_TOL``): they hold there, or
        :class:`QpSolveError` is raised."""
        return self._predict(s_query, xi, s_xi, derivative=False)[0]

    def predict_with_derivative(self, s_query, xi=None, s_xi=None):
        """``(eta (Q, D), eta_dot (Q, D))``: :meth:`predict` and d eta/ds of the same
        prediction through the analytic derivative kernel (scalar inputs). At a query that
        is a reference input, eta_dot is the derivative the constraints ``G_v, c_v`` were
        checked on (to ``ACCEPT_TOL``)."""
        if self.s.ndim == 2 and self.s.shape[1] != 1:
            raise ShapeError("s_query", f"d eta/ds needs a scalar input; s has "
                                        f"{self.s.shape[1]}-D inputs")
        if self.with_velocity:
            raise ShapeError("with_velocity", "the outputs already hold d eta/ds (the last "
                                              "O columns of predict)")
        if not supports_velocity(self.kernel):
            raise ShapeError("kernel", "predict_with_derivative needs d_a, d_b and d_ab")
        return self._predict(s_query, xi, s_xi, derivative=True)

    def _predict(self, s_query, xi, s_xi, derivative: bool):
        sq = check_points("s_query", s_query, self.s, "Q")
        self.alpha_ = None
        gamma = self.lam if xi is None else self.lam + self.beta
        if xi is None and s_xi is not None:
            raise XiSizeError("xi", "s_xi given without xi")
        fit = self._fit(gamma)
        w = fit.A_mu.copy()                          # eta(s*) = k* w + null-space term
        m = fit.m0
        if xi is not None:
            s_xi, z, A_Kz = self._xi_terms(xi, s_xi, fit)
            # m = m0 + beta Sigma A K^ z (the xi-modulated prediction at the references).
            m = m + self.beta * blockdiag_apply(self.sigma, A_Kz)
            w -= (self.beta / gamma) * A_Kz
        eta_ref, u_v = None, None
        if self.G_v is not None:
            # The unconstrained derivative at the references, d/ds of k* w + null space.
            m_dot = fit.Da @ w
            if xi is not None and self.beta > 0:
                m_dot = m_dot + (self.beta / gamma) * self._d_apply(self.kernel.d_a, self.s,
                                                                    s_xi, z)
            m = np.concatenate([m, m_dot])
        if self._has_rows:
            alpha, eta_ref, ASGa = self._solve_alpha(fit, m)
            if ASGa is not None:
                w += ASGa                                           # A Sigma G alpha
            if self.G_v is not None:
                nf = self._n_rows[0]
                u_v = np.einsum("nfd,nf->nd", self.G_v,
                                alpha[nf:].reshape(self.n_points, -1)).reshape(-1)
            self.alpha_ = alpha
        else:
            self.alpha_ = np.zeros(0)
        Q, D = len(sq), self.output_size
        out = self._kern_apply(sq, self.s, w)
        if xi is not None and self.beta > 0:
            out += (self.beta / gamma) * self._kern_apply(sq, s_xi, z)
        if u_v is not None and np.any(u_v):
            out += self._d_apply(self.kernel.d_b, sq, self.s, u_v) / gamma
        out = out.reshape(Q, D)
        dout = None
        if derivative:
            dout = self._d_apply(self.kernel.d_a, sq, self.s, w)
            if xi is not None and self.beta > 0:
                dout += (self.beta / gamma) * self._d_apply(self.kernel.d_a, sq, s_xi, z)
            if u_v is not None and np.any(u_v):
                dout += self._d_apply(self.kernel.d_ab, sq, self.s, u_v) / gamma
            dout = dout.reshape(Q, D)
        if eta_ref is not None:
            at, ref = self._reference_matches(sq)
            nd = self.n_points * D
            out[at] = eta_ref[:nd].reshape(self.n_points, D)[ref]
            if derivative and self.G_v is not None:
                dout[at] = eta_ref[nd:].reshape(self.n_points, D)[ref]
        return out, dout

    def predict_cov(self, s_query, lam_cov: float | None = None,
                    scale: float | None = None) -> np.ndarray:
        """KMP predictive covariance (Huang et al., IJRR 2019):
        ``scale * (k(s*,s*) - k* (K + lam_cov Sigma)^{-1} k*^T)`` with default
        ``lam_cov = lam`` and ``scale = N / lam_cov``. Returns (Q, D, D)."""
        sq = check_points("s_query", s_query, self.s, "Q")
        lam_c = self.lam if lam_cov is None else check_positive("lam_cov", lam_cov)
        scale = self.n_points / lam_c if scale is None else check_positive("scale", scale)
        fac = self._fit(lam_c).fac
        D, Q = self.output_size, len(sq)
        ks = self._kern(sq, self.s)                                   # (Q D, N D)
        X = fac.solve(ks.T)                                           # (N D, Q D)
        red = np.einsum("qdk,kqe->qde", ks.reshape(Q, D, -1), X.reshape(-1, Q, D))
        kss = np.stack([self._kern([x], [x]) for x in sq]) if Q else np.zeros((0, D, D))
        cov = scale * (kss - red)
        return 0.5 * (cov + np.swapaxes(cov, 1, 2))


def lcns_kmp_predict(s, mu, sigma, s_query, *, l: float = 2.0, lam: float = 1.0,
                     beta: float = 0.0, G=None, c=None, xi=None, s_xi=None,
                     solver: str = "osqp") -> np.ndarray:
    """LC-NS-KMP prediction in one call (paper Eq. 15/16, corrected): returns (Q, O).

    ``s`` (N,), ``mu`` (N, O), ``sigma`` (N, O, O), ``s_query`` (Q,); ``G`` (N, F, O) and
    ``c`` (N, F) for g_{n,f}^T eta(s_n) >= c_{n,f}; ``xi`` (M, O) null-space targets at
    ``s_xi`` (M,). Vector inputs: ``s`` (N, I), ``s_query`` (Q, I), ``s_xi`` (M, I).
    Kernel exp(-l ||s_i - s_j||^2), ``l`` a number or (for vector inputs) an (I,) array of
    per-dimension values. With G and xi None this is vanilla KMP,
    k* (K + lam Sigma)^{-1} mu; beta = 0 gives no null space. Solver: OSQP via Drake (on
    the rescaled dual, refined exactly; see :mod:`kgrl_drake.kmp.qp`). Raises
    :class:`InfeasibleConstraintsError` only with a certificate (a point whose own rows
    are infeasible, or a ray of the dual QP).
    """
    model = LcNsKmp(s, mu, sigma, l=l, lam=lam, beta=beta, G=G, c=c, solver=solver)
    return model.predict(s_query, xi=xi, s_xi=s_xi)
