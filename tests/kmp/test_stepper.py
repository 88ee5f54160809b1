"""RecedingHorizonStepper (Algorithm 1 steps 8-12) against the functional Eq. (15)/(16)."""
import numpy as np
import pytest

from kgrl_drake.kmp import RecedingHorizonStepper, lcns_kmp_predict
from kgrl_drake.kmp import qp as qp_module


def _ref(N=40, O=2):
    s = np.linspace(0, 4, N)
    mu = np.column_stack([np.sin(s), 0.5 * s, np.cos(s)])[:, :O]
    var = 0.005 + 0.1 * np.exp(-4 * (s - 2.0) ** 2)
    return s, mu, var[:, None, None] * np.eye(O)[None]


def _box(N, O, lo, hi):
    g = np.vstack([np.eye(O), -np.eye(O)])
    c = np.concatenate([np.full(O, lo), np.full(O, -hi)])
    # per-point constraints: the upper bound of output 0 tightens along the trajectory
    G = np.broadcast_to(g, (N, 2 * O, O)).copy()
    C = np.broadcast_to(c, (N, 2 * O)).copy()
    C[:, O] = -np.linspace(hi, 0.6 * hi, N)
    return G, C


@pytest.mark.parametrize("with_velocity", [False, True])
def test_command_equals_functional_prediction_on_the_window(with_velocity):
    N, O, h = 40, 2, 8
    s, mu, sigma = _ref(N, O)
    if with_velocity:
        from kgrl_drake.kmp import LcNsKmp
        mu = np.hstack([mu, np.gradient(mu, s, axis=0)])
        sigma = np.stack([np.kron(np.diag([1.0, 4.0]), sg) for sg in sigma])
    D = mu.shape[1]
    G, c = _box(N, D, -0.9, 0.9)
    st = RecedingHorizonStepper(s, mu, sigma, horizon=h, lam=0.5, beta=1.5, G=G, c=c,
                                with_velocity=with_velocity)
    assert st.n_steps == N and st.output_size == D and st.xi_size == D
    rng = np.random.default_rng(0)
    n_active = 0
    for n in list(range(0, N, 3)) + [N - 2, N - 1]:        # includes shrunken windows
        xi = mu[n] + rng.normal(0, 1.0, D)
        res = st.step(n, xi)
        e = min(n + h, N)
        if with_velocity:
            want = LcNsKmp(s[n:e], mu[n:e], sigma[n:e], lam=0.5, beta=1.5, G=G[n:e],
                           c=c[n:e], with_velocity=True).predict([s[n]], xi[None], [s[n]])
        else:
            want = lcns_kmp_predict(s[n:e], mu[n:e], sigma[n:e], [s[n]], lam=0.5, beta=1.5,
                                    G=G[n:e], c=c[n:e], xi=xi[None], s_xi=[s[n]])
        assert res.solved
        np.testing.assert_allclose(res.command, want[0], atol=1e-8)
        assert res.alpha.shape == ((e - n) * 2 * D,)
        n_active += res.n_active > 0
        assert np.all(G[n] @ res.command >= c[n] - 1e-6)
    assert n_active >= 3, "the test needs active constraints"


def test_osqp_and_clarabel_agree_and_step_is_pure_in_n():
    N, O = 24, 2
    s, mu, sigma = _ref(N, O)
    G, c = _box(N, O, -0.8, 0.8)
    a = RecedingHorizonStepper(s, mu, sigma, horizon=10, G=G, c=c, solver="osqp")
    b = RecedingHorizonStepper(s, mu, sigma, horizon=10, G=G, c=c, solver="clarabel")
    rng = np.random.default_rng(1)
    xis = mu + rng.normal(0, 1.5, mu.shape)
    first = [a.step(n, xis[n]).command for n in range(N)]
    active = 0
    for n in reversed(range(N)):                            # other order: same answers
        ra, rb = a.step(n, xis[n]), b.step(n, xis[n])
        np.testing.assert_allclose(ra.command, first[n], atol=1e-12)
        np.testing.assert_allclose(ra.command, rb.command, atol=1e-7)
        active += ra.n_active > 0
    assert active >= 5


def test_uniform_grid_shares_kernel_matrices():
    s, mu, sigma = _ref(30, 2)
    st = RecedingHorizonStepper(s, mu, sigma, horizon=6)
    assert set(st._shared) == {1, 2, 3, 4, 5, 6}
    irregular = np.cumsum(np.r_[0.0, np.linspace(0.05, 0.2, 29)])
    st2 = RecedingHorizonStepper(irregular, mu, sigma, horizon=6)
    assert not st2._shared
    xi = mu[4] + 0.3
    np.testing.assert_allclose(
        st2.step(4, xi).command,
        lcns_kmp_predict(irregular[4:10], mu[4:10], sigma[4:10], [irregular[4]], beta=1.0,
                         xi=xi[None], s_xi=[irregular[4]])[0], atol=1e-10)


def test_failed_solve_returns_checked_unmodulated_prediction(monkeypatch):
    N, O = 30, 2
    s, mu, sigma = _ref(N, O)
    G, c = _box(N, O, -0.5, 0.5)
    st = RecedingHorizonStepper(s, mu, sigma, horizon=6, G=G, c=c)
    xi = mu[12] + np.array([3.0, -3.0])
    ok = st.step(12, xi)
    assert ok.solved and ok.n_active > 0
    lc = lcns_kmp_predict(s[12:18], mu[12:18], sigma[12:18], [s[12]], G=G[12:18],
                          c=c[12:18])[0]                     # LC-KMP, no null space

    def broken(self, Q, q, initial_guess=None, active=None):
        return qp_module.QpSolution(np.full(len(q), -1.0), False, "forced failure", -1.0)

    monkeypatch.setattr(qp_module.NonNegativeQp, "solve", broken)
    res = st.step(12, xi)
    assert not res.solved
    np.testing.assert_allclose(res.command, lc, atol=1e-8)      # xi ignored
    assert np.all(G[12] @ res.command >= c[12] - 1e-7)
    assert np.count_nonzero(G[12] @ lc - c[12] < 1e-7) >= 1, "fallback should be constrained"


def test_warm_start_gives_the_same_answer():
    N, O = 24, 2
    s, mu, sigma = _ref(N, O)
    G, c = _box(N, O, -0.7, 0.7)
    st = RecedingHorizonStepper(s, mu, sigma, horizon=10, G=G, c=c)
    rng = np.random.default_rng(4)
    prev = None
    for n in range(N):
        xi = mu[n] + rng.normal(0, 1.0, O)
        cold = st.step(n, xi)
        warm = st.step(n, xi, warm_start=prev)
        np.testing.assert_allclose(warm.command, cold.command, atol=1e-7)
        prev = warm.alpha


def test_active_set_solver_matches_osqp():
    N, O = 24, 3
    s, mu, sigma = _ref(N, O)
    G, c = _box(N, O, -0.8, 0.8)
    a = RecedingHorizonStepper(s, mu, sigma, horizon=10, G=G, c=c, solver="osqp")
    b = RecedingHorizonStepper(s, mu, sigma, horizon=10, G=G, c=c, solver="active-set")
    rng = np.random.default_rng(2)
    prev = None
    for n in range(N):
        xi = mu[n] + rng.normal(0, 1.5, O)
        rb = b.step(n, xi, warm_start=prev)
        np.testing.assert_allclose(rb.command, a.step(n, xi).command, atol=1e-7)
        prev = rb.alpha
