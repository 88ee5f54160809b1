"""The LC-NS-KMP dual QP (paper Eq. 16, in minimisation form; math note):

    minimise 1/2 alpha^T Q alpha + q^T alpha   subject to  alpha >= 0,

with Q = G^T (K A Sigma) G and q = G^T m - C. The gradient Q alpha + q equals the constraint
residuals G^T eta(s_n) - C at the reference points, so KKT (alpha >= 0, gradient >= 0,
complementarity) is also the statement "the constraints hold".

:class:`NonNegativeQp` builds one Drake ``MathematicalProgram`` per problem size and updates
its cost with ``UpdateCoefficients`` (no rebuild per solve). Solvers:

- ``"osqp"`` (default, the reference path): OSQP on the diagonally rescaled problem
  (:func:`rescale`: unit diagonal of Q, max |q| = 1), eps 1e-9, then the exact KKT
  refinement on the detected active set (:func:`refine_active_set`) so constraints hold to
  ~1e-10, far inside the required 1e-6. OSQP's own polishing is off (the refinement does
  its job; OSQP 1.x prints "Polishing not needed ..." to stdout whatever ``verbose`` says).
- ``"clarabel"``: Clarabel (interior point) with tight tolerances, same scaling and
  refinement.
- ``"active-set"``: ``kgrl_drake.kmp.active_set.solve_nnqp``, with the
  OSQP path as its fallback.

Why the rescaling: Q scales with the demonstrations' covariance (|Q| ~ 1e-4 .. 1e-6 for a
6D pose reference), while OSQP's infeasibility test ``|Q d| <= eps_dual_inf |d|`` is
absolute. Unscaled, OSQP reported ``DualInfeasible`` after 50 iterations on feasible
receding-horizon windows (half of them in ``kgrl bench kmp``'s pose windows).

Infeasibility is never taken from a solver status. It is reported only with a
certificate (:func:`certify_ray`): a ray d >= 0 with Q d ~ 0 and q^T d < 0, checked with
a rounding-error bound so that it proves that no ``alpha`` of trustworthy size (see
``TRUST``) meets the constraints to ``ACCEPT_TOL``. The ray comes from the exact
active-set solver, which also polishes any OSQP/Clarabel iterate that stopped unconverged
or with an unconfirmed infeasibility claim.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kgrl_drake.kmp import active_set

SOLVERS = ("osqp", "clarabel", "active-set")

# Residual tolerance at which a solution is accepted (constraints must hold to 1e-6).
ACCEPT_TOL = 1e-7
# Statuses that mean "the dual is unbounded", i.e. the constraints are infeasible. A
# QpSolution status starts with "DualInfeasible" only when ``ray`` certifies it.
INFEASIBLE_STATUSES = ("DualInfeasible", "InfeasibleOrUnbounded", "Unbounded")
# A solution is trustworthy when max|Q| max|alpha| <= TRUST max(1, max|q|): beyond that the
# rounding in Q alpha can hide a violated constraint.
TRUST = 1e8
_EPS = np.finfo(float).eps


@dataclass
class QpSolution:
    alpha: np.ndarray
    success: bool
    status: str
    min_residual: float     # min_i (Q alpha + q)_i, i.e. the worst constraint value (>= 0 ok)
    ray: np.ndarray | None = None   # infeasibility certificate (certify_ray), if any


def check_solver(name: str) -> str:
    if name not in SOLVERS:
        raise ValueError(f"solver: expected one of {SOLVERS}, got {name!r}")
    return name


def certify_ray(Q_cols: np.ndarray, q: np.ndarray, d: np.ndarray, rows=None,
                tol: float = ACCEPT_TOL) -> bool:
    """True when ``d`` proves that the constraints Q alpha + q >= -tol admit no alpha >= 0
    with max|alpha| <= TRUST max(1, max|q|) / max|Q| (a trustworthy solution).

    ``Q_cols`` is Q[:, rows] (n, k) and ``d`` (k,) the ray on ``rows`` (all rows of a square
    Q when ``rows`` is None). Proof: for such alpha, r = Q alpha + q >= -tol and d >= 0 give
    d^T r >= -tol sum(d), while d^T r = (Q d)^T alpha + q^T d <= |Q d|_1 max|alpha| + q^T d.
    The check is that the second bound lies below the first, with |Q d|_1 and q^T d
    widened by their floating-point rounding bounds (k eps |Q| |d|).
    """
    Q_cols = np.asarray(Q_cols, float)
    q = np.asarray(q, float)
    d = np.asarray(d, float).reshape(-1)
    qd_rows = q if rows is None else q[np.asarray(rows, dtype=int)]
    if (Q_cols.ndim != 2 or d.shape != (Q_cols.shape[1],) or qd_rows.shape != d.shape
            or Q_cols.shape[0] != q.shape[0] or not np.all(np.isfinite(d))
            or d.min(initial=0.0) < 0 or d.max(initial=0.0) <= 0):
        return False
    d = d / d.max()
    k = len(d)
    Qd = Q_cols @ d
    err = float(np.abs(Qd).sum() + (k + 1) * _EPS * (np.abs(Q_cols) @ d).sum())
    gap = float(-(qd_rows @ d) - tol * d.sum() - (k + 1) * _EPS * (np.abs(qd_rows) @ d))
    if not gap > 0:
        return False
    q_max = max(1.0, float(np.abs(q).max(initial=0.0)))
    Q_max = float(np.abs(Q_cols).max(initial=0.0))
    if Q_max == 0.0:
        return True                # Q alpha = 0 for every alpha: d^T q < -tol sum(d) decides
    return err * TRUST * q_max < gap * Q_max


def rescale(Q: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Diagonal change of variables alpha = u * y for OSQP/Clarabel: returns (Q_s, q_s, u)
    with Q_s = U Q U of unit diagonal (rows with a zero diagonal keep the largest scale)
    and max|q_s| = 1. The problem in y has the same bound y >= 0 and the same solution
    alpha = u * y, but its tolerances and infeasibility tests are relative."""
    dg = np.abs(Q.diagonal())
    dmax = float(dg.max(initial=0.0))
    if dmax > 0:
        dsc = 1.0 / np.sqrt(np.maximum(dg, 1e-12 * dmax))
    else:
        dsc = np.ones(len(q))
    qs = q * dsc
    t = float(np.abs(qs).max(initial=0.0)) or 1.0
    u = dsc * t
    Qs = Q * u[:, None] * u[None, :]
    return 0.5 * (Qs + Qs.T) / t, qs / t, u


def _lstsq_sym(Q, b):
    try:
        L = np.linalg.cholesky(Q)
        return np.linalg.solve(L.T, np.linalg.solve(L, b))
    except np.linalg.LinAlgError:
        return np.linalg.lstsq(Q, b, rcond=1e-13)[0]


def refine_active_set(Q: np.ndarray, q: np.ndarray, alpha0: np.ndarray, tol: float = 1e-10,
                      max_iter: int | None = None) -> tuple[np.ndarray, bool]:
    """Polish an approximate minimiser of 1/2 a^T Q a + q^T a over a >= 0.

    A primal active-set (Lawson-Hanson style) iteration started from the support of
    ``alpha0``: solve the equality-constrained subproblem on the free set, step back to
    feasibility when a free variable would turn negative, and free the most violated
    multiplier. Usually 1 iteration from a good starting point. Returns (alpha, converged).
    """
    n = len(q)
    max_iter = max_iter or 3 * n + 10
    scale = max(1.0, float(np.abs(alpha0).max(initial=0.0)))
    alpha = np.where(alpha0 > 1e-9 * scale, alpha0, 0.0)
    free = alpha > 0
    qscale = max(1.0, float(np.abs(q).max(initial=0.0)))
    for _ in range(max_iter):
        idx = np.flatnonzero(free)
        x = np.zeros(n)
        if idx.size:
            x[idx] = _lstsq_sym(Q[np.ix_(idx, idx)], -q[idx])
        if np.all(x[idx] > 0):
            alpha = x
            grad = Q @ alpha + q
            grad[idx] = np.inf
            j = int(np.argmin(grad))
            if grad[j] >= -tol * qscale:
                return alpha, True
            free[j] = True
            continue
        # Step from alpha towards x until the first free variable hits zero.
        neg = idx[x[idx] <= 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.min(alpha[neg] / (alpha[neg] - x[neg]))
        t = float(np.clip(t, 0.0, 1.0))
        alpha = alpha + t * (x - alpha)
        alpha[np.abs(alpha) <= 1e-14 * scale] = 0.0
        alpha = np.maximum(alpha, 0.0)
        free = alpha > 0
    return alpha, False


def solve_working_set(q: np.ndarray, columns, subsolve, batch: int = 100) -> QpSolution:
    """Constraint generation for min 1/2 a^T Q a + q^T a, a >= 0, without forming Q.

    ``columns(rows) -> Q[:, rows]`` (n, len(rows)); ``subsolve(Q_WW, q_W) -> QpSolution``
    solves the QP restricted to a working set W (alpha = 0 elsewhere). Rows whose gradient
    (= constraint residual) is still negative are added, at most ``batch`` per round, the
    most violated first. At the end the restricted KKT conditions plus "every other
    residual >= 0" are the full KKT conditions, so the answer is exact. W only grows, so
    it stops after at most n rounds. Columns are requested once each.

    A certificate of the restricted problem (a ray on W) is one of the full problem too
    (Q d = Q[:, W] d_W); it is re-checked with the full columns and returned as ``ray``
    (n,), or dropped if it does not pass :func:`certify_ray` there.
    """
    n = len(q)
    W = np.zeros(0, dtype=int)
    QW = np.zeros((n, 0))
    r = q.copy()
    sol = QpSolution(np.zeros(0), True, "unconstrained", float(r.min(initial=np.inf)))
    for _ in range(n + 1):
        cand = np.flatnonzero(r < -0.1 * ACCEPT_TOL)
        cand = cand[~np.isin(cand, W)]
        if cand.size == 0:
            break
        cand = cand[np.argsort(r[cand], kind="stable")[:batch]]
        W = np.concatenate([W, cand])
        QW = np.hstack([QW, columns(cand)])
        QWW = QW[W]
        sol = subsolve(0.5 * (QWW + QWW.T), q[W])
        if not sol.success:
            break
        r = q + QW @ sol.alpha
    alpha = np.zeros(n)
    ray = None
    if len(W):
        alpha[W] = sol.alpha
        if not sol.success and sol.ray is not None and certify_ray(QW, q, sol.ray, rows=W):
            ray = np.zeros(n)
            ray[W] = sol.ray
    min_res = float((q + QW @ alpha[W]).min(initial=np.inf))
    status = sol.status if ray is not None or sol.success or not sol.status.startswith(
        "DualInfeasible") else "unconfirmed dual-infeasibility claim on the working set"
    return QpSolution(alpha, bool(sol.success and min_res >= -ACCEPT_TOL), status, min_res,
                      ray=ray)


class NonNegativeQp:
    """min 1/2 a^T Q a + q^T a  s.t. a >= 0, as a Drake MathematicalProgram built once per
    size ``n`` and updated in place (``UpdateCoefficients``).

    ``solve`` returns a :class:`QpSolution` whose ``success`` means "alpha >= 0 meets every
    constraint to ``ACCEPT_TOL`` (and is trustworthy)". The OSQP/Clarabel iterate is
    refined exactly (:func:`refine_active_set`, then the active-set solver warm-started
    from the iterate's support), also when the solver stopped unconverged or claimed
    infeasibility; a claim of infeasibility is reported (status ``"DualInfeasible ..."``)
    only with a ray that passes :func:`certify_ray`.

    With ``solver="active-set"`` the exact active-set solver
    ``kgrl_drake.kmp.active_set.solve_nnqp`` runs first; if it does not converge (or its
    infeasibility ray fails the check), the OSQP program (built on first need) is the
    fallback.
    """

    def __init__(self, n: int, solver: str = "osqp"):
        self.n = int(n)
        self.solver_name = check_solver(solver)
        self._prog = None
        if self.solver_name != "active-set":
            self._build(self.solver_name)

    def _build(self, name: str) -> None:
        from pydrake.solvers import MathematicalProgram, SolverOptions

        prog = MathematicalProgram()
        self._alpha = prog.NewContinuousVariables(self.n, "alpha")
        self._cost = prog.AddQuadraticCost(np.eye(self.n), np.zeros(self.n), self._alpha,
                                           is_convex=True)
        prog.AddBoundingBoxConstraint(np.zeros(self.n), np.full(self.n, np.inf), self._alpha)
        self._options = SolverOptions()
        if name in ("osqp", "active-set"):
            from pydrake.solvers import OsqpSolver
            self._solver = OsqpSolver()
            self._drake_name = "osqp"
            sid = OsqpSolver.id()
            # On the rescaled problem (unit diagonal, max|q| = 1) these are relative.
            for key, val in (("eps_abs", 1e-9), ("eps_rel", 1e-9), ("max_iter", 20000),
                             ("eps_prim_inf", 1e-9), ("eps_dual_inf", 1e-9)):
                self._options.SetOption(sid, key, val)
            # Polishing off: refine_active_set replaces it, and OSQP 1.x prints "Polishing
            # not needed ..." to stdout from C, whatever verbose says.
            self._options.SetOption(sid, "polishing", 0)
            self._options.SetOption(sid, "verbose", 0)
            self._options.SetOption(sid, "warm_starting", 1)
        else:
            from pydrake.solvers import ClarabelSolver
            self._solver = ClarabelSolver()
            self._drake_name = "clarabel"
            sid = ClarabelSolver.id()
            for key in ("tol_gap_abs", "tol_gap_rel", "tol_feas", "tol_ktratio"):
                self._options.SetOption(sid, key, 1e-10)
            self._options.SetOption(sid, "max_iter", 500)
            self._options.SetOption(sid, "verbose", False)
        if not self._solver.available():
            raise RuntimeError(f"solver: {name} is not available in this Drake build")
        self._prog = prog

    @staticmethod
    def _verified(Q, q, alpha) -> tuple[float, bool]:
        """(min residual, accepted): alpha meets every constraint to ACCEPT_TOL and is of
        trustworthy size (rounding in Q alpha grows with |Q| |alpha|: a huge alpha, i.e. a
        near-unbounded dual, cannot certify the residual)."""
        min_res = float((Q @ alpha + q).min(initial=np.inf))
        trustworthy = (np.abs(Q).max(initial=0.0) * np.abs(alpha).max(initial=0.0)
                       <= TRUST * max(1.0, float(np.abs(q).max(initial=0.0))))
        return min_res, bool(min_res >= -ACCEPT_TOL and trustworthy)

    def _accept(self, Q, q, alpha, status) -> QpSolution:
        min_res, ok = self._verified(Q, q, alpha)
        return QpSolution(alpha, ok, status, min_res)

    def _exact(self, Q, q, active) -> tuple[QpSolution | None, np.ndarray | None]:
        """The exact active-set solver (warm-started from ``active`` when given, then cold):
        (verified solution or None, certified ray or None)."""
        starts = [active] if active is not None and np.any(active) else []
        for start in starts + [None]:
            try:
                alpha, _ = active_set.solve_nnqp(Q, q, active=start, tol=1e-10,
                                                 validate=False)
            except active_set.NnqpInfeasibleError as err:
                if certify_ray(Q, q, err.ray):
                    return None, np.asarray(err.ray, float)
                continue
            except active_set.NnqpNotConvergedError:
                continue
            sol = self._accept(Q, q, np.asarray(alpha, float), "active-set")
            if sol.success:
                return sol, None
        return None, None

    def _infeasible(self, q, ray, how: str) -> QpSolution:
        return QpSolution(np.zeros(self.n), False, f"DualInfeasible (certified by {how})",
                          float(q.min()), ray=ray)

    def _drake_solve(self, Q, q, initial_guess) -> tuple[np.ndarray, str]:
        """OSQP/Clarabel on the rescaled problem (:func:`rescale`); (alpha, status)."""
        Qs, qs, u = rescale(Q, q)
        self._cost.evaluator().UpdateCoefficients(Qs, qs, 0.0, True)
        guess = None
        if initial_guess is not None:
            guess = np.maximum(np.asarray(initial_guess, float).reshape(-1), 0.0) / u
        result = self._solver.Solve(self._prog, guess, self._options)
        alpha = u * np.asarray(result.GetSolution(self._alpha), float)
        status = str(result.get_solution_result()).split(".")[-1]
        if not np.all(np.isfinite(alpha)):
            alpha = np.zeros(self.n)
        return np.maximum(alpha, 0.0), status

    def solve(self, Q: np.ndarray, q: np.ndarray, initial_guess: np.ndarray | None = None,
              active=None) -> QpSolution:
        """Solve for alpha. ``initial_guess`` warm-starts OSQP/Clarabel, ``active`` (a mask
        or indices) the active-set solver. Never raises for a failed solve: check
        ``success`` (constraints verified to ``ACCEPT_TOL``) and ``ray`` (not None: the
        constraints are certified infeasible, status ``"DualInfeasible ..."``)."""
        Q = np.asarray(Q, float)
        q = np.asarray(q, float)
        if q.shape != (self.n,) or Q.shape != (self.n, self.n):
            raise ValueError(f"Q, q: expected shapes ({self.n}, {self.n}) and ({self.n},), got "
                             f"{Q.shape} and {q.shape}")
        if self.n == 0:
            return QpSolution(np.zeros(0), True, "empty", np.inf)
        if np.all(q >= 0):                    # alpha = 0 satisfies KKT exactly
            return QpSolution(np.zeros(self.n), True, "unconstrained", float(q.min()))
        if self.solver_name == "active-set":
            from kgrl_drake.kmp import active_set   # lazy: a separate module

            try:
                alpha, _ = active_set.solve_nnqp(Q, q, active=active, tol=1e-10,
                                                 validate=False)
                sol = self._accept(Q, q, np.asarray(alpha, float), "active-set")
                if sol.success:
                    return sol
            except active_set.NnqpInfeasibleError as err:
                if certify_ray(Q, q, err.ray):
                    return self._infeasible(q, np.asarray(err.ray, float), "an active-set ray")
            except active_set.NnqpNotConvergedError:
                pass
            if self._prog is None:            # reference path: OSQP
                self._build("osqp")
        alpha, status = self._drake_solve(Q, q, initial_guess)
        name = self._drake_name
        claims_infeasible = any(key in status for key in INFEASIBLE_STATUSES)
        if not claims_infeasible:
            refined, converged = refine_active_set(Q, q, alpha)
            sol = self._accept(Q, q, refined, status)
            if sol.success and converged:
                return sol
        # Unconverged, unrefinable or a claim of infeasibility: the exact active-set solver
        # from the iterate's support decides, with a certificate for infeasibility.
        scale = max(1.0, float(alpha.max(initial=0.0)))
        exact, ray = self._exact(Q, q, alpha > 1e-9 * scale if not claims_infeasible else None)
        if exact is not None:
            exact.status = f"{name} {status}, refined by the active-set solver"
            return exact
        if ray is not None:
            return self._infeasible(q, ray, f"an active-set ray; {name} status {status}")
        if not claims_infeasible:
            # Last resort: the solver's own (converged) iterate, if it meets the constraints.
            refined, _ = refine_active_set(Q, q, alpha)
            for cand in (refined, alpha):
                sol = self._accept(Q, q, cand, status)
                if sol.success and status == "kSolutionFound":
                    return sol
            return QpSolution(alpha, False, status, self._verified(Q, q, alpha)[0])
        return QpSolution(alpha, False, f"{name}: unconfirmed dual-infeasibility claim "
                                        f"(no certificate)", self._verified(Q, q, alpha)[0])
