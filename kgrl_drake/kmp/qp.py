"""The LC-NS-KMP dual QP (paper Eq. 16, in minimisation form; math note):

    minimise 1/2 alpha^T Q alpha + q^T alpha   subject to  alpha >= 0,

with Q = G^T (K A Sigma) G and q = G^T m - C. The gradient Q alpha + q equals the constraint
residuals G^T eta(s_n) - C at the reference points, so KKT (alpha >= 0, gradient >= 0,
complementarity) is also the statement "the constraints hold".

:class:`NonNegativeQp` builds one Drake ``MathematicalProgram`` per problem size and updates
its cost with ``UpdateCoefficients`` (no rebuild per solve). Solvers:

- ``"osqp"`` (default): OSQP with eps 1e-9 and polishing, then a KKT refinement on the
  detected active set (:func:`refine_active_set`) so constraints hold to ~1e-10, far inside
  the required 1e-6.
- ``"clarabel"``: Clarabel (interior point) with tight tolerances, same refinement.
- ``"active-set"``: ``kgrl_drake.kmp.active_set.solve_nnqp`` (imported lazily).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SOLVERS = ("osqp", "clarabel", "active-set")

# Residual tolerance at which a solution is accepted (constraints must hold to 1e-6).
ACCEPT_TOL = 1e-7
# Solver statuses that mean "the dual is unbounded": the constraints are infeasible.
INFEASIBLE_STATUSES = ("DualInfeasible", "InfeasibleOrUnbounded", "Unbounded")


@dataclass
class QpSolution:
    alpha: np.ndarray
    success: bool
    status: str
    min_residual: float     # min_i (Q alpha + q)_i, i.e. the worst constraint value (>= 0 ok)


def check_solver(name: str) -> str:
    if name not in SOLVERS:
        raise ValueError(f"solver: expected one of {SOLVERS}, got {name!r}")
    return name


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
    if len(W):
        alpha[W] = sol.alpha
    min_res = float(r.min(initial=np.inf))
    return QpSolution(alpha, bool(sol.success and min_res >= -ACCEPT_TOL), sol.status, min_res)


class NonNegativeQp:
    """min 1/2 a^T Q a + q^T a  s.t. a >= 0, as a Drake MathematicalProgram built once per
    size ``n`` and updated in place (``UpdateCoefficients``).

    With ``solver="active-set"`` the exact active-set solver
    ``kgrl_drake.kmp.active_set.solve_nnqp`` runs first; if it does not converge, the
    OSQP program (built on first need) is the fallback. An unbounded dual (infeasible
    constraints) is reported with a status from ``INFEASIBLE_STATUSES``.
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
            sid = OsqpSolver.id()
            for key, val in (("eps_abs", 1e-9), ("eps_rel", 1e-9), ("max_iter", 20000)):
                self._options.SetOption(sid, key, val)
            self._options.SetOption(sid, "polishing", 1)
            self._options.SetOption(sid, "warm_starting", 1)
        else:
            from pydrake.solvers import ClarabelSolver
            self._solver = ClarabelSolver()
            sid = ClarabelSolver.id()
            for key in ("tol_gap_abs", "tol_gap_rel", "tol_feas", "tol_ktratio"):
                self._options.SetOption(sid, key, 1e-10)
            self._options.SetOption(sid, "max_iter", 500)
        if not self._solver.available():
            raise RuntimeError(f"solver: {name} is not available in this Drake build")
        self._prog = prog

    def _accept(self, Q, q, alpha, status) -> QpSolution:
        min_res = float((Q @ alpha + q).min())
        # Rounding in Q alpha grows with |Q| |alpha|: a huge alpha (a near-unbounded dual,
        # i.e. nearly infeasible constraints) cannot certify the residual.
        trustworthy = (np.abs(Q).max() * np.abs(alpha).max(initial=0.0)
                       <= 1e8 * max(1.0, float(np.abs(q).max())))
        return QpSolution(alpha, bool(min_res >= -ACCEPT_TOL and trustworthy), status, min_res)

    def solve(self, Q: np.ndarray, q: np.ndarray, initial_guess: np.ndarray | None = None,
              active=None) -> QpSolution:
        """Solve for alpha. ``initial_guess`` warm-starts OSQP/Clarabel, ``active`` (a mask
        or indices) the active-set solver. Never raises for a failed solve: check
        ``success`` (constraints verified to ``ACCEPT_TOL``)."""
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
            except active_set.NnqpInfeasibleError:
                return QpSolution(np.zeros(self.n), False, "DualInfeasible (active-set)",
                                  float(q.min()))
            except active_set.NnqpNotConvergedError:
                pass
            if self._prog is None:            # reference path: OSQP
                self._build("osqp")
        self._cost.evaluator().UpdateCoefficients(Q, q, 0.0, True)
        result = self._solver.Solve(self._prog, initial_guess, self._options)
        alpha = np.asarray(result.GetSolution(self._alpha), float)
        status = str(result.get_solution_result()).split(".")[-1]
        if not np.all(np.isfinite(alpha)):
            alpha = np.zeros(self.n)
        if any(key in status for key in INFEASIBLE_STATUSES):
            return QpSolution(alpha, False, status, float((Q @ alpha + q).min()))
        alpha, _ = refine_active_set(Q, q, alpha)
        return self._accept(Q, q, np.maximum(alpha, 0.0), status)
