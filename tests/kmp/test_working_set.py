"""Constraint generation on the dual QP (Eq. 16): which rows enter the working set, and
which solver answers its small QPs. The answer must equal the full QP's either way."""
import numpy as np

from kgrl_drake.kmp import LcNsKmp
from kgrl_drake.kmp.active_set import solve_nnqp
from kgrl_drake.kmp.qp import NonNegativeQp, solve_working_set


def _smooth_qp(N=80, F=2):
    """Q = k kron I_F for a smooth kernel k over N points (plus a small ridge), q with two
    violated bumps per constraint f: the structure of a constrained KMP along s."""
    s = np.linspace(0.0, 1.0, N)
    k = np.exp(-30.0 * np.subtract.outer(s, s) ** 2)
    Q = np.kron(k, np.eye(F)) + 1e-3 * np.eye(N * F)
    bump = lambda c, w: np.exp(-(s - c) ** 2 / w)                       # noqa: E731
    q = np.column_stack([0.3 - bump(0.25, 0.01) - 0.8 * bump(0.7, 0.02),
                         0.2 - 0.9 * bump(0.45, 0.015)]).reshape(-1)
    return Q, q


def _run(Q, q, sequences):
    grams = []

    def gram(W):
        grams.append(W.copy())
        return Q[np.ix_(W, W)]

    sol = solve_working_set(q, gram, lambda W, a: q + Q[:, W] @ a,
                            lambda Qw, qw, a0: NonNegativeQp(len(qw), "active-set").solve(
                                Qw, qw, a0, a0 > 0),
                            batch=200, sequences=sequences)
    return sol, grams


def test_rows_enter_at_the_local_minima_of_the_residual_along_each_sequence():
    Q, q = _smooth_qp()
    F = 2
    sol, grams = _run(Q, q, sequences=F)
    R = q.reshape(-1, F)
    minima = [n * F + f for f in range(F) for n in range(len(R))
              if R[n, f] < 0 and (n == 0 or R[n, f] <= R[n - 1, f])
              and (n == len(R) - 1 or R[n, f] <= R[n + 1, f])]
    assert sorted(grams[0].tolist()) == sorted(minima) and len(minima) == 3
    want, _ = solve_nnqp(Q, q, tol=1e-12)
    assert sol.success
    np.testing.assert_allclose(sol.alpha, want, atol=1e-9)
    # Without the sequences the first round takes every violated row (all < batch).
    sol0, grams0 = _run(Q, q, sequences=0)
    np.testing.assert_allclose(sol0.alpha, want, atol=1e-9)
    assert len(grams0[0]) == int((q < 0).sum()) > 10 * len(grams[0])
    assert len(grams[-1]) < len(grams0[-1])


def test_working_set_solves_its_small_qps_exactly_with_the_active_set_solver():
    """N F = 400 rows, half the points cut: the default path with solver="osqp" answers
    through the warm-started active-set solver and equals the full dense QP."""
    N = 200
    s = np.linspace(0.0, 10.0, N)
    t = s / 10.0
    mu = np.column_stack([np.sin(2 * np.pi * t) + 0.3 * t, np.cos(3 * np.pi * t)])
    sigma = (1e-3 * (1 + 5 * np.exp(-(t - 0.4) ** 2 / 0.02)))[:, None, None] * np.eye(2)
    G = np.array([[-1.0, 0.0], [0.0, 1.0]])
    c = np.array([-np.quantile(mu[:, 0], 0.5), np.quantile(mu[:, 1], 0.5)])
    kw = dict(l=2.0, lam=1.0, beta=1.0, G=G, c=c)
    ws = LcNsKmp(s, mu, sigma, solver="osqp", **kw)
    full = LcNsKmp(s, mu, sigma, solver="clarabel", working_set=False, **kw)
    xi, s_xi = np.array([[0.3, -0.3]]), [3.2]
    got = ws.predict(s, xi=xi, s_xi=s_xi)
    assert ws.working_set and ws.last_status_.startswith("active-set"), ws.last_status_
    np.testing.assert_allclose(got, full.predict(s, xi=xi, s_xi=s_xi), atol=1e-8)
    assert np.count_nonzero(ws.alpha_) >= 10
    assert (got @ G.T - c).min() >= -1e-7


def _family(N=200, span=10.0, frac=0.5):
    s = np.linspace(0.0, span, N)
    t = s / span
    mu = np.column_stack([np.sin(2 * np.pi * t) + 0.3 * t, np.cos(3 * np.pi * t)])
    sigma = (1e-3 * (1 + 5 * np.exp(-(t - 0.4) ** 2 / 0.02)))[:, None, None] * np.eye(2)
    G = np.array([[-1.0, 0.0], [0.0, 1.0]])
    c = np.array([-np.quantile(mu[:, 0], 1 - frac), np.quantile(mu[:, 1], frac)])
    return s, mu, sigma, G, c


def test_pivoted_cholesky_meets_its_tolerance_or_says_none():
    from kgrl_drake.kmp._linalg import pivoted_cholesky

    s = np.linspace(0.0, 10.0, 300)
    k = np.exp(-2.0 * np.subtract.outer(s, s) ** 2)
    V = pivoted_cholesky(k, 1e-14, 100)
    assert V is not None and 20 < V.shape[1] < 100
    E = k - V @ V.T
    assert np.abs(E).max() <= 1e-13 and E.diagonal().min() >= -1e-13
    assert pivoted_cholesky(k, 1e-14, 10) is None          # needs more than 10 columns


def test_low_rank_guess_finds_the_support_and_the_exact_path_needs_one_round(monkeypatch):
    import kgrl_drake.kmp.lcns as lcns

    s, mu, sigma, G, c = _family()
    xi, s_xi = np.array([[0.3, -0.3]]), [3.2]
    kw = dict(l=2.0, lam=1.0, beta=1.0, G=G, c=c)
    rounds = []
    real = lcns.solve_working_set

    def counting(q, gram, residual, subsolve, *a, **k):
        calls = []
        rounds.append(calls)
        return real(q, gram, residual, lambda *b: calls.append(1) or subsolve(*b), *a, **k)

    monkeypatch.setattr(lcns, "solve_working_set", counting)
    model = LcNsKmp(s, mu, sigma, **kw)
    got = model.predict(s, xi=xi, s_xi=s_xi)
    support = np.flatnonzero(model.alpha_)
    assert len(rounds) == 2 and len(rounds[0]) > 3     # the guess, then the exact path
    assert len(rounds[1]) == 1, rounds                  # one restricted QP: the guess was right
    full = LcNsKmp(s, mu, sigma, solver="clarabel", working_set=False, **kw)
    np.testing.assert_allclose(got, full.predict(s, xi=xi, s_xi=s_xi), atol=1e-8)
    assert len(support) >= 10


def test_no_low_rank_guess_without_an_invertible_sigma_or_with_velocities():
    s, mu, sigma, G, c = _family()
    sing = sigma.copy()
    sing[7] = np.diag([1e-3, 0.0])                      # one singular covariance
    kw = dict(l=2.0, lam=1.0, beta=1.0, G=G, c=c)
    model = LcNsKmp(s, mu, sing, **kw)
    assert model._guess_map(2.0) is None
    ok = LcNsKmp(s, mu, sigma, **kw)
    assert ok._guess_map(2.0) is not None
    # [0, 10] needs a rank of about 60: above N / 3 for N = 120, no guess there.
    short = _family(N=120)
    assert LcNsKmp(*short[:3], **dict(kw, G=short[3], c=short[4]))._guess_map(2.0) is None
    vel = LcNsKmp(s, np.column_stack([mu, 0 * mu]), np.tile(1e-3 * np.eye(4), (200, 1, 1)),
                  with_velocity=True, l=2.0, lam=1.0, beta=1.0,
                  G=np.hstack([G, 0 * G]), c=c)
    assert vel._guess_map(2.0) is None
    # The singular covariance still gets the exact answer (no guess, the plain working set).
    full = LcNsKmp(s, mu, sing, solver="clarabel", working_set=False, **kw)
    np.testing.assert_allclose(model.predict(s), full.predict(s), atol=1e-8)


def test_vector_inputs_take_every_violated_row_and_no_guess(monkeypatch):
    """With s (N, 2) the rows n, n + 1 are not neighbours: no local-minimum rule, no
    low-rank guess; the answer still equals the full dense QP."""
    import kgrl_drake.kmp.lcns as lcns

    rng = np.random.default_rng(1)
    g = np.stack(np.meshgrid(np.linspace(0, 3, 12), np.linspace(0, 3, 12)), -1).reshape(-1, 2)
    s = g + 0.01 * rng.standard_normal(g.shape)
    mu = np.column_stack([np.sin(s[:, 0]), np.cos(s[:, 1])])
    sigma = np.tile(1e-3 * np.eye(2), (len(s), 1, 1))
    G = np.array([[-1.0, 0.0], [0.0, 1.0]])
    c = np.array([-np.quantile(mu[:, 0], 0.6), np.quantile(mu[:, 1], 0.4)])
    seen = []
    real = lcns.solve_working_set
    monkeypatch.setattr(lcns, "solve_working_set",
                        lambda *a, **k: seen.append(k.get("sequences")) or real(*a, **k))
    model = LcNsKmp(s, mu, sigma, l=2.0, lam=1.0, beta=1.0, G=G, c=c)
    got = model.predict(s)
    assert model.working_set and seen == [0]            # one call: the exact path, no guess
    full = LcNsKmp(s, mu, sigma, l=2.0, lam=1.0, beta=1.0, G=G, c=c, solver="clarabel",
                   working_set=False)
    np.testing.assert_allclose(got, full.predict(s), atol=1e-8)
    assert np.count_nonzero(model.alpha_) >= 5


def test_rows_violated_below_the_acceptance_tolerance_still_enter():
    """A well-conditioned problem whose optimum the old absolute entry threshold (1e-8)
    missed by 3e-6, leaving rows violated by 3e-9: the working set now gives the dense
    QP's answer, and on outputs of order 1e-8 it enforces the constraint at all."""
    N, l = 120, 10.0
    s = np.linspace(0, 1, N)
    rng = np.random.default_rng(7)
    mu = np.column_stack([np.sin(5 * s + 1), 0.6 * np.cos(3 * s)])
    R = np.linalg.qr(rng.normal(size=(2, 2)))[0]
    sigma = np.tile(R @ np.diag([0.031, 0.28]) @ R.T, (N, 1, 1))
    G = rng.normal(size=(3, 2))
    G /= np.linalg.norm(G, axis=1, keepdims=True)
    c = np.quantile(mu @ G.T, 0.5, axis=0)
    xi, s_xi = mu[[N // 3]] + [[0.4, -0.3]], s[[N // 3]]
    answers = []
    for working_set in (True, False):
        model = LcNsKmp(s, mu, sigma, l=l, lam=0.9, beta=0.2, G=G, c=c, working_set=working_set)
        answers.append(model.predict(s, xi=xi, s_xi=s_xi))
        assert (answers[-1] @ G.T - c).min() >= -1e-12
    assert np.abs(answers[0] - answers[1]).max() <= 1e-9

    tiny = 1e-8 * np.sin(6 * s)[:, None]       # eta <= 0 on outputs of size 1e-8
    model = LcNsKmp(s, tiny, np.full((N, 1, 1), 1e-2), l=20.0, G=[[-1.0]], c=[0.0],
                    working_set=True)
    assert model.predict(s).max() <= 0.01 * 1e-8
