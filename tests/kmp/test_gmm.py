"""GMM (scikit-learn EM) and GMR against analytic cases."""
import numpy as np
import pytest

from kgrl_drake.kmp import (GMM, Demonstrations, ReferenceTrajectory, fit_gmm, gmr,
                            responsibilities)


def _single():
    mean = np.array([1.0, 2.0, -1.0])
    R = np.array([[1.0, 0.3, -0.2], [0.3, 0.5, 0.1], [-0.2, 0.1, 0.4]])
    cov = R @ R.T + 0.1 * np.eye(3)
    return GMM(np.array([1.0]), mean[None], cov[None])


def test_single_gaussian_is_the_conditional():
    g = _single()
    m, S = g.means[0], g.covariances[0]
    sq = np.array([-2.0, 0.5, 1.0, 4.0])
    mu, sigma = gmr(g, sq)
    for i, x in enumerate(sq):
        want_mu = m[1:] + S[1:, 0] / S[0, 0] * (x - m[0])
        want_cov = S[1:, 1:] - np.outer(S[1:, 0], S[0, 1:]) / S[0, 0]
        np.testing.assert_allclose(mu[i], want_mu, atol=1e-12)
        np.testing.assert_allclose(sigma[i], want_cov, atol=1e-12)


def test_two_separated_components_and_their_mixture():
    c1 = np.array([[0.5, 0.2], [0.2, 0.3]])
    c2 = np.array([[0.5, -0.1], [-0.1, 0.2]])
    g = GMM(np.array([0.5, 0.5]), np.array([[0.0, 1.0], [20.0, -3.0]]), np.stack([c1, c2]))
    mu, sigma = gmr(g, [0.1, 19.8, 10.0])
    np.testing.assert_allclose(mu[0], [1.0 + 0.2 / 0.5 * 0.1], atol=1e-12)
    np.testing.assert_allclose(sigma[0], [[0.3 - 0.04 / 0.5]], atol=1e-12)
    np.testing.assert_allclose(mu[1], [-3.0 - 0.1 / 0.5 * -0.2], atol=1e-12)
    # midpoint: equal responsibilities; total covariance includes the spread of means
    h = responsibilities(g, [10.0])[0]
    np.testing.assert_allclose(h, [0.5, 0.5], atol=1e-12)
    m1, m2 = 1.0 + 0.4 * 10, -3.0 - 0.2 * -10
    v1, v2 = 0.3 - 0.08, 0.2 - 0.02
    np.testing.assert_allclose(mu[2], [(m1 + m2) / 2], atol=1e-12)
    want = 0.5 * (v1 + m1 ** 2) + 0.5 * (v2 + m2 ** 2) - ((m1 + m2) / 2) ** 2
    np.testing.assert_allclose(sigma[2], [[want]], atol=1e-10)


def test_responsibilities_are_stable_far_from_every_component():
    g = GMM(np.array([0.3, 0.7]), np.array([[0.0, 0.0], [1.0, 1.0]]),
            np.stack([0.01 * np.eye(2)] * 2))
    h = responsibilities(g, [1e3, -1e3])          # naive densities underflow to 0/0
    assert np.all(np.isfinite(h))
    np.testing.assert_allclose(h.sum(axis=1), 1.0)
    assert h[0, 1] > 0.999 and h[1, 0] > 0.999
    mu, sigma = gmr(g, [1e3])
    assert np.all(np.isfinite(mu)) and np.all(np.isfinite(sigma))


def test_bic_picks_the_true_number_of_components_and_is_seeded():
    rng = np.random.default_rng(0)
    centres = [(0.0, 0.0), (5.0, 4.0), (10.0, -2.0)]
    data = np.vstack([rng.normal(cst, 0.3, size=(100, 2)) for cst in centres])
    g = fit_gmm(data[:, 0], data[:, 1:], n_components=None, max_components=4, seed=1)
    assert g.n_components == 3
    order = np.argsort(g.means[:, 0])
    np.testing.assert_allclose(g.means[order], centres, atol=0.1)
    g2 = fit_gmm(data[:, 0], data[:, 1:], n_components=3, seed=1)
    np.testing.assert_array_equal(g.means, g2.means)          # seeded: same fit


def test_gmr_recovers_a_linear_gaussian_model():
    rng = np.random.default_rng(2)
    s = rng.uniform(0, 1, 4000)
    eta = np.column_stack([2 * s + 0.1 * rng.normal(size=s.size), -s + 0.2 * rng.normal(size=s.size)])
    g = fit_gmm(s, eta, n_components=1)
    mu, sigma = gmr(g, [0.25, 0.75])
    np.testing.assert_allclose(mu, [[0.5, -0.25], [1.5, -0.75]], atol=0.02)
    np.testing.assert_allclose(np.diagonal(sigma, axis1=1, axis2=2), [[0.01, 0.04]] * 2, rtol=0.1)


def test_reference_from_demonstrations_default_grid():
    rng = np.random.default_rng(3)
    t = np.linspace(0, 2, 50)
    eta = np.stack([np.column_stack([np.sin(t) + 0.05 * rng.normal(size=50), t])
                    for _ in range(6)])
    demos = Demonstrations(np.tile(t, (6, 1)), eta)
    ref = ReferenceTrajectory.from_demonstrations(demos, n_components=4, seed=0)
    np.testing.assert_allclose(ref.s, t)
    assert ref.mu.shape == (50, 2) and ref.sigma.shape == (50, 2, 2)
    assert np.abs(ref.mu[:, 0] - np.sin(t)).max() < 0.1
    assert np.all(np.linalg.eigvalsh(ref.sigma) > 0)
    from kgrl_drake.kmp import LcNsKmp, RecedingHorizonStepper
    model = LcNsKmp.from_reference(ref, lam=0.5)
    np.testing.assert_allclose(model.predict(t), LcNsKmp(t, ref.mu, ref.sigma, lam=0.5).predict(t))
    assert RecedingHorizonStepper.from_reference(ref, horizon=5).n_steps == 50
    with pytest.raises(ValueError, match=r"^s: must be strictly increasing"):
        ReferenceTrajectory(ref.s[::-1], ref.mu, ref.sigma)
    with pytest.raises(AttributeError):
        ref.s = t        # frozen
