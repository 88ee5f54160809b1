"""The LC-NS-KMP dual QP (paper Eq. 16, in minimisation form):

    minimise 1/2 alpha^T Q alpha + q^T alpha   subject to  alpha >= 0,

with Q = G^T (K A Sigma) G and q = G^T m - C. The gradient Q alpha + q equals the constraint
residuals G^T eta(s_n) - C at the reference points, so KKT (alpha >= 0, gradient >= 0,
complementarity) is also the statement "the constraints hold".

:class:`NonNegativeQp` solves it along one fallback chain, :data:`FALLBACK_CHAIN`: the
chosen solver first, then the others, until one answer is verified (every constraint holds
to ``ACCEPT_TOL`` and alpha is of trustworthy size) or one certifies infeasibility.

- ``"active-set"``: :func:`kgrl_drake.kmp.active_set.solve_nnqp`, the one exact solver
  (Lawson-Hanson), warm-started from a given active set.
- ``"osqp"`` / ``"clarabel"``: a Drake ``MathematicalProgram`` built once per problem size
  and updated with ``UpdateCoefficients``, solved by OSQP or Clarabel on the diagonally
  rescaled problem (:func:`rescale`), then polished exactly: the active-set solver
  restarted from the iterate's support. The Drake solver finds the active set; the polish
  makes the answer exact (constraints to ~1e-10), so OSQP runs with moderate tolerances.

Why the rescaling: Q scales with the demonstrations' covariance (|Q| ~ 1e-4 .. 1e-6 for a
6D pose reference), while OSQP's infeasibility test ``|Q d| <= eps_dual_inf |d|`` is
absolute. Unscaled, OSQP reported ``DualInfeasible`` on feasible receding-horizon windows.

Infeasibility is never taken from a solver status. It is reported only with a
certificate (:func:`certify_ray`): a ray d >= 0 with Q d ~ 0 and q^T d < 0, checked with
a rounding-error bound so that it proves that no ``alpha`` of trustworthy size (see
``TRUST``) meets the constraints to ``ACCEPT_TOL``.

The dual residual is not the last word: the callers check the output they return
(:mod:`kgrl_drake.kmp.lcns`, :mod:`kgrl_drake.kmp.stepper`) and, when rounding makes it
disagree with the dual residual, rebuild Q from an explicit positive semi-definite output
map and solve again.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.solvers import ClarabelSolver, MathematicalProgram, OsqpSolver, SolverOptions

from kgrl_drake.kmp import active_set
from kgrl_drake.kmp.errors import (KmpInputError, NnqpInfeasibleError, NnqpNotConvergedError,
                                   QpSolveError, ShapeError)

SOLVERS = ("osqp", "clarabel", "active-set")
#: The fallback chain, declared once: for each chosen solver, the solvers tried in turn
#: until one answer is verified or one infeasibility is certified.
FALLBACK_CHAIN = {
    "osqp": ("osqp", "active-set", "clarabel"),
    "clarabel": ("clarabel", "active-set", "osqp"),
    "active-set": ("active-set", "osqp", "clarabel"),
}

# Residual tolerance at which a solution is accepted (constraints must hold to 1e-6).
ACCEPT_TOL = 1e-7
#: Residual below -ENTER_RTOL * max|q| that brings a row into the working set.
ENTER_RTOL = 1e-12
# Statuses that mean "the dual is unbounded", i.e. the constraints are infeasible. A
# QpSolution status starts with "DualInfeasible" only when ``ray`` certifies it.
#: Status of a solution that meets every constraint but whose optimality no solver certified.
UNCERTIFIED = "feasible, optimality not certified"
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
        raise KmpInputError("solver", f"expected one of {SOLVERS}, got {name!r}")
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


def solve_working_set(q: np.ndarray, gram, residual, subsolve, batch: int = 100,
                      initial=None, columns=None, sequences: int = 0,
                      initial_alpha=None) -> QpSolution:
    """Constraint generation for min 1/2 a^T Q a + q^T a, a >= 0, without forming Q.

    ``gram(W) -> Q[W][:, W]`` (symmetric); ``residual(W, alpha_W) -> q + Q[:, W] alpha_W``
    (n,), the constraint values with alpha on W (the callers compute them from the output
    itself); ``subsolve(Q_WW, q_W, alpha0_W) -> QpSolution`` solves the QP restricted to W
    (alpha = 0 elsewhere), warm-started from the previous round's alpha (zero on the rows
    just added). Rows whose residual is still negative are added, at most ``batch`` per
    round, the most violated first. At the end the restricted KKT conditions plus "every
    other residual >= 0" are the full KKT conditions, so the answer is exact. W only
    grows, so it stops after at most n rounds.

    ``initial``: rows that start in W (a warm start, e.g. the previous solution's support),
    with ``initial_alpha`` (same length, optional) as the first subsolve's start there.

    ``sequences`` (F > 0): the rows are n * F + f, and for each f the rows n = 0, 1, ...
    are neighbours (a constraint along the reference points). Of the violated rows only
    the local minima of the residual along each sequence enter (all violated rows when no
    local minimum is left outside W): where one push lifts its neighbours too, the others
    would enter W without ever becoming active. The answer is exact either way.

    A certificate of the restricted problem (a ray on W) is one of the full problem too
    (Q d = Q[:, W] d_W); it is re-checked with the full columns ``columns(rows) ->
    Q[:, rows]`` and returned as ``ray`` (n,), or dropped if it does not pass
    :func:`certify_ray` there (or if ``columns`` is None).
    """
    n = len(q)
    W = np.zeros(0, dtype=int)
    r = q.copy()
    sol = QpSolution(np.zeros(0), True, "unconstrained", float(r.min(initial=np.inf)))
    seed = np.zeros(0, dtype=int) if initial is None else np.asarray(initial, dtype=int)
    seed_alpha = None if initial_alpha is None else np.asarray(initial_alpha, float)
    # A row enters when it is violated beyond round-off relative to the problem's own
    # scale (max |q|): with an absolute threshold, rows violated by less than it were left
    # out, so the answer was the optimum of a smaller QP (3e-6 off, 3e-9 violations, on a
    # well-conditioned problem), and on outputs of order 1e-8 no row ever entered.
    below = -min(0.1 * ACCEPT_TOL, ENTER_RTOL * float(np.abs(q).max(initial=0.0)))
    for _ in range(n + 1):
        cand = np.flatnonzero(r < below)
        cand = cand[~np.isin(cand, W)]
        if cand.size == 0:
            break
        if sequences:
            lm = _local_minima(r, sequences)[cand]
            if lm.any():
                cand = cand[lm]
        cand = cand[np.argsort(r[cand], kind="stable")[:batch]]
        seeded = seed
        if seed.size:
            cand = np.union1d(cand, seed[~np.isin(seed, W)])  # sorted, each row once
            seed = seed[:0]
        W = np.concatenate([W, cand])
        alpha0 = np.zeros(len(W))
        alpha0[:len(sol.alpha)] = sol.alpha
        if seeded.size and seed_alpha is not None:
            at = {int(i): k for k, i in enumerate(W)}
            for i, a in zip(seeded.tolist(), seed_alpha.tolist()):
                if int(i) in at and at[int(i)] >= len(sol.alpha):
                    alpha0[at[int(i)]] = max(a, 0.0)
        sol = subsolve(gram(W), q[W], alpha0)
        if not sol.success:
            break
        r = residual(W, sol.alpha)
    alpha = np.zeros(n)
    ray = None
    if len(W):
        alpha[W] = sol.alpha
        if (not sol.success and sol.ray is not None and columns is not None
                and certify_ray(columns(W), q, sol.ray, rows=W)):
            ray = np.zeros(n)
            ray[W] = sol.ray
        if not sol.success:
            r = residual(W, sol.alpha)
    min_res = float(r.min(initial=np.inf))
    status = sol.status if ray is not None or sol.success or not sol.status.startswith(
        "DualInfeasible") else "unconfirmed dual-infeasibility claim on the working set"
    return QpSolution(alpha, bool(sol.success and min_res >= -ACCEPT_TOL), status, min_res,
                      ray=ray)


def _local_minima(r: np.ndarray, sequences: int) -> np.ndarray:
    """Mask of the rows i = n * sequences + f whose value r[i] is no larger than that of
    their neighbours n - 1 and n + 1 in the same sequence f."""
    R = r.reshape(-1, sequences)
    ok = np.ones(R.shape, dtype=bool)
    ok[1:] &= R[1:] <= R[:-1]
    ok[:-1] &= R[:-1] <= R[1:]
    return ok.reshape(-1)


class _DrakeNnqp:
    """min 1/2 a^T Q a + q^T a s.t. a >= 0 as a Drake MathematicalProgram of size n, built
    once; each solve updates the cost in place (``UpdateCoefficients``)."""

    def __init__(self, n: int, name: str):
        prog = MathematicalProgram()
        self._alpha = prog.NewContinuousVariables(n, "alpha")
        self._cost = prog.AddQuadraticCost(np.eye(n), np.zeros(n), self._alpha, is_convex=True)
        prog.AddBoundingBoxConstraint(np.zeros(n), np.full(n, np.inf), self._alpha)
        self.options = SolverOptions()
        if name == "osqp":
            self._solver = OsqpSolver()
            sid = OsqpSolver.id()
            # Relative tolerances on the rescaled problem (unit diagonal, max|q| = 1). OSQP
            # only has to find the active set, the exact polish does the rest. On a dense
            # 100-row stepper window 50 iterations took ~4 ms and 400 ~9 ms, with the same
            # polished answer.
            for key, val in (("eps_abs", 1e-5), ("eps_rel", 1e-5), ("max_iter", 50),
                             ("eps_prim_inf", 1e-9), ("eps_dual_inf", 1e-9)):
                self.options.SetOption(sid, key, val)
            # Polishing off: the exact polish replaces it, and OSQP 1.x prints "Polishing
            # not needed ..." to stdout from C, whatever verbose says.
            self.options.SetOption(sid, "polishing", 0)
            self.options.SetOption(sid, "verbose", 0)
            self.options.SetOption(sid, "warm_starting", 1)
        else:
            self._solver = ClarabelSolver()
            sid = ClarabelSolver.id()
            for key in ("tol_gap_abs", "tol_gap_rel", "tol_feas", "tol_ktratio"):
                self.options.SetOption(sid, key, 1e-10)
            self.options.SetOption(sid, "max_iter", 500)
            self.options.SetOption(sid, "verbose", False)
        if not self._solver.available():
            raise QpSolveError(f"solver: {name} is not available in this Drake build")
        self._prog = prog

    def solve(self, Q, q, initial_guess) -> tuple[np.ndarray, str]:
        """OSQP/Clarabel on the rescaled problem (:func:`rescale`); (alpha >= 0, status)."""
        Qs, qs, u = rescale(Q, q)
        self._cost.evaluator().UpdateCoefficients(Qs, qs, 0.0, True)
        guess = None
        if initial_guess is not None:
            guess = np.maximum(np.asarray(initial_guess, float).reshape(-1), 0.0) / u
        result = self._solver.Solve(self._prog, guess, self.options)
        alpha = u * np.asarray(result.GetSolution(self._alpha), float)
        status = str(result.get_solution_result()).split(".")[-1]
        if not np.all(np.isfinite(alpha)):
            alpha = np.zeros(len(q))
        return np.maximum(alpha, 0.0), status


class NonNegativeQp:
    """min 1/2 a^T Q a + q^T a  s.t. a >= 0 along :data:`FALLBACK_CHAIN` of ``solver``.

    ``solve`` returns a :class:`QpSolution` whose ``success`` means "alpha >= 0 meets every
    constraint to ``ACCEPT_TOL`` (and is trustworthy)". Each Drake iterate is polished
    exactly (the active-set solver from its support), also when the solver stopped
    unconverged; a claim of infeasibility is reported (status ``"DualInfeasible ..."``,
    ``ray`` set) only with a ray that passes :func:`certify_ray`.
    """

    def __init__(self, n: int, solver: str = "osqp"):
        self.n = int(n)
        self.solver_name = check_solver(solver)
        self.chain = FALLBACK_CHAIN[self.solver_name]
        self._programs: dict[str, _DrakeNnqp] = {}
        if self.solver_name != "active-set":
            self.program(self.solver_name)

    def program(self, name: str) -> _DrakeNnqp:
        """The Drake program of solver ``name`` (built on first use)."""
        if name not in self._programs:
            self._programs[name] = _DrakeNnqp(self.n, name)
        return self._programs[name]

    @staticmethod
    def verify(Q, q, alpha) -> tuple[float, bool]:
        """(min residual, accepted): alpha meets every constraint to ACCEPT_TOL and is of
        trustworthy size (rounding in Q alpha grows with |Q| |alpha|: a huge alpha, i.e. a
        near-unbounded dual, cannot certify the residual)."""
        min_res = float((Q @ alpha + q).min(initial=np.inf))
        trustworthy = (np.abs(Q).max(initial=0.0) * np.abs(alpha).max(initial=0.0)
                       <= TRUST * max(1.0, float(np.abs(q).max(initial=0.0))))
        return min_res, bool(min_res >= -ACCEPT_TOL and trustworthy)

    def _exact(self, Q, q, start, label: str) -> QpSolution:
        """The active-set solver from ``start`` (a mask, or None: cold); a verified
        solution, a certified infeasibility, or a failure."""
        try:
            alpha, _ = active_set.solve_nnqp(Q, q, active=start, tol=1e-10, validate=False)
        except NnqpInfeasibleError as err:
            ray = np.asarray(err.ray, float)
            if certify_ray(Q, q, ray):
                return QpSolution(np.zeros(self.n), False,
                                  f"DualInfeasible (certified by an active-set ray; {label})",
                                  float(q.min()), ray=ray)
            return QpSolution(np.zeros(self.n), False,
                              f"{label}: unconfirmed dual-infeasibility claim", -np.inf)
        except NnqpNotConvergedError as err:
            alpha = np.asarray(err.alpha, float)
            return self._diverged(Q, q, alpha, f"{label}: not converged")
        min_res, ok = self.verify(Q, q, alpha)
        if not ok:
            return self._diverged(Q, q, alpha, label)
        return QpSolution(alpha, ok, label, min_res)

    @staticmethod
    def _diverged(Q, q, alpha, label: str) -> QpSolution:
        """A failed or untrustworthy alpha. Where the multipliers grew without bound (a Q
        singular only up to its rounding, so the solver saw no exact ray), their direction
        is itself a candidate certificate: any d >= 0 that passes :func:`certify_ray` proves
        that no trustworthy alpha exists, whichever way it was found."""
        alpha = np.where(np.isfinite(alpha), alpha, 0.0)
        if alpha.max(initial=0.0) > 0 and alpha.min(initial=0.0) >= 0 and certify_ray(Q, q, alpha):
            return QpSolution(np.zeros(len(q)), False,
                              f"DualInfeasible (certified by the direction of diverging "
                              f"multipliers; {label})", float(q.min()), ray=alpha / alpha.max())
        return QpSolution(alpha, False, label, NonNegativeQp.verify(Q, q, alpha)[0])

    def _attempt(self, name, Q, q, initial_guess, active) -> QpSolution:
        if name == "active-set":
            sol = self._exact(Q, q, active, "active-set")
            if not sol.success and sol.ray is None and active is not None:
                sol = self._exact(Q, q, None, "active-set (cold)")
            return sol
        alpha, status = self.program(name).solve(Q, q, initial_guess)
        if any(key in status for key in INFEASIBLE_STATUSES):
            return self._exact(Q, q, None, f"{name} {status}, decided by the active-set solver")
        scale = max(1.0, float(alpha.max(initial=0.0)))
        start = alpha > 1e-9 * scale          # the iterate's support, and the caller's
        if active is not None:
            start |= active
        sol = self._exact(Q, q, start, f"{name} {status}, polished exactly")
        if not sol.success and sol.ray is None:
            min_res, ok = self.verify(Q, q, alpha)
            if ok and status == "kSolutionFound":
                return QpSolution(alpha, True, f"{name} {status}", min_res)
        return sol

    def solve(self, Q: np.ndarray, q: np.ndarray, initial_guess: np.ndarray | None = None,
              active=None, *, first_only: bool = False) -> QpSolution:
        """Solve for alpha. ``initial_guess`` warm-starts OSQP/Clarabel, ``active`` (a mask
        or indices) the active-set solver. Never raises for a failed solve: check
        ``success`` (constraints verified to ``ACCEPT_TOL``) and ``ray`` (not None: the
        constraints are certified infeasible, status ``"DualInfeasible ..."``).
        ``first_only``: try the chosen solver alone, not the rest of the chain (for a
        caller with a better-conditioned formulation to try next)."""
        Q = np.asarray(Q, float)
        q = np.asarray(q, float)
        if q.shape != (self.n,) or Q.shape != (self.n, self.n):
            raise ShapeError("Q", f"expected shapes ({self.n}, {self.n}) and ({self.n},) for "
                                  f"Q and q, got {Q.shape} and {q.shape}")
        if self.n == 0:
            return QpSolution(np.zeros(0), True, "empty", np.inf)
        if np.all(q >= 0):                    # alpha = 0 satisfies KKT exactly
            return QpSolution(np.zeros(self.n), True, "unconstrained", float(q.min()))
        if active is not None and np.asarray(active).dtype != bool:
            mask = np.zeros(self.n, dtype=bool)
            mask[np.asarray(active, dtype=int)] = True
            active = mask
        failures = []
        for name in self.chain[:1] if first_only else self.chain:
            sol = self._attempt(name, Q, q, initial_guess, active)
            if sol.success or sol.ray is not None:
                if failures:
                    sol.status += f" (after: {'; '.join(f.status for f in failures)})"
                return sol
            failures.append(sol)
        best = max(failures, key=lambda f: f.min_residual)
        status = "; ".join(f.status for f in failures)
        min_res, ok = self.verify(Q, q, best.alpha)
        if ok and np.all(best.alpha >= 0):
            # No solver certified optimality, but this alpha >= 0 meets every constraint:
            # the guarantee holds, the optimum is approximate.
            return QpSolution(best.alpha, True, f"{UNCERTIFIED} ({status})", min_res)
        return QpSolution(best.alpha, False, status, best.min_residual)
