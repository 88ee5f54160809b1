"""Regression: the Drake/OSQP reference path on ill-conditioned receding-horizon windows.

The KMP benchmark found one-shot ``lcns_kmp_predict`` raising "jointly infeasible" on
about half of the 6D pose windows (h = 25 and 50), and the OSQP stepper falling back on a
quarter of its steps, where Clarabel and the active-set solver solve them. Cause: Q scales
with the covariance (|Q| ~ 1e-4 .. 1e-6), OSQP's dual-infeasibility test is absolute, so
unscaled OSQP stopped after 50 iterations with ``DualInfeasible``, and that status was
taken as proof. ``data/kmp_window_h25.npz`` is the benchmark's repro window (10 kB); the
other windows are rebuilt here with the benchmark's generator and seed.
"""
import numpy as np
import pytest

from kgrl_drake.kmp import (InfeasibleConstraintsError, LcNsKmp, NonNegativeQp,
                            RecedingHorizonStepper, lcns_kmp_predict)
from kgrl_drake.kmp import active_set, synthetic
from kgrl_drake.kmp import qp as qp_module
from pathlib import Path

DATA = Path(__file__).parent / "data" / "kmp_window_h25.npz"
SOLVERS = ("osqp", "clarabel", "active-set")
AGREE = 1e-6


def pose_reference(seed=0, n_steps=400, t_end=10.0):
    """The benchmark's 6D pose reference (``kgrl_drake.kmp.synthetic``) and its episode
    actions xi ~ N(0, 1000^2 I), rng seed 0, one row per step."""
    P = synthetic.pose_reference(seed, n_steps, t_end)
    t, mu, sigma, g, c = P["s"], P["mu"], P["sigma"], P["g"], P["c"]
    xis = np.random.default_rng(seed).normal(scale=1000.0, size=(n_steps, 6))
    return t, mu, sigma, g, c, xis


POSE = pose_reference()
# Windows where unscaled OSQP claimed DualInfeasible (benchmark episode, seed 0).
BAD_WINDOWS = (3, 6, 14, 29)


def _raw_osqp_status(Q, q):
    """Plain Drake OSQP on the unscaled QP, as before the fix (the failure mode)."""
    from pydrake.solvers import MathematicalProgram, OsqpSolver, SolverOptions

    n = len(q)
    prog = MathematicalProgram()
    a = prog.NewContinuousVariables(n)
    prog.AddQuadraticCost(Q, q, a, is_convex=True)
    prog.AddBoundingBoxConstraint(np.zeros(n), np.full(n, np.inf), a)
    opts = SolverOptions()
    for key, val in (("eps_abs", 1e-9), ("eps_rel", 1e-9), ("max_iter", 20000),
                     ("polishing", 0), ("verbose", 0)):
        opts.SetOption(OsqpSolver.id(), key, val)
    return str(OsqpSolver().Solve(prog, None, opts).get_solution_result())


def _predict_all(s, mu, sigma, G, c, xi, s_xi, s_query):
    out, status = {}, {}
    for solver in SOLVERS:
        m = LcNsKmp(s, mu, sigma, l=2.0, lam=1.0, beta=1.0, G=G, c=c, solver=solver)
        out[solver] = m.predict(s_query, xi=xi, s_xi=s_xi)
        status[solver] = m.last_status_
    return out, status


def _assert_agree(out):
    scale = max(1.0, float(np.abs(out["osqp"]).max()))
    for solver in ("clarabel", "active-set"):
        assert np.abs(out[solver] - out["osqp"]).max() <= AGREE * scale, solver


def test_repro_window_osqp_clarabel_and_active_set_agree():
    d = np.load(DATA)
    s, mu, sigma, G, c = d["s"], d["mu"], d["sigma"], d["G"], d["c"]
    model = LcNsKmp(s, mu, sigma, l=2.0, lam=1.0, beta=1.0, G=G, c=c)
    Q, q0 = model.dual_qp()
    assert np.abs(Q).max() < 1e-3                     # the ill-scaled regime of the bug
    out, status = _predict_all(s, mu, sigma, G, c, d["xi"], d["s_xi"], s)
    # OSQP itself answered (its iterate was polished exactly, no fallback solver needed)
    # and did not call the feasible problem infeasible.
    assert status["osqp"].startswith("osqp k") and "after:" not in status["osqp"], status["osqp"]
    assert "Infeasible" not in status["osqp"]
    _assert_agree(out)
    residual = out["osqp"] @ G.T - c
    assert residual.min() >= -1e-6
    assert residual.min() <= 1e-8, "a constraint should be active in this window"
    one = lcns_kmp_predict(s, mu, sigma, s[:1], l=2.0, lam=1.0, beta=1.0, G=G, c=c,
                           xi=d["xi"], s_xi=d["s_xi"])
    np.testing.assert_allclose(one[0], out["osqp"][0], atol=1e-9)


@pytest.mark.parametrize("h", [25, 50])
def test_pose_windows_that_osqp_called_infeasible(h):
    s, mu, sigma, g, c, xis = POSE
    for n in BAD_WINDOWS:
        w = slice(n, n + h)
        model = LcNsKmp(s[w], mu[w], sigma[w], l=2.0, lam=1.0, beta=1.0, G=g, c=c,
                        working_set=False)
        st = RecedingHorizonStepper(s[w], mu[w], sigma[w], horizon=h, G=g, c=c,
                                    precompute=False)
        win = st._window(0).maps
        q = win.q0 + win.Q1 @ xis[n]
        assert "DualInfeasible" in _raw_osqp_status(win.Q, q), f"n={n}: not the failure mode"
        out, status = _predict_all(s[w], mu[w], sigma[w], g, c, xis[n][None], s[w][:1], s[w])
        # h = 50 has N F = 200 rows: the default is the working set, whose small QPs go to
        # the active-set solver; OSQP answers the full QP (model, working_set=False).
        full = model.predict(s[w], xi=xis[n][None], s_xi=s[w][:1])
        osqp_status = status["osqp"] if h == 25 else model.last_status_
        assert osqp_status.startswith("osqp k"), (n, osqp_status)
        assert "Infeasible" not in osqp_status and "after:" not in osqp_status, n
        _assert_agree(out)
        assert (out["osqp"] @ g.T - c).min() >= -1e-6
        np.testing.assert_allclose(full, out["osqp"], atol=AGREE)


def test_osqp_stepper_solves_every_step_and_matches_active_set():
    s, mu, sigma, g, c, xis = POSE
    n_steps = 120
    kw = dict(horizon=25, l=2.0, lam=1.0, beta=1.0, G=g, c=c)
    osqp = RecedingHorizonStepper(s[:n_steps], mu[:n_steps], sigma[:n_steps], solver="osqp",
                                  **kw)
    fast = RecedingHorizonStepper(s[:n_steps], mu[:n_steps], sigma[:n_steps], **kw)
    assert fast.solver == "active-set"                 # the stepper's default
    prev, active = None, 0
    for n in range(n_steps):
        ro = osqp.step(n, xis[n])
        ra = fast.step(n, xis[n], warm_start=prev)
        prev = ra.alpha
        assert ro.solved and ra.solved, n
        scale = max(1.0, float(np.abs(ro.command).max()))
        assert np.abs(ra.command - ro.command).max() <= AGREE * scale, n
        active += ro.n_active > 0
    assert active >= 30, "the episode needs active constraints"


def test_osqp_iterate_is_refined_when_it_stops_unconverged():
    d = np.load(DATA)
    model = LcNsKmp(d["s"], d["mu"], d["sigma"], l=2.0, lam=1.0, beta=1.0, G=d["G"], c=d["c"])
    Q, q = model.dual_qp()
    q = q - 0.05 * np.abs(q).max()                    # many rows violated at alpha = 0
    want, _ = active_set.solve_nnqp(Q, q)
    qp = NonNegativeQp(len(q), "osqp")
    from pydrake.solvers import OsqpSolver
    qp.program("osqp").options.SetOption(OsqpSolver.id(), "max_iter", 3)
    sol = qp.solve(Q, q)
    assert sol.success and "IterationLimit" in sol.status, sol.status
    np.testing.assert_allclose(sol.alpha, want, atol=1e-8 * max(1.0, np.abs(want).max()))


def test_an_uncertified_infeasibility_claim_is_not_believed(monkeypatch):
    d = np.load(DATA)
    model = LcNsKmp(d["s"], d["mu"], d["sigma"], l=2.0, lam=1.0, beta=1.0, G=d["G"], c=d["c"])
    Q, q = model.dual_qp()
    q = q - 0.05 * np.abs(q).max()
    want, _ = active_set.solve_nnqp(Q, q)

    def lying(self, Q, q, initial_guess):
        return np.full(len(q), 2.0e9), "kDualInfeasible"

    monkeypatch.setattr(qp_module._DrakeNnqp, "solve", lying)
    sol = NonNegativeQp(len(q), "osqp").solve(Q, q)
    assert sol.success and sol.ray is None
    np.testing.assert_allclose(sol.alpha, want, atol=1e-8 * max(1.0, np.abs(want).max()))


@pytest.mark.parametrize("solver", SOLVERS)
def test_really_infeasible_window_names_the_point(solver):
    d = np.load(DATA)
    s, mu, sigma = d["s"], d["mu"], d["sigma"]
    N = len(s)
    G = np.broadcast_to(d["G"], (N, 4, 6)).copy()
    c = np.broadcast_to(d["c"], (N, 4)).copy()
    G = np.concatenate([G, np.zeros((N, 1, 6))], axis=1)
    c = np.concatenate([c, np.full((N, 1), -1.0)], axis=1)     # 0 >= -1: always true
    G[7, 4, 0], c[7, 4] = 1.0, 0.2            # x >= 0.2 at n = 7, with x <= 0.13 there
    with pytest.raises(InfeasibleConstraintsError,
                       match=r"^G: constraints are infeasible at reference point\(s\) n=7 "
                             r"\(s=0\.25") as err:
        LcNsKmp(s, mu, sigma, l=2.0, lam=1.0, beta=1.0, G=G, c=c, solver=solver).predict(
            s[:1], xi=d["xi"], s_xi=d["s_xi"])
    assert err.value.points == (7,)


def test_certify_ray_accepts_proofs_and_rejects_near_misses():
    # Opposite rows at one point: Q d = 0 exactly for d = (1, 1), q^T d = -1 < 0.
    Q = np.array([[2e-5, -2e-5], [-2e-5, 2e-5]])
    q = np.array([-0.6, -0.4 + 1e-3])
    assert qp_module.certify_ray(Q, q, np.array([1.0, 1.0]))
    assert not qp_module.certify_ray(Q, q, np.array([1.0, -1.0]))     # d >= 0 fails
    assert not qp_module.certify_ray(Q, -q, np.array([1.0, 1.0]))     # q^T d > 0
    # Nearly singular but not singular: a trustworthy alpha meets the constraints.
    Qn = Q + np.diag([1e-9, 0.0])
    assert not qp_module.certify_ray(Qn, q, np.array([1.0, 1.0]))
    sol = NonNegativeQp(2, "osqp").solve(Qn, q)
    assert sol.success and sol.ray is None and sol.min_residual >= -1e-7
    bad = NonNegativeQp(2, "osqp").solve(Q, q)
    assert not bad.success and bad.ray is not None and bad.status.startswith("DualInfeasible")


def test_osqp_prints_nothing(capfd):
    NonNegativeQp(3, "osqp").solve(np.eye(3), -np.ones(3))   # no active bound at the optimum
    NonNegativeQp(3, "active-set").solve(np.eye(3), -np.ones(3))
    out, _ = capfd.readouterr()
    assert out == ""


@pytest.mark.parametrize("solver", SOLVERS)
def test_jointly_infeasible_on_the_working_set_is_certified(solver):
    """N F = 120 > 100 rows: the working-set path. eta = w phi(s) with one bump phi > 0,
    so eta(s_10) >= 1 and eta(s_40) <= -1 cannot both hold (each alone can)."""
    from _kmp_oracle import BumpKernel

    N = 60
    s = np.linspace(0.0, 1.0, N)
    G = np.zeros((N, 2, 1))
    c = np.full((N, 2), -1.0)                  # 0 >= -1: harmless rows
    G[10, 0, 0], c[10, 0] = 1.0, 1.0
    G[40, 1, 0], c[40, 1] = -1.0, 1.0
    model = LcNsKmp(s, np.zeros((N, 1)), np.tile(1e-4 * np.eye(1), (N, 1, 1)), G=G, c=c,
                    kernel=BumpKernel([0.5], 0.5), solver=solver)
    assert model.working_set
    with pytest.raises(InfeasibleConstraintsError,
                       match=r"^G: constraints are jointly infeasible .*rows n\*F\+f \[20, 81\]"
                             r".*points \[10, 40\]") as err:
        model.predict(s)
    assert err.value.points == () and err.value.rows == (20, 81)


@pytest.mark.parametrize("solver", SOLVERS)
def test_multipliers_that_diverge_on_a_rounding_singular_q_are_a_certified_ray(solver):
    """The working-set Q of the test above, as numpy 2.4 rounds it: rank one up to an
    eigenvalue ratio of 1.1e-11, just above the active-set solver's singularity test, so
    it saw no exact ray and its multipliers grew to 4e15. Their direction is the ray."""
    Q = np.array([[1.4541068302620472e-06, -1.6981164844704685e-06],
                  [-1.6981164844704685e-06, 1.9830727254362395e-06]])
    sol = NonNegativeQp(2, solver).solve(Q, np.array([-1.0, -1.0]))
    assert not sol.success and sol.ray is not None and sol.status.startswith("DualInfeasible")
    assert qp_module.certify_ray(Q, np.array([-1.0, -1.0]), sol.ray)
