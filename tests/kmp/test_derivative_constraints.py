"""Derivative (velocity) constraints g_v^T eta_dot(s_n) >= c_v on a position-only LC-NS-KMP:
the kernelised dual equals the primal with derivative features (finite-basis oracle), the
returned derivative meets the rows at the references, random xi never breaks a speed
limit, and bad input names its field."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kgrl_drake.kmp import (InfeasibleConstraintsError, LcNsKmp, NonFiniteError,
                            RecedingHorizonStepper, ShapeError)
from _kmp_oracle import BumpKernel, primal_predict


def _problem(seed, N=16, O=2):
    rng = np.random.default_rng(seed)
    s = np.linspace(0.0, 3.0, N)
    mu = np.column_stack([np.sin(1.7 * s + k) for k in range(O)]) + 0.05 * rng.normal(size=(N, O))
    sigma = np.empty((N, O, O))
    for n in range(N):
        R = rng.normal(size=(O, O))
        sigma[n] = 0.02 * (R @ R.T) / O + (0.01 + 0.2 * (n > N // 2)) * np.eye(O)
    return s, mu, sigma


def _speed_rows(O, vmax):
    """|eta_dot_o| <= vmax for every output o: 2 O rows."""
    return np.vstack([-np.eye(O), np.eye(O)]), np.full(2 * O, -vmax)


@pytest.mark.parametrize("solver", ["osqp", "clarabel", "active-set"])
@pytest.mark.parametrize("seed", [0, 1])
def test_derivative_rows_match_the_primal_with_derivative_features(seed, solver):
    s, mu, sigma = _problem(seed)
    N, O = mu.shape
    kernel = BumpKernel(np.linspace(-0.5, 3.5, 12), 0.45)
    Gv, cv = _speed_rows(O, 1.0)
    Gv = np.broadcast_to(Gv, (N,) + Gv.shape).copy()
    Gv[::3, 0, 1] = 0.4                               # a slanted row on some points
    cv = np.broadcast_to(cv, (N, len(cv))).copy()
    G = np.broadcast_to([[-1.0, 0.0]], (N, 1, O)).copy()          # eta_0 <= 0.8
    c = np.full((N, 1), -0.8)
    xi, s_xi = np.array([[1.5, -2.0]]), np.array([1.4])
    sq = np.concatenate([s, np.linspace(-0.2, 3.2, 19)])
    model = LcNsKmp(s, mu, sigma, lam=0.7, beta=1.3, G=G, c=c, G_v=Gv, c_v=cv,
                    kernel=kernel, solver=solver)
    eta, eta_dot = model.predict_with_derivative(sq, xi=xi, s_xi=s_xi)
    nf = N * G.shape[1]
    assert np.count_nonzero(model.alpha_[nf:]) >= 2, "the test needs active derivative rows"
    assert np.count_nonzero(model.alpha_[:nf]) >= 1, "the test needs active position rows"
    want, want_dot = primal_predict(kernel, s, mu, sigma, sq, lam=0.7, beta=1.3, G=G, c=c,
                                    xi=xi, s_xi=s_xi, G_v=Gv, c_v=cv, derivative=True)
    np.testing.assert_allclose(eta, want, atol=1e-6, rtol=0)
    np.testing.assert_allclose(eta_dot, want_dot, atol=1e-6, rtol=0)
    np.testing.assert_allclose(model.predict(sq, xi=xi, s_xi=s_xi), eta, atol=1e-12)
    # The guarantee, on the returned outputs at the reference points.
    assert (np.einsum("nfo,no->nf", Gv, eta_dot[:N]) - cv).min() >= -1e-7
    assert (np.einsum("nfo,no->nf", G, eta[:N]) - c).min() >= -1e-7


def test_dual_qp_with_derivative_rows_is_the_primal_dual():
    """Q and q of Eq. (16) with mixed rows equal B^T H^-1 B and B^T w0 - C of the primal
    with derivative features (H = Phi Sigma^-1 Phi^T + gamma I); the fast form is used."""
    s, mu, sigma = _problem(4)
    N, O = mu.shape
    kernel = BumpKernel(np.linspace(-0.5, 3.5, 12), 0.45)
    Gv, cv = _speed_rows(O, 1.0)
    G, c = np.array([[-1.0, 0.3]]), np.array([-0.8])
    gamma = 1.7
    model = LcNsKmp(s, mu, sigma, lam=gamma, G=G, c=c, G_v=Gv, c_v=cv, kernel=kernel)
    Q, q = model.dual_qp(gamma)
    # The model holds each row divided by its length (the 1e-7 tolerance is then in the
    # output's units): the dual is that of the unit rows.
    G, c = G / np.linalg.norm(G), c / np.linalg.norm(G)
    Phi = np.hstack([np.kron(kernel.phi(x).T, np.eye(O)) for x in s])
    dPhi = np.hstack([np.kron(kernel.dphi(x).T, np.eye(O)) for x in s])
    Sinv = np.zeros((N * O, N * O))
    for n in range(N):
        Sinv[n * O:(n + 1) * O, n * O:(n + 1) * O] = np.linalg.inv(sigma[n])
    H = Phi @ Sinv @ Phi.T + gamma * np.eye(len(Phi))
    B = np.hstack([Phi @ np.kron(np.eye(N), G.T), dPhi @ np.kron(np.eye(N), Gv.T)])
    w0 = np.linalg.solve(H, Phi @ Sinv @ mu.reshape(-1))
    C = np.concatenate([np.tile(c, N), np.tile(cv, N)])
    np.testing.assert_allclose(Q, B.T @ np.linalg.solve(H, B), atol=1e-9)
    np.testing.assert_allclose(q, B.T @ w0 - C, atol=1e-9)
    model.predict(s)
    assert "explicit PSD" not in model.last_status_


def test_explicit_psd_output_map_with_derivative_rows_matches_the_primal():
    """The robust path (the explicit PSD map of [eta; eta_dot], used when rounding breaks
    the fast form) gives the same answer."""
    s, mu, sigma = _problem(5)
    N, O = mu.shape
    kernel = BumpKernel(np.linspace(-0.5, 3.5, 12), 0.45)
    Gv, cv = _speed_rows(O, 0.9)
    G, c = np.array([[-1.0, 0.0]]), np.array([-0.8])
    model = LcNsKmp(s, mu, sigma, lam=0.8, G=G, c=c, G_v=Gv, c_v=cv, kernel=kernel)
    model._fit(0.8).make_robust(sigma, model._K, "difference")
    eta, eta_dot = model.predict_with_derivative(s)
    assert np.count_nonzero(model.alpha_) >= 2
    want, want_dot = primal_predict(kernel, s, mu, sigma, s, lam=0.8, beta=0.0,
                                    G=np.broadcast_to(G, (N, 1, O)), c=np.full((N, 1), -0.8),
                                    G_v=np.broadcast_to(Gv, (N,) + Gv.shape),
                                    c_v=np.broadcast_to(cv, (N, len(cv))), derivative=True)
    np.testing.assert_allclose(eta, want, atol=1e-6, rtol=0)
    np.testing.assert_allclose(eta_dot, want_dot, atol=1e-6, rtol=0)


def test_derivative_rows_alone_without_null_space_match_the_primal():
    s, mu, sigma = _problem(2, O=3)
    N, O = mu.shape
    kernel = BumpKernel(np.linspace(-0.5, 3.5, 12), 0.45)
    Gv, cv = _speed_rows(O, 0.9)
    model = LcNsKmp(s, mu, sigma, lam=0.5, G_v=Gv, c_v=cv, kernel=kernel)
    eta, eta_dot = model.predict_with_derivative(s)
    assert np.count_nonzero(model.alpha_) >= 2
    want, want_dot = primal_predict(kernel, s, mu, sigma, s, lam=0.5, beta=0.0,
                                    G_v=np.broadcast_to(Gv, (N,) + Gv.shape),
                                    c_v=np.broadcast_to(cv, (N, len(cv))), derivative=True)
    np.testing.assert_allclose(eta, want, atol=1e-6, rtol=0)
    np.testing.assert_allclose(eta_dot, want_dot, atol=1e-6, rtol=0)


def test_derivative_is_the_derivative_of_the_prediction_and_slack_rows_change_nothing():
    s, mu, sigma = _problem(3)
    Gv, cv = _speed_rows(2, 0.8)
    xi = [[2.0, -1.0]]
    m = LcNsKmp(s, mu, sigma, beta=1.0, G_v=Gv, c_v=cv)
    sq = np.linspace(0.1, 2.9, 13)
    eta, eta_dot = m.predict_with_derivative(sq, xi=xi, s_xi=[1.0])
    assert np.count_nonzero(m.alpha_)
    h = 1e-6
    fd = (m.predict(sq + h, xi=xi, s_xi=[1.0]) - m.predict(sq - h, xi=xi, s_xi=[1.0])) / (2 * h)
    np.testing.assert_allclose(eta_dot, fd, atol=1e-6)
    free = LcNsKmp(s, mu, sigma, beta=1.0)
    slack = LcNsKmp(s, mu, sigma, beta=1.0, G_v=Gv, c_v=np.full(4, -1e3))
    np.testing.assert_allclose(slack.predict(sq, xi=xi, s_xi=[1.0]),
                               free.predict(sq, xi=xi, s_xi=[1.0]), atol=1e-12)
    assert not np.any(slack.alpha_)
    # Without the rows the derivative breaks the limit: the rows are what holds it.
    assert np.abs(free.predict_with_derivative(s, xi=xi, s_xi=[1.0])[1]).max() > 0.8 + 0.1


# ---- random xi never breaks a speed limit -------------------------------------------------
N_P = 40
S_P = np.linspace(0, 4, N_P)
MU_P = np.column_stack([np.sin(2 * S_P), 0.4 * S_P - 0.5])
SIG_P = (0.005 + 0.2 * np.exp(-3 * (S_P - 2) ** 2))[:, None, None] * np.eye(2)[None]
VMAX = 0.8 * np.abs(np.gradient(MU_P, S_P, axis=0)).max()         # 80 % of the peak speed
GV_P, CV_P = _speed_rows(2, VMAX)
G_P, C_P = np.array([[-1.0, 0.0], [0.0, 1.0]]), np.array([-0.7, -0.9])
MODEL_P = LcNsKmp(S_P, MU_P, SIG_P, lam=1.0, beta=2.0, G=G_P, c=C_P, G_v=GV_P, c_v=CV_P,
                  solver="active-set")


@settings(max_examples=50, derandomize=True, deadline=None)
@given(seed=st.integers(0, 2 ** 31 - 1), scale=st.floats(0.1, 20.0))
def test_random_xi_never_breaks_the_speed_limit(seed, scale):
    """50 draws x 40 xi = 2000 random null-space targets, each at a random input."""
    rng = np.random.default_rng(seed)
    for _ in range(40):
        xi = MU_P[rng.integers(N_P)] + scale * rng.normal(size=(1, 2))
        eta, eta_dot = MODEL_P.predict_with_derivative(S_P, xi=xi,
                                                       s_xi=[rng.uniform(0.0, 4.0)])
        assert (eta_dot @ GV_P.T - CV_P).min() >= -1e-6
        assert (eta @ G_P.T - C_P).min() >= -1e-6


# ---- errors ---------------------------------------------------------------------------------
def test_derivative_constraint_errors_name_the_field():
    s, mu, sigma = _problem(0, N=8)
    Gv, cv = _speed_rows(2, 1.0)
    with pytest.raises(ShapeError, match=r"^c_v: G_v and c_v must be given together"):
        LcNsKmp(s, mu, sigma, G_v=Gv)
    with pytest.raises(ShapeError, match=r"^G_v: expected shape \(8, \?, 2\), got \(8, 4, 3\)"):
        LcNsKmp(s, mu, sigma, G_v=np.ones((8, 4, 3)), c_v=np.ones((8, 4)))
    with pytest.raises(ShapeError, match=r"^c_v: expected shape \(8, 4\)"):
        LcNsKmp(s, mu, sigma, G_v=Gv, c_v=np.ones((8, 3)))
    with pytest.raises(ShapeError, match=r"^working_set: derivative rows G_v couple all points"):
        LcNsKmp(s, mu, sigma, G_v=Gv, c_v=cv, working_set=True)
    bad = Gv.copy()
    bad[0, 1] = np.nan  # the same rows at every point (broadcast)
    with pytest.raises(NonFiniteError, match=r"^G_v: "):
        LcNsKmp(s, mu, sigma, G_v=bad, c_v=cv)
    with pytest.raises(ShapeError, match=r"^G_v: derivative constraints need a scalar input"):
        LcNsKmp(np.column_stack([s, s ** 2]), mu, sigma, G_v=Gv, c_v=cv)
    with pytest.raises(ShapeError, match=r"^G_v: derivative constraints need a scalar input"):
        RecedingHorizonStepper(np.column_stack([s, s ** 2]), mu, sigma, horizon=3, G_v=Gv,
                               c_v=cv)
    with pytest.raises(ShapeError, match=r"^G_v: with_velocity=True already outputs"):
        LcNsKmp(s, np.hstack([mu, mu]), np.tile(0.01 * np.eye(4), (8, 1, 1)),
                with_velocity=True, G_v=np.ones((1, 4)), c_v=[0.0])
    with pytest.raises(InfeasibleConstraintsError, match=r"^G_v: constraints are infeasible "
                                                         r"at reference point\(s\) n=0"):
        LcNsKmp(s, mu, sigma, G_v=[[1.0, 0.0], [-1.0, 0.0]], c_v=[1.0, 0.0])   # 1 <= v <= 0
    with pytest.raises(ShapeError, match=r"^s_query: d eta/ds needs a scalar input"):
        LcNsKmp(np.column_stack([s, s ** 2]), mu, sigma).predict_with_derivative(
            np.zeros((1, 2)))


# ---- the receding-horizon stepper with derivative rows --------------------------------------
STEPPER_P = RecedingHorizonStepper(S_P, MU_P, SIG_P, horizon=12, lam=1.0, beta=2.0, G=G_P,
                                   c=C_P, G_v=GV_P, c_v=CV_P)


@pytest.mark.parametrize("solver", ["active-set", "osqp"])
def test_stepper_with_derivative_rows_equals_the_one_shot_window_fit(solver):
    st_ = STEPPER_P.with_solver(solver)
    rng = np.random.default_rng(3)
    prev, active = None, 0
    for n in range(0, N_P, 3):
        xi = MU_P[n] + 5.0 * rng.normal(size=2)
        res = st_.step(n, xi, warm_start=prev)
        prev = res
        assert res.solved and res.command_dot is not None
        w = slice(n, min(n + 12, N_P))
        one = LcNsKmp(S_P[w], MU_P[w], SIG_P[w], lam=1.0, beta=2.0, G=G_P, c=C_P, G_v=GV_P,
                      c_v=CV_P, solver="active-set")
        eta, eta_dot = one.predict_with_derivative(S_P[w][:1], xi=xi[None], s_xi=S_P[w][:1])
        np.testing.assert_allclose(res.command, eta[0], atol=1e-7)
        np.testing.assert_allclose(res.command_dot, eta_dot[0], atol=1e-7)
        active += res.n_active > 0
    assert active >= 3, "the test needs active rows"


@settings(max_examples=10, derandomize=True, deadline=None)
@given(seed=st.integers(0, 2 ** 31 - 1), scale=st.floats(0.1, 20.0))
def test_stepper_commands_never_break_the_speed_limit(seed, scale):
    rng = np.random.default_rng(seed)
    prev = None
    for n in range(N_P):
        res = STEPPER_P.step(n, MU_P[n] + scale * rng.normal(size=2), warm_start=prev)
        prev = res
        assert res.solved
        assert (GV_P @ res.command_dot - CV_P).min() >= -1e-6
        assert (G_P @ res.command - C_P).min() >= -1e-6


def test_an_ill_conditioned_fit_goes_to_the_robust_map_before_the_fallback_solvers(monkeypatch):
    """When the chosen solver fails on the fast form, the other solvers of the chain fail
    the same way (rounding in K + gamma Sigma, not the solver), so they run on the robust
    map only: the fast form gets the chosen solver alone."""
    from kgrl_drake.kmp import qp as qp_module
    s, mu, sigma = _problem(5)
    kernel = BumpKernel(np.linspace(-0.5, 3.5, 12), 0.45)
    Gv, cv = _speed_rows(mu.shape[1], 0.9)
    model = LcNsKmp(s, mu, sigma, lam=0.8, G=np.array([[-1.0, 0.0]]), c=np.array([-0.8]),
                    G_v=Gv, c_v=cv, kernel=kernel, solver="active-set")
    tried = []
    real = qp_module.NonNegativeQp._attempt

    def fail_until_robust(self, name, Q, q, guess, active):
        tried.append((name, model._fit(0.8).H is not None))
        if not tried[-1][1]:   # the fast form: report a failure without a ray
            return qp_module.QpSolution(np.zeros(len(q)), False, f"{name}: not converged", -1.0)
        return real(self, name, Q, q, guess, active)

    monkeypatch.setattr(qp_module.NonNegativeQp, "_attempt", fail_until_robust)
    eta, _ = model.predict_with_derivative(s)
    assert tried[0] == ("active-set", False) and all(robust for _, robust in tried[1:]), tried
    assert "explicit PSD" in model.last_status_
    G = np.array([[-1.0, 0.0]])
    assert float((eta @ G.T).min()) >= -0.8 - 1e-6


def test_a_failed_solve_on_an_already_robust_fit_says_no_solution_was_found(monkeypatch):
    """The fit was made robust by an earlier prediction; when the solve fails there is no
    attempt left, and the error says so (it said "solved ... violates by -inf")."""
    from kgrl_drake.kmp import QpSolveError
    from kgrl_drake.kmp import qp as qp_module
    s, mu, sigma = _problem(5)
    kernel = BumpKernel(np.linspace(-0.5, 3.5, 12), 0.45)
    Gv, cv = _speed_rows(mu.shape[1], 0.9)
    model = LcNsKmp(s, mu, sigma, lam=0.8, G=np.array([[-1.0, 0.0]]), c=np.array([-0.8]),
                    G_v=Gv, c_v=cv, kernel=kernel)
    model._fit(0.8).make_robust(sigma, model._K, "difference")
    monkeypatch.setattr(qp_module.NonNegativeQp, "_attempt",
                        lambda self, name, Q, q, guess, active: qp_module.QpSolution(
                            np.zeros(len(q)), False, f"{name}: not converged", -1.0))
    with pytest.raises(QpSolveError, match="found no verified solution") as err:
        model.predict_with_derivative(s)
    assert "-inf" not in str(err.value) and "violates the constraints" not in str(err.value)
