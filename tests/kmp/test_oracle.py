"""The finite-basis oracle: the kernelised LC-NS-KMP (dual QP, Eq. 15/16) equals
the primal weight-space QP solved independently, to <= 1e-6."""
import numpy as np
import pytest

from kgrl_drake.kmp import LcNsKmp
from _kmp_oracle import BumpKernel, primal_predict


def _problem(seed, O=2, N=14, with_velocity=False):
    rng = np.random.default_rng(seed)
    s = np.linspace(0.0, 3.0, N)
    D = 2 * O if with_velocity else O
    mu = np.column_stack([np.sin(s + k) for k in range(D)]) + 0.05 * rng.normal(size=(N, D))
    sigma = np.empty((N, D, D))
    for n in range(N):
        R = rng.normal(size=(D, D))
        sigma[n] = 0.02 * (R @ R.T) / D + (0.01 + 0.2 * (n > N // 2)) * np.eye(D)
    kernel = BumpKernel(np.linspace(-0.5, 3.5, 12), 0.45)
    return s, mu, sigma, kernel


def _box(N, D, lo, hi):
    """g^T eta >= c rows for lo <= eta_0 <= hi at every point (D-dim output)."""
    g = np.zeros((2, D))
    g[0, 0], g[1, 0] = 1.0, -1.0
    return np.broadcast_to(g, (N, 2, D)).copy(), np.broadcast_to([lo, -hi], (N, 2)).copy()


@pytest.mark.parametrize("solver,working_set", [("osqp", False), ("clarabel", False),
                                               ("osqp", True), ("active-set", True)])
@pytest.mark.parametrize("seed", [0, 1])
def test_kernelised_equals_primal_oracle(seed, solver, working_set):
    s, mu, sigma, kernel = _problem(seed)
    N, D = mu.shape
    G, c = _box(N, D, -0.6, 0.6)
    G[:, 1, 1] = 0.3                        # a non-axis-aligned row, varying per point
    G[::2, 1, 0] = -0.8
    xi = np.array([[1.5, -0.4], [-1.2, 0.9]])
    s_xi = np.array([0.9, 2.2])
    sq = np.concatenate([s, np.linspace(-0.2, 3.2, 23)])
    model = LcNsKmp(s, mu, sigma, lam=0.7, beta=1.3, G=G, c=c, kernel=kernel, solver=solver,
                    working_set=working_set)
    got = model.predict(sq, xi=xi, s_xi=s_xi)
    assert np.count_nonzero(model.alpha_) >= 2, "the test needs active constraints"
    want = primal_predict(kernel, s, mu, sigma, sq, lam=0.7, beta=1.3, G=G, c=c, xi=xi,
                          s_xi=s_xi)
    np.testing.assert_allclose(got, want, atol=1e-6, rtol=0)


def test_unconstrained_and_null_space_match_primal():
    s, mu, sigma, kernel = _problem(3, O=3)
    xi = np.array([[0.5, -1.0, 2.0]])
    sq = np.linspace(0, 3, 17)
    model = LcNsKmp(s, mu, sigma, lam=0.5, beta=2.0, kernel=kernel)
    np.testing.assert_allclose(model.predict(sq, xi=xi, s_xi=[1.7]),
                               primal_predict(kernel, s, mu, sigma, sq, lam=0.5, beta=2.0,
                                              xi=xi, s_xi=[1.7]), atol=1e-8)
    np.testing.assert_allclose(model.predict(sq),
                               primal_predict(kernel, s, mu, sigma, sq, lam=0.5, beta=0.0),
                               atol=1e-8)


def test_velocity_derivative_kernel_matches_primal_with_phi_prime():
    """with_velocity: Theta = [phi, phi'] in the primal; constraints on a velocity row."""
    s, mu, sigma, kernel = _problem(4, O=1, with_velocity=True)
    N, D = mu.shape
    G = np.zeros((N, 2, D))
    G[:, 0, 0], G[:, 1, 1] = -1.0, -1.0      # eta <= 0.5 and d eta/ds <= 0.3
    c = np.broadcast_to([-0.5, -0.3], (N, 2)).copy()
    xi = np.array([[1.0, 2.0]])
    sq = np.concatenate([s, [0.35, 1.1, 2.45]])
    model = LcNsKmp(s, mu, sigma, lam=0.6, beta=1.0, G=G, c=c, kernel=kernel,
                    with_velocity=True)
    got = model.predict(sq, xi=xi, s_xi=[1.4])
    assert np.count_nonzero(model.alpha_) >= 1
    want = primal_predict(kernel, s, mu, sigma, sq, lam=0.6, beta=1.0, G=G, c=c, xi=xi,
                          s_xi=[1.4], with_velocity=True)
    np.testing.assert_allclose(got, want, atol=1e-6, rtol=0)
