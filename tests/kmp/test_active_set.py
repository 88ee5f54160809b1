"""kgrl_drake.kmp.active_set.solve_nnqp against Drake's OSQP and Clarabel (pydrake.solvers).

Problems: min 1/2 a^T Q a + q^T a, a >= 0, with Q PSD, often singular (opposite rows g and
-g, more rows than outputs, duplicated rows), shaped like the LC-NS-KMP dual
Q = G^T M G, q = G^T m - C.
"""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kgrl_drake.kmp.active_set import (NnqpInfeasibleError, NnqpNotConvergedError,
                                       kkt_residual, solve_nnqp)

KKT_TOL = 1e-9


def drake_solve(Q, q, solver):
    from pydrake.solvers import (ClarabelSolver, MathematicalProgram, OsqpSolver,
                                 SolverOptions)

    n = len(q)
    prog = MathematicalProgram()
    a = prog.NewContinuousVariables(n, "alpha")
    prog.AddQuadraticCost(Q, q, a, is_convex=True)
    prog.AddBoundingBoxConstraint(np.zeros(n), np.full(n, np.inf), a)
    opts = SolverOptions()
    if solver == "osqp":
        s, sid = OsqpSolver(), OsqpSolver.id()
        for key, val in (("eps_abs", 1e-12), ("eps_rel", 1e-12), ("max_iter", 200000)):
            opts.SetOption(sid, key, val)
        opts.SetOption(sid, "polishing", 1)
    else:
        s, sid = ClarabelSolver(), ClarabelSolver.id()
        for key in ("tol_gap_abs", "tol_gap_rel", "tol_feas", "tol_ktratio"):
            opts.SetOption(sid, key, 1e-12)
    res = s.Solve(prog, None, opts)
    assert res.is_success(), f"{solver}: {res.get_solution_result()}"
    return np.asarray(res.GetSolution(a))


def objective(Q, q, a):
    return 0.5 * a @ Q @ a + q @ a


def kmp_like_problem(rng, n_points, out_dim, kind, m_scale=1.0):
    """Q = G^T M G, q = G^T m - C for a block-diagonal G with F rows per point.

    kind "box": rows +e_k and -e_k (a box, singular Q); "redundant": F = out_dim + 2 random
    rows (singular); "generic": F = 1 random row per point (PD Q).
    """
    t = np.linspace(0.0, 3.0, n_points)
    K = np.kron(np.exp(-2.0 * (t[:, None] - t[None, :]) ** 2), np.eye(out_dim))
    B = rng.normal(size=(n_points * out_dim, n_points * out_dim))
    Sigma = 0.05 * np.eye(n_points * out_dim) + 0.01 * (B @ B.T) / (n_points * out_dim)
    Sigma = np.kron(np.eye(n_points), np.ones((out_dim, out_dim))) * Sigma  # block-diag
    A = np.linalg.inv(K + 1.0 * Sigma)
    M = K @ A @ Sigma
    M = 0.5 * (M + M.T)
    # As in the KMP, the unconstrained prediction m = K A mu is smooth in time.
    m = K @ A @ (m_scale * rng.normal(size=n_points * out_dim))
    if kind == "box":
        rows = np.vstack([np.eye(out_dim), -np.eye(out_dim)])
        half = rng.uniform(0.2, 1.0, size=out_dim)
        centre = rng.normal(scale=0.3, size=out_dim)
        c_pt = np.concatenate([centre - half, -(centre + half)])
    elif kind == "redundant":
        rows = rng.normal(size=(out_dim + 2, out_dim))
        rows[-1] = rows[0]                     # an exact duplicate as well
        c_pt = rows @ rng.normal(scale=0.1, size=out_dim) - rng.uniform(0.0, 0.8,
                                                                       size=len(rows))
        c_pt[-1] = c_pt[0]
    else:
        rows = rng.normal(size=(1, out_dim))
        c_pt = rng.normal(scale=0.5, size=1)
    F = len(rows)
    G = np.zeros((n_points * out_dim, n_points * F))
    for n in range(n_points):
        G[n * out_dim:(n + 1) * out_dim, n * F:(n + 1) * F] = rows.T
    C = np.tile(c_pt, n_points)
    Q = G.T @ M @ G
    Q = 0.5 * (Q + Q.T)
    return Q, G.T @ m - C


@settings(max_examples=20, derandomize=True)
@given(seed=st.integers(0, 2**31 - 1), n_points=st.integers(1, 8),
       out_dim=st.integers(1, 3), kind=st.sampled_from(["box", "redundant", "generic"]))
def test_kmp_like_matches_clarabel(seed, n_points, out_dim, kind):
    rng = np.random.default_rng(seed)
    Q, q = kmp_like_problem(rng, n_points, out_dim, kind)
    alpha, mask = solve_nnqp(Q, q)
    assert np.all(alpha >= 0)
    assert np.array_equal(mask, alpha > 0)
    assert kkt_residual(Q, q, alpha) <= KKT_TOL
    ref = drake_solve(Q, q, "clarabel")
    f, f_ref = objective(Q, q, alpha), objective(Q, q, ref)
    # Never worse than the reference solver, and equal to its accuracy.
    assert f <= f_ref + 1e-9 * max(1.0, abs(f_ref))
    assert f == pytest.approx(f_ref, rel=1e-6, abs=1e-8)
    # The primal prediction (what the KMP uses) is unique even when alpha is not.
    assert np.allclose(Q @ alpha, Q @ ref, atol=1e-6)


@settings(max_examples=20, derandomize=True)
@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 30), rank_frac=st.floats(0.2, 1.0),
       dup=st.booleans())
def test_random_psd_matches_osqp_and_clarabel(seed, n, rank_frac, dup):
    """Random PSD Q = A^T A (rank r <= n, optionally with g/-g column pairs) and a bounded q."""
    rng = np.random.default_rng(seed)
    r = max(1, int(round(rank_frac * n)))
    A = rng.normal(size=(r, n))
    # Column norms in [0.3, 2]: a near-zero column makes OSQP's unboundedness test fire.
    A *= rng.uniform(0.3, 2.0, size=n) / np.linalg.norm(A, axis=0)
    if dup and n >= 2:
        A[:, 1] = -A[:, 0]                      # the g, -g structure of a box constraint
    Q = A.T @ A
    # q = A^T y + v with v >= 0 keeps the problem bounded: q^T d = v^T d >= 0 on every
    # ray d >= 0 with Q d = 0.
    q = A.T @ rng.normal(size=r) + np.abs(rng.normal(size=n)) * rng.integers(0, 2, size=n)
    alpha, mask = solve_nnqp(Q, q)
    assert kkt_residual(Q, q, alpha) <= KKT_TOL * max(1.0, np.abs(q).max())
    for solver in ("clarabel", "osqp"):
        ref = drake_solve(Q, q, solver)
        f, f_ref = objective(Q, q, alpha), objective(Q, q, ref)
        assert f <= f_ref + 1e-7 * max(1.0, abs(f_ref)), solver
    if r == n and not dup:                      # PD: the minimiser is unique
        assert np.allclose(alpha, drake_solve(Q, q, "clarabel"), atol=1e-6)


def test_fast_exit_when_q_nonnegative():
    Q = np.array([[2.0, -2.0], [-2.0, 2.0]])
    alpha, mask, info = solve_nnqp(Q, np.array([0.5, 0.0]), return_info=True)
    assert np.array_equal(alpha, [0.0, 0.0]) and not mask.any()
    assert info.fast_exit and info.iterations == 0


def test_one_active_constraint_exact():
    # 1/2 * 4 a^2 - 2 a -> a = 0.5; second variable has positive gradient.
    Q = np.array([[4.0, 1.0], [1.0, 3.0]])
    q = np.array([-2.0, 1.0])
    alpha, mask = solve_nnqp(Q, q)
    assert alpha == pytest.approx([0.5, 0.0], abs=1e-15)
    assert mask.tolist() == [True, False]


def test_box_rows_opposite_give_singular_q_and_pick_the_right_side():
    # eta in [-1, 1] via g = +1, c = -1 and g = -1, c = -1; unconstrained m = 3 violates
    # eta <= 1 only: alpha_upper = (3 - 1) / M.
    M = 0.5
    G = np.array([[1.0, -1.0]])
    Q = G.T * M @ G
    q = G.T.ravel() * 3.0 - np.array([-1.0, -1.0])
    alpha, mask = solve_nnqp(Q, q)
    assert mask.tolist() == [False, True]
    assert alpha[1] == pytest.approx(2.0 / M, rel=1e-14)
    eta = 3.0 + M * (G @ alpha)[0]
    assert eta == pytest.approx(1.0, abs=1e-12)


def test_dependent_columns_swap_through_null_space():
    # Columns 0 and 2 are identical (a duplicated constraint): Q singular. Warm start on
    # both forces the dependent path; the answer must still satisfy KKT.
    A = np.array([[1.0, 0.5, 1.0], [0.0, 1.0, 0.0]])
    Q = A.T @ A
    q = np.array([-1.0, -1.0, -1.2])
    alpha, mask = solve_nnqp(Q, q, active=np.array([True, True, True]))
    assert kkt_residual(Q, q, alpha) <= KKT_TOL
    alpha2, _ = solve_nnqp(Q, q)
    assert objective(Q, q, alpha) == pytest.approx(objective(Q, q, alpha2), abs=1e-12)
    # Column 2 has the larger pull (-1.2): the solution uses it, not its duplicate.
    assert alpha2[0] == 0.0 and alpha2[2] > 0


def test_infeasible_box_raises_with_rows():
    # eta >= 1 and eta <= -1 at one point: dual unbounded along alpha_0 = alpha_1.
    M = 0.5
    G = np.array([[1.0, -1.0]])
    Q = G.T * M @ G
    q = G.T.ravel() * 0.0 - np.array([1.0, 1.0])
    with pytest.raises(NnqpInfeasibleError, match="infeasible") as err:
        solve_nnqp(Q, q)
    assert set(err.value.rows) == {0, 1}
    ray = err.value.ray
    assert np.all(ray >= 0) and np.allclose(Q @ ray, 0) and q @ ray < 0
    assert isinstance(err.value, ValueError)


def test_zero_column_with_negative_q_is_unbounded():
    Q = np.zeros((2, 2))
    Q[0, 0] = 1.0
    with pytest.raises(NnqpInfeasibleError):
        solve_nnqp(Q, np.array([-1.0, -1.0]))


def test_warm_start_agrees_and_saves_iterations():
    rng = np.random.default_rng(3)
    Q, q = kmp_like_problem(rng, 10, 2, "box", m_scale=3.0)   # several constraints bind
    a_cold, m_cold, i_cold = solve_nnqp(Q, q, return_info=True)
    assert m_cold.sum() >= 2
    a_warm, m_warm, i_warm = solve_nnqp(Q, q, active=m_cold, return_info=True)
    assert np.allclose(a_warm, a_cold, atol=1e-12)
    assert np.array_equal(m_warm, m_cold)
    assert i_warm.warm_started and i_warm.iterations < i_cold.iterations
    # A wrong warm start (the complement) still converges to the same point.
    a_bad, _ = solve_nnqp(Q, q, active=~m_cold)
    assert np.allclose(Q @ a_bad, Q @ a_cold, atol=1e-9)
    # Indices work as well as masks.
    a_idx, _ = solve_nnqp(Q, q, active=np.flatnonzero(m_cold))
    assert np.allclose(a_idx, a_cold, atol=1e-12)


def test_iteration_limit_raises_with_best_iterate():
    rng = np.random.default_rng(5)
    A = rng.normal(size=(12, 12))
    Q = A.T @ A
    q = -np.abs(rng.normal(size=12)) * 10
    full, mask = solve_nnqp(Q, q)
    assert mask.sum() >= 2
    with pytest.raises(NnqpNotConvergedError, match="iteration limit") as err:
        solve_nnqp(Q, q, max_iter=1)
    assert np.all(err.value.alpha >= 0) and err.value.iterations <= 1
    assert isinstance(err.value, RuntimeError)


@pytest.mark.parametrize("Q, q, active, field", [
    (np.eye(2), np.zeros((2, 1)), None, "q"),
    (np.eye(3), np.zeros(2), None, "Q"),
    (np.eye(2) * np.nan, np.zeros(2), None, "Q"),
    (np.eye(2), np.array([np.inf, 0.0]), None, "q"),
    (-np.eye(2), np.zeros(2), None, "Q"),
    (np.eye(2), np.zeros(2), np.array([True]), "active"),
    (np.eye(2), np.zeros(2), np.array([5]), "active"),
])
def test_bad_input_names_the_field(Q, q, active, field):
    with pytest.raises(ValueError, match=f"^{field}:"):
        solve_nnqp(Q, q, active=active)


def test_empty_problem():
    alpha, mask = solve_nnqp(np.zeros((0, 0)), np.zeros(0))
    assert alpha.shape == (0,) and mask.shape == (0,)
