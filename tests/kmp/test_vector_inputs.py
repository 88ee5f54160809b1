"""Vector inputs s (N, I): kernel, LC-NS-KMP against the finite-basis oracle, the I = 1
reduction (bit for bit the 1-D path), GMR on a vector input, demonstration files with
several input columns, the state-driven stepper, and errors that name the field."""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from kgrl_drake.kmp import (GMM, Demonstrations, LcNsKmp, RecedingHorizonStepper,
                            KmpInputError, ReferenceTrajectory, RepeatedInputError, ShapeError,
                            SquaredExponential, XiSizeError, fit_gmm, gmr, lcns_kmp_predict)
from _kmp_oracle import BumpKernel, primal_predict


def _plane_problem(seed, N=30, I=2, O=2):
    """A state-driven reference: N distinct inputs in [0, 2]^I, smooth means, full
    covariances that grow away from the origin."""
    rng = np.random.default_rng(seed)
    s = rng.uniform(0.0, 2.0, size=(N, I))
    mu = np.column_stack([np.sin(1.5 * s[:, 0]) + 0.2 * s[:, -1],
                          np.cos(s[:, -1]) - 0.3 * s[:, 0]][:O])
    sigma = np.empty((N, O, O))
    for n in range(N):
        R = rng.normal(size=(O, O))
        sigma[n] = 0.01 * (R @ R.T) / O + (0.005 + 0.05 * s[n].sum()) * np.eye(O)
    return s, mu, sigma


def _rows(N, O, lo, hi):
    """lo <= eta_0 <= hi and a slanted row eta_0 + 0.5 eta_1 >= -hi at every point."""
    g = np.zeros((3, O))
    g[0, 0], g[1, 0] = 1.0, -1.0
    g[2, 0], g[2, 1] = 1.0, 0.5
    return np.broadcast_to(g, (N, 3, O)).copy(), np.broadcast_to([lo, -hi, -hi], (N, 3)).copy()


# ---- kernel ----------------------------------------------------------------------------
def test_vector_kernel_is_exp_of_weighted_squared_distance():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(4, 3)), rng.normal(size=(5, 3))
    l = np.array([0.5, 2.0, 3.0])
    want = np.exp(-(((a[:, None] - b[None]) ** 2) * l).sum(axis=2))
    np.testing.assert_allclose(SquaredExponential(l)(a, b), want, rtol=1e-14)
    want1 = np.exp(-2.0 * ((a[:, None] - b[None]) ** 2).sum(axis=2))
    np.testing.assert_allclose(SquaredExponential(2.0)(a, b), want1, rtol=1e-14)


def test_kernel_with_one_input_column_is_the_scalar_kernel_bit_for_bit():
    a, b = np.linspace(0, 3, 7), np.linspace(-1, 2, 5)
    k = SquaredExponential(1.7)
    assert np.array_equal(k(a[:, None], b[:, None]), k(a, b))


# ---- LC-NS-KMP ---------------------------------------------------------------------------
@pytest.mark.parametrize("solver,working_set", [("osqp", False), ("clarabel", False),
                                               ("active-set", True)])
@pytest.mark.parametrize("seed", [0, 1])
def test_vector_input_kernelised_equals_primal_oracle(seed, solver, working_set):
    s, mu, sigma = _plane_problem(seed)
    N, O = mu.shape
    centres = np.stack(np.meshgrid(np.linspace(-0.3, 2.3, 5), np.linspace(-0.3, 2.3, 5)),
                       axis=-1).reshape(-1, 2)
    kernel = BumpKernel(centres, 0.55)
    G, c = _rows(N, O, -0.3, 0.7)
    xi = np.array([[2.0, -0.5], [-1.5, 1.0]])
    s_xi = np.array([[0.5, 1.5], [1.6, 0.4]])
    sq = np.vstack([s, np.random.default_rng(9).uniform(0, 2, size=(15, 2))])
    model = LcNsKmp(s, mu, sigma, lam=0.6, beta=1.4, G=G, c=c, kernel=kernel, solver=solver,
                    working_set=working_set)
    got = model.predict(sq, xi=xi, s_xi=s_xi)
    assert np.count_nonzero(model.alpha_) >= 2, "the test needs active constraints"
    want = primal_predict(kernel, s, mu, sigma, sq, lam=0.6, beta=1.4, G=G, c=c, xi=xi,
                          s_xi=s_xi)
    np.testing.assert_allclose(got, want, atol=1e-6, rtol=0)
    assert (np.einsum("nfo,no->nf", G, got[:N]) - c).min() >= -1e-7


def test_per_dimension_length_scales_match_a_rescaled_input():
    """exp(-sum l_i d_i^2) on s equals exp(-||d'||^2) on s'_i = sqrt(l_i) s_i."""
    s, mu, sigma = _plane_problem(3)
    l = np.array([0.4, 3.0])
    G, c = _rows(len(s), 2, -0.3, 0.7)
    sq = np.random.default_rng(1).uniform(0, 2, size=(12, 2))
    a = lcns_kmp_predict(s, mu, sigma, sq, l=l, G=G, c=c, beta=1.0, xi=[[1.5, 0.0]],
                         s_xi=sq[:1])
    b = lcns_kmp_predict(s * np.sqrt(l), mu, sigma, sq * np.sqrt(l), l=1.0, G=G, c=c,
                         beta=1.0, xi=[[1.5, 0.0]], s_xi=sq[:1] * np.sqrt(l))
    np.testing.assert_allclose(a, b, atol=1e-9)


def _time_problem(N=40, O=2):
    s = np.linspace(0, 4, N)
    mu = np.column_stack([np.sin(2 * s), 0.4 * s - 0.5])
    sigma = (0.005 + 0.2 * np.exp(-3 * (s - 2) ** 2))[:, None, None] * np.eye(O)[None]
    G = np.vstack([np.eye(O), -np.eye(O)])
    c = np.array([-0.7, -0.6, -0.7, -0.6])
    return s, mu, sigma, G, c


@pytest.mark.parametrize("solver", ["osqp", "active-set"])
def test_one_input_column_equals_the_1d_path_bit_for_bit(solver):
    s, mu, sigma, G, c = _time_problem()
    xi, s_xi = np.array([[2.0, 1.0], [0.5, -3.0]]), np.array([1.0, 3.0])
    sq = np.linspace(-0.3, 4.3, 31)
    kw = dict(G=G, c=c, beta=2.0, solver=solver)
    one = lcns_kmp_predict(s, mu, sigma, sq, xi=xi, s_xi=s_xi, **kw)
    vec = lcns_kmp_predict(s[:, None], mu, sigma, sq[:, None], xi=xi, s_xi=s_xi[:, None], **kw)
    assert np.array_equal(one, vec)
    m1, mv = LcNsKmp(s, mu, sigma, **kw), LcNsKmp(s[:, None], mu, sigma, **kw)
    assert np.array_equal(m1.predict(s, xi=xi, s_xi=s_xi),
                          mv.predict(s[:, None], xi=xi, s_xi=s_xi[:, None]))
    assert np.array_equal(m1.alpha_, mv.alpha_) and np.count_nonzero(m1.alpha_)
    assert np.array_equal(m1.predict_cov(sq), mv.predict_cov(sq[:, None]))
    st1 = RecedingHorizonStepper(s, mu, sigma, horizon=10, beta=2.0, G=G, c=c)
    stv = RecedingHorizonStepper(s[:, None], mu, sigma, horizon=10, beta=2.0, G=G, c=c,
                                 window="order")
    rng = np.random.default_rng(0)
    for n in range(len(s)):
        x = mu[n] + 3 * rng.normal(size=2)
        a, b = st1.step(n, x), stv.step(n, x)
        assert np.array_equal(a.command, b.command) and np.array_equal(a.alpha, b.alpha)


# ---- errors --------------------------------------------------------------------------------
def test_vector_input_errors_name_the_field():
    s, mu, sigma = _plane_problem(0, N=10)
    with pytest.raises(ShapeError, match=r"^s_query: expected shape \(Q, 2\) for the 2-D "
                                         r"inputs of s, got \(10,\)"):
        lcns_kmp_predict(s, mu, sigma, s[:, 0])
    with pytest.raises(ShapeError, match=r"^s_query: expected shape \(Q, 2\).*got \(4, 3\)"):
        lcns_kmp_predict(s, mu, sigma, np.zeros((4, 3)))
    with pytest.raises(ShapeError, match=r"^s_xi: expected shape \(M, 2\).*got \(1,\)"):
        lcns_kmp_predict(s, mu, sigma, s, beta=1.0, xi=[[0.0, 0.0]], s_xi=[0.3])
    with pytest.raises(XiSizeError, match=r"^xi: expected shape \(2, 2\)"):
        lcns_kmp_predict(s, mu, sigma, s, beta=1.0, xi=[[0.0, 0.0]], s_xi=s[:2])
    with pytest.raises(ShapeError, match=r"^l: expected shape \(2,\).*got \(3,\)"):
        lcns_kmp_predict(s, mu, sigma, s, l=[1.0, 2.0, 3.0])
    with pytest.raises(KmpInputError, match=r"^l: must be > 0"):
        lcns_kmp_predict(s, mu, sigma, s, l=[1.0, -2.0])
    with pytest.raises(ShapeError, match=r"^l: per-dimension length parameters need vector"):
        lcns_kmp_predict(np.linspace(0, 1, 10), mu, sigma, [0.5], l=[1.0, 2.0])
    with pytest.raises(ShapeError, match=r"^with_velocity: needs a scalar input s"):
        LcNsKmp(s, np.hstack([mu, mu]), np.tile(0.01 * np.eye(4), (10, 1, 1)),
                with_velocity=True)
    dup = s.copy()
    dup[7] = dup[2]
    with pytest.raises(RepeatedInputError, match=r"^s: reference inputs must be distinct; "
                                                 r"rows \[2, 7\]"):
        LcNsKmp(dup, mu, sigma)
    st = RecedingHorizonStepper(s, mu, sigma, horizon=4)
    with pytest.raises(ShapeError, match=r"^x: expected shape \(1, 2\)"):
        st.step_at([0.1, 0.2, 0.3], mu[0])
    with pytest.raises(ShapeError, match=r"^window: must be 'order' or 'nearest'"):
        RecedingHorizonStepper(s, mu, sigma, horizon=4, window="closest")


# ---- constraints hold for random xi (hypothesis) ---------------------------------------------
S2, MU2, SIG2 = _plane_problem(5, N=40)
G2, C2 = _rows(40, 2, -0.3, 0.7)
MODEL2 = LcNsKmp(S2, MU2, SIG2, lam=1.0, beta=2.0, G=G2, c=C2, l=[1.0, 2.5])
STEPPER2 = RecedingHorizonStepper(S2, MU2, SIG2, horizon=12, beta=2.0, G=G2, c=C2,
                                  l=[1.0, 2.5])


@settings(max_examples=15, derandomize=True, deadline=None)
@given(seed=st.integers(0, 2 ** 31 - 1), scale=st.floats(0.1, 10.0))
def test_vector_input_constraints_hold_for_random_xi(seed, scale):
    rng = np.random.default_rng(seed)
    xi = scale * rng.normal(size=(2, 2))
    s_xi = rng.uniform(0.0, 2.0, size=(2, 2))
    eta = MODEL2.predict(S2, xi=xi, s_xi=s_xi)
    assert (np.einsum("nfo,no->nf", G2, eta) - C2).min() >= -1e-6


@settings(max_examples=10, derandomize=True, deadline=None)
@given(seed=st.integers(0, 2 ** 31 - 1), scale=st.floats(0.1, 10.0))
def test_state_driven_stepper_commands_hold_constraints(seed, scale):
    rng = np.random.default_rng(seed)
    prev = None
    for x in rng.uniform(-0.2, 2.2, size=(12, 2)):
        n = STEPPER2.nearest(x)
        res = STEPPER2.step_at(x, MU2[n] + scale * rng.normal(size=2), warm_start=prev)
        assert res.solved
        assert (G2[n] @ res.command - C2[n]).min() >= -1e-6
        prev = res


# ---- the state-driven stepper ------------------------------------------------------------------
def test_nearest_windows_hold_the_h_nearest_points_and_match_a_one_shot_fit():
    s, mu, sigma = _plane_problem(2, N=30)
    G, c = _rows(30, 2, -0.3, 0.7)
    h = 8
    st_ = RecedingHorizonStepper(s, mu, sigma, horizon=h, beta=1.5, G=G, c=c,
                                 solver="osqp")
    x = np.array([1.1, 0.7])
    n = st_.nearest(x)
    d = np.linalg.norm(s - x, axis=1)
    assert d[n] == d.min()
    idx = st_.window_indices(n)
    assert idx[0] == n and len(idx) == h
    dn = np.linalg.norm(s - s[n], axis=1)
    assert set(idx.tolist()) == set(np.argsort(dn)[:h].tolist())
    xi = mu[n] + np.array([2.0, -1.0])
    res = st_.step_at(x, xi)
    one = lcns_kmp_predict(s[idx], mu[idx], sigma[idx], s[idx][:1], beta=1.5, G=G[idx], c=c[idx],
                           xi=xi[None], s_xi=s[idx][:1])[0]
    np.testing.assert_allclose(res.command, one, atol=1e-7)
    assert res.n_active > 0
    # warm start from the previous result, across different windows: the same command.
    prev = st_.step_at(x + 0.05, xi)
    warm = st_.step_at(x, xi, warm_start=prev)
    np.testing.assert_allclose(warm.command, res.command, atol=1e-9)
    ordered = RecedingHorizonStepper(s, mu, sigma, horizon=h, beta=1.5, G=G, c=c,
                                     window="order")
    assert ordered.window_indices(3).tolist() == list(range(3, 3 + h))


# ---- GMR and demonstrations on vector inputs --------------------------------------------------
def test_gmr_on_a_vector_input_is_gaussian_conditioning():
    rng = np.random.default_rng(0)
    R = rng.normal(size=(4, 4))
    S = R @ R.T + 0.5 * np.eye(4)
    m = rng.normal(size=4)
    gmm = GMM(weights=np.array([1.0]), means=m[None], covariances=S[None], in_dim=2)
    sq = rng.normal(size=(5, 2))
    mu, sigma = gmr(gmm, sq)
    want_mu = m[2:] + (sq - m[:2]) @ np.linalg.solve(S[:2, :2], S[:2, 2:])
    want_sig = S[2:, 2:] - S[2:, :2] @ np.linalg.solve(S[:2, :2], S[:2, 2:])
    np.testing.assert_allclose(mu, want_mu, atol=1e-12)
    np.testing.assert_allclose(sigma, np.broadcast_to(want_sig, (5, 2, 2)), atol=1e-12)
    with pytest.raises(ShapeError, match=r"^s_query: expected shape \(Q, 2\)"):
        gmr(gmm, sq[:, 0])


def _state_demos(M=4, N=50):
    """Outputs that are a function of a 2-D state (plus noise): a velocity field."""
    rng = np.random.default_rng(1)
    t = np.linspace(0, 1, N)
    s = np.stack([np.column_stack([t + 0.05 * rng.normal(), 0.5 * t ** 2 + 0.05 * m])
                  for m in range(M)])
    eta = np.stack([np.column_stack([1.0 - s[m, :, 0], -s[m, :, 1]]) for m in range(M)])
    eta = eta + 0.01 * rng.normal(size=eta.shape)
    return Demonstrations(s, eta, names=("vx", "vy"), input_name=("x", "y"))


def test_reference_from_vector_input_demonstrations():
    demos = _state_demos()
    assert demos.input_dim == 2 and demos.input_names == ("x", "y")
    s_all, eta_all = demos.stacked()
    assert s_all.shape == (200, 2) and eta_all.shape == (200, 2)
    ref = ReferenceTrajectory.from_demonstrations(demos, n_components=3)
    assert ref.s.shape == (50, 2) and ref.input_dim == 2
    # The field is linear in the state, so GMR recovers it closely.
    np.testing.assert_allclose(ref.mu, np.column_stack([1 - ref.s[:, 0], -ref.s[:, 1]]),
                               atol=0.05)
    gmm = fit_gmm(s_all, eta_all, n_components=2)
    assert gmm.in_dim == 2


@pytest.mark.parametrize("suffix", [".npz", ".csv"])
def test_vector_input_demonstrations_round_trip(tmp_path, suffix):
    demos = _state_demos(M=3, N=6)
    path = demos.save(tmp_path / f"d{suffix}")
    back = Demonstrations.load(path)
    assert np.array_equal(back.s, demos.s) and np.array_equal(back.eta, demos.eta)
    assert back.input_name == ("x", "y") and back.names == ("vx", "vy")
    if suffix == ".csv":
        assert path.read_text().splitlines()[0] == "demo,in:x,in:y,vx,vy"


def test_vector_input_csv_by_hand_and_its_errors(tmp_path):
    p = tmp_path / "h.csv"
    p.write_text("demo,in:a,in:b,in:c,out\n0,0,0,0,1\n0,1,0,0,2\n1,0,1,0,3\n1,0,0,1,4\n")
    d = Demonstrations.load(p)
    assert d.s.shape == (2, 2, 3) and d.eta.shape == (2, 2, 1)
    assert d.input_name == ("a", "b", "c")
    p.write_text("demo,in:a,out,in:b\n0,0,1,2\n0,1,2,3\n")
    from kgrl_drake.kmp import DemonstrationsFileError
    with pytest.raises(DemonstrationsFileError, match=r"column 4 \('in:b'\): input columns"):
        Demonstrations.load(p)
    with pytest.raises(ValueError, match=r"^input_name: expected 2 names"):
        Demonstrations(np.zeros((1, 3, 2)), np.zeros((1, 3, 1)), input_name=("a",))
    with pytest.raises(ValueError, match=r"^s: derivatives d eta/ds need a scalar input"):
        _state_demos().with_derivatives()
