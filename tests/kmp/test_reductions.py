"""Reductions of LC-NS-KMP (Eq. 15) to KMP, LC-KMP and NS-KMP, against closed forms."""
import numpy as np

from kgrl_drake.kmp import LcNsKmp, lcns_kmp_predict


def _ref(N=30, O=2, seed=0):
    rng = np.random.default_rng(seed)
    s = np.linspace(0, 4, N)
    mu = np.column_stack([np.cos(s), 0.5 * s])[:, :O]
    sigma = np.stack([np.diag(rng.uniform(0.01, 0.1, O)) for _ in range(N)])
    return s, mu, sigma


def _kern(a, b, l, O):
    return np.kron(np.exp(-l * np.subtract.outer(a, b) ** 2), np.eye(O))


def _closed_form(s, mu, sigma, sq, l, lam, beta=0.0, xi=None, s_xi=None):
    """k* A mu + (beta/gamma)(k^* - k* A K^) K_^-1 xi with explicit inverses (no QP)."""
    O = mu.shape[1]
    Sig = np.zeros((len(s) * O,) * 2)
    for n in range(len(s)):
        Sig[n * O:(n + 1) * O, n * O:(n + 1) * O] = sigma[n]
    gamma = lam + (beta if xi is not None else 0.0)
    A = np.linalg.inv(_kern(s, s, l, O) + gamma * Sig)
    ks = _kern(sq, s, l, O)
    out = ks @ A @ mu.reshape(-1)
    if xi is not None:
        Kl = _kern(s_xi, s_xi, l, O)
        out += (beta / gamma) * (_kern(sq, s_xi, l, O) - ks @ A @ _kern(s, s_xi, l, O)) \
            @ np.linalg.solve(Kl, xi.reshape(-1))
    return out.reshape(len(sq), O)


G1 = np.array([[0.0, -1.0]])     # eta_1 <= 1.2 (cuts the ramp 0.5 s at s > 2.4)
C1 = np.array([-1.2])


def test_vanilla_kmp_closed_form():
    s, mu, sigma = _ref()
    sq = np.linspace(-0.5, 4.5, 41)
    np.testing.assert_allclose(lcns_kmp_predict(s, mu, sigma, sq, l=2.0, lam=0.8),
                               _closed_form(s, mu, sigma, sq, 2.0, 0.8), atol=1e-10)


def test_ns_kmp_closed_form_without_constraints():
    s, mu, sigma = _ref(O=2)
    sq = np.linspace(0, 4, 33)
    xi = np.array([[1.0, 2.0], [-0.5, 0.0]])
    s_xi = np.array([1.0, 3.0])
    got = lcns_kmp_predict(s, mu, sigma, sq, l=1.5, lam=0.5, beta=2.0, xi=xi, s_xi=s_xi)
    want = _closed_form(s, mu, sigma, sq, 1.5, 0.5, 2.0, xi, s_xi)
    np.testing.assert_allclose(got, want, atol=1e-10)
    assert np.abs(got - _closed_form(s, mu, sigma, sq, 1.5, 0.5)).max() > 1e-2


def test_beta_zero_gives_lc_kmp_for_any_xi():
    s, mu, sigma = _ref()
    lc = lcns_kmp_predict(s, mu, sigma, s, G=np.broadcast_to(G1, (30, 1, 2)), c=np.full((30, 1), -1.2))
    for xi in ([[5.0, -3.0]], [[-2.0, 9.0]]):
        got = lcns_kmp_predict(s, mu, sigma, s, beta=0.0, G=G1, c=C1, xi=np.array(xi), s_xi=[2.0])
        np.testing.assert_allclose(got, lc, atol=1e-8)
    assert lc[:, 1].max() <= 1.2 + 1e-8 and mu[:, 1].max() > 1.9


def test_xi_zero_gives_lc_kmp_with_gamma():
    """xi = 0 keeps the beta term 1/2 beta |w|^2: LC-KMP with lambda -> lambda + beta."""
    s, mu, sigma = _ref()
    got = lcns_kmp_predict(s, mu, sigma, s, lam=0.4, beta=1.1, G=G1, c=C1,
                           xi=np.zeros((1, 2)), s_xi=[1.0])
    want = lcns_kmp_predict(s, mu, sigma, s, lam=1.5, G=G1, c=C1)
    np.testing.assert_allclose(got, want, atol=1e-8)


def test_inactive_constraints_change_nothing():
    s, mu, sigma = _ref()
    free = lcns_kmp_predict(s, mu, sigma, s)
    loose = lcns_kmp_predict(s, mu, sigma, s, G=G1, c=np.array([-100.0]))
    np.testing.assert_allclose(loose, free, atol=1e-12)


def test_class_reuses_fit_and_matches_function():
    s, mu, sigma = _ref()
    m = LcNsKmp(s, mu, sigma, beta=1.0, G=G1, c=C1)
    for xi in (np.array([[0.0, 3.0]]), np.array([[1.0, -1.0]])):
        np.testing.assert_allclose(m.predict(s, xi=xi, s_xi=[2.5]),
                                   lcns_kmp_predict(s, mu, sigma, s, beta=1.0, G=G1, c=C1,
                                                    xi=xi, s_xi=[2.5]), atol=1e-9)
    assert m.alpha_.shape == (30,)


def test_predict_cov_is_kmp_covariance():
    s, mu, sigma = _ref(O=2)
    m = LcNsKmp(s, mu, sigma, lam=0.3)
    sq = np.array([0.3, 1.7, 6.0])
    cov = m.predict_cov(sq)
    Sig = np.zeros((60, 60))
    for n in range(30):
        Sig[2 * n:2 * n + 2, 2 * n:2 * n + 2] = sigma[n]
    K = _kern(s, s, 2.0, 2)
    for i, x in enumerate(sq):
        ks = _kern([x], s, 2.0, 2)
        want = (30 / 0.3) * (np.eye(2) - ks @ np.linalg.solve(K + 0.3 * Sig, ks.T))
        np.testing.assert_allclose(cov[i], want, atol=1e-9)
    # far from the data the covariance returns to the prior N/lam * k(s*, s*)
    np.testing.assert_allclose(cov[2], (30 / 0.3) * np.eye(2), rtol=1e-6)
    assert np.all(np.linalg.eigvalsh(cov) > 0)


def test_working_set_equals_the_full_dual_qp():
    """Constraint generation (default for N F > 100) vs the full QP (Clarabel), N F = 240."""
    N = 120
    s = np.linspace(0, 6, N)
    mu = np.column_stack([np.sin(s), np.cos(2 * s)])
    sigma = (0.01 + 0.05 * np.sin(s) ** 2)[:, None, None] * np.eye(2)[None]
    G = np.array([[-1.0, 0.0], [0.0, 1.0]])
    c = np.array([-0.7, -0.6])
    xi = np.array([[2.0, -2.0]])
    ws = LcNsKmp(s, mu, sigma, beta=1.0, G=G, c=c)
    full = LcNsKmp(s, mu, sigma, beta=1.0, G=G, c=c, solver="clarabel", working_set=False)
    assert ws.working_set and not full.working_set
    got = ws.predict(s, xi=xi, s_xi=[2.0])
    np.testing.assert_allclose(got, full.predict(s, xi=xi, s_xi=[2.0]), atol=1e-7)
    assert np.count_nonzero(ws.alpha_) > 5
    assert got[:, 0].max() <= 0.7 + 1e-7 and got[:, 1].min() >= -0.6 - 1e-7
    Q, q0 = full.dual_qp()
    assert Q.shape == (240, 240) and np.linalg.eigvalsh(Q).min() > -1e-10
