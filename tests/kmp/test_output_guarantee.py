"""The hard-constraint guarantee holds on the returned output (not only on the dual).

Every entry point either returns outputs that meet g^T eta(s_n) >= c_n - 1e-7 at the
reference points, or raises an error that says why (QpSolveError with the worst residual,
InfeasibleConstraintsError only with a certificate): never a silent violation. The first
tests are the failing cases found by probing (ill-conditioned covariances make
K + gamma Sigma nearly singular, cond ~ 1e18); the property tests draw such problems.
"""
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kgrl_drake.kmp import (InfeasibleConstraintsError, LcNsKmp, QpSolveError,
                            RecedingHorizonStepper, lcns_kmp_predict)
from kgrl_drake.kmp.qp import ACCEPT_TOL, SOLVERS

N = 100
S = np.linspace(0.0, 1.0, N)
MU = np.column_stack([0.3 * np.sin(3 * S) + 0.05, 0.2 * S])
X_MAX = [[-1.0, 0.0]], [-0.1]                 # x <= 0.1 cuts through the mean's x


def _sigma(var_x, var_y):
    return np.tile(np.diag([var_x, var_y]), (N, 1, 1))


def _worst(G, c, eta):
    G = np.broadcast_to(np.asarray(G, float), (len(eta),) + np.shape(G)[-2:])
    c = np.broadcast_to(np.asarray(c, float), (len(eta), np.shape(c)[-1]))
    return float((np.einsum("nfo,no->nf", G, eta) - c).min())


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("var_x", [1e-12, 1e-10])
def test_ill_conditioned_covariance_output_meets_the_constraint(solver, var_x):
    """diag(1e-12, 1e6) returned max x = 0.10022 (a violation of 2.2e-4) with status
    found; var_x = 1e-10 gave 3.8e-7, or 'did not reach the constraints' (clarabel)."""
    sigma = _sigma(var_x, 1e6)
    model = LcNsKmp(S, MU, sigma, lam=1.0, beta=1.0, G=X_MAX[0], c=X_MAX[1], solver=solver)
    eta = model.predict(S, xi=[[0.3, 0.1]], s_xi=[0.5])
    assert _worst(*X_MAX, eta) >= -ACCEPT_TOL
    assert np.any(np.abs(eta[:, 0] - 0.1) < 1e-6), "the constraint should be active"
    eta = lcns_kmp_predict(S, MU, sigma, S, lam=1.0, beta=1.0, G=X_MAX[0], c=X_MAX[1],
                           xi=[[0.3, 0.1]], s_xi=[0.5], solver=solver)
    assert _worst(*X_MAX, eta) >= -ACCEPT_TOL


def test_functional_default_on_the_probed_case():
    eta = lcns_kmp_predict(S, MU, _sigma(1e-12, 1e6), S, lam=1.0, beta=1.0, G=X_MAX[0],
                           c=X_MAX[1])
    assert eta[:, 0].max() <= 0.1 + ACCEPT_TOL


def test_a_query_at_a_reference_input_gets_the_checked_output():
    model = LcNsKmp(S, MU, _sigma(1e-12, 1e6), lam=1.0, beta=1.0, G=X_MAX[0], c=X_MAX[1])
    eta = model.predict(S)
    one = model.predict(S[[3, 50]] * (1 + 1e-15))
    np.testing.assert_array_equal(one, eta[[3, 50]])


@pytest.mark.parametrize("solver", SOLVERS)
def test_stepper_h40_commands_meet_the_constraint(solver):
    """The stepper with h = 40 reported solved=True with a violation of 8e-6."""
    st_ = RecedingHorizonStepper(S, MU, _sigma(1e-12, 1e-2), horizon=40, G=X_MAX[0],
                                 c=X_MAX[1], solver=solver, precompute=False)
    rng = np.random.default_rng(0)
    for n in range(0, N, 3):
        res = st_.step(n, MU[n] + rng.normal(0.0, 0.3, 2))
        assert res.solved, n
        assert res.command[0] <= 0.1 + ACCEPT_TOL, (n, res.command)


def test_a_nearly_infeasible_box_is_reported_with_its_worst_residual():
    """Covariance eigenvalues 1e-11 .. 6e6 under a rotation: the box needs multipliers of
    ~1e9, too large to certify either way. It raised 'osqp did not reach the constraints
    (worst residual -2.81e+09)'; now QpSolveError carries the worst residual of the best
    answer and says why."""
    p = box_problem(19, 1.0, 12)
    model = LcNsKmp(p["s"], p["mu"], p["sigma"], lam=p["lam"], beta=p["beta"], G=p["G"],
                    c=p["c"])
    with pytest.raises(QpSolveError, match="nearly infeasible through the kernel") as err:
        model.predict(p["s"], xi=p["xi"][None], s_xi=[p["s_xi"]])
    assert -1e-6 < err.value.min_residual < 0


# ---- property tests -------------------------------------------------------------------
def _rotation(theta):
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


@st.composite
def problems(draw, max_n=150):
    """Covariance eigenvalues 1e-12 .. 1e6 with random rotations, N up to ``max_n``
    (mostly small), inputs in [0, 1] or [0, 12], lam and beta 0.1 .. 10, a box through
    the mean, one xi."""
    big = draw(st.integers(0, 19)) == 0
    n = draw(st.integers(40, max_n) if big else st.integers(2, 30))
    span = draw(st.sampled_from([1.0, 12.0]))
    return box_problem(n, span, draw(st.integers(0, 2 ** 32 - 1)))


def box_problem(n, span, seed):
    """One problem of :func:`problems`, from its size, input span and seed."""
    rng = np.random.default_rng(seed)
    s = np.sort(rng.uniform(0.0, span, n))
    s = s[np.concatenate([[True], np.diff(s) > 1e-9 * span])]
    n = len(s)
    t = s / span
    mu = np.column_stack([rng.uniform(-1, 1) * np.sin(rng.uniform(1, 8) * t + rng.uniform(0, 6)),
                          rng.uniform(-1, 1) * t + rng.uniform(-0.5, 0.5)])
    e = rng.uniform(-12.0, 6.0, 2)
    spread = rng.uniform(0.0, 3.0)                        # variation along s, in decades
    bump = 10 ** (spread * np.exp(-((t - rng.uniform()) ** 2) / 0.05))
    theta = rng.uniform(0, np.pi) + rng.uniform(-1, 1) * t if rng.uniform() < 0.5 else \
        np.full(n, rng.uniform(0, np.pi))
    sigma = np.stack([_rotation(a) @ np.diag(10 ** e * b) @ _rotation(a).T
                      for a, b in zip(theta, bump)])
    sigma = 0.5 * (sigma + np.swapaxes(sigma, 1, 2))
    # A box cutting through the mean: bounds at quantiles of the mean.
    qx = np.quantile(mu[:, 0], rng.uniform(0.1, 0.9, 2))
    qy = np.quantile(mu[:, 1], rng.uniform(0.1, 0.9, 2))
    G = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    c = np.array([qx.min(), -qx.max(), qy.min() - 0.3, -qy.max() - 0.3])
    keep = rng.uniform(size=4) < 0.7
    keep[rng.integers(4)] = True
    lam, beta = 10 ** rng.uniform(-1, 1, 2)
    xi = mu[rng.integers(n)] + rng.normal(0.0, 0.5, 2)
    return dict(s=s, mu=mu, sigma=sigma, G=G[keep], c=c[keep], lam=lam, beta=beta,
                xi=xi, s_xi=s[rng.integers(n)], l=2.0)


def _outcome(fn):
    """'ok' when fn returns an output that meets the constraints, 'reported' for an
    error that says why, 'silent' for a violating output."""
    try:
        worst = fn()
    except (QpSolveError, InfeasibleConstraintsError):
        return "reported"
    return "ok" if worst >= -ACCEPT_TOL else f"silent violation {worst:.3g}"


EXAMPLES = 2000
PROPERTY = settings(max_examples=EXAMPLES, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@pytest.mark.parametrize("solver", SOLVERS)
def test_no_silent_violation_for_any_solver(solver):
    counts: dict[str, int] = {}

    @PROPERTY
    @given(p=problems())
    def check(p):
        def run():
            model = LcNsKmp(p["s"], p["mu"], p["sigma"], l=p["l"], lam=p["lam"],
                            beta=p["beta"], G=p["G"], c=p["c"], solver=solver)
            eta = model.predict(p["s"], xi=p["xi"][None], s_xi=[p["s_xi"]])
            return _worst(p["G"], p["c"], eta)
        out = _outcome(run)
        counts[out] = counts.get(out, 0) + 1
        assert not out.startswith("silent"), out

    check()
    assert sum(counts.values()) >= EXAMPLES
    assert counts.get("ok", 0) >= 0.95 * EXAMPLES, counts     # feasible problems get solved


def test_no_silent_violation_in_the_stepper():
    counts: dict[str, int] = {}

    @PROPERTY
    @given(p=problems(max_n=50), h=st.integers(1, 50),
           solver=st.sampled_from(SOLVERS), steps=st.integers(0, 2 ** 16))
    def check(p, h, solver, steps):
        n_pts = len(p["s"])
        rng = np.random.default_rng(steps)

        def run():
            stp = RecedingHorizonStepper(p["s"], p["mu"], p["sigma"], horizon=h, l=p["l"],
                                         lam=p["lam"], beta=p["beta"], G=p["G"], c=p["c"],
                                         solver=solver, precompute=False)
            worst = np.inf
            for n in rng.choice(n_pts, size=min(n_pts, 2), replace=False):
                res = stp.step(int(n), p["mu"][n] + rng.normal(0.0, 1.0, 2))
                worst = min(worst, _worst(p["G"], p["c"], res.command[None]))
            return worst
        out = _outcome(run)
        counts[out] = counts.get(out, 0) + 1
        assert not out.startswith("silent"), out

    check()
    assert sum(counts.values()) >= EXAMPLES
    assert counts.get("ok", 0) >= 0.95 * EXAMPLES, counts
