"""Position + velocity outputs through the analytic derivative kernel."""
import numpy as np

from kgrl_drake.kmp import LcNsKmp, SquaredExponential, block_kernel


def test_derivative_kernel_blocks_are_the_analytic_derivatives():
    k = SquaredExponential(2.0)
    a, b, h = np.array([0.3, 1.1]), np.array([0.0, 0.7, 1.5]), 1e-6
    np.testing.assert_allclose(k.d_a(a, b), (k(a + h, b) - k(a - h, b)) / (2 * h), atol=1e-8)
    np.testing.assert_allclose(k.d_b(a, b), (k(a, b + h) - k(a, b - h)) / (2 * h), atol=1e-8)
    np.testing.assert_allclose(k.d_ab(a, b), (k.d_a(a, b + h) - k.d_a(a, b - h)) / (2 * h),
                               atol=1e-7)
    B = block_kernel(k, a, b, 3, with_velocity=True)
    assert B.shape == (12, 18)
    np.testing.assert_allclose(B[3:6, 0:3], k.d_a(a, b)[0, 0] * np.eye(3))     # (vel, pos)
    np.testing.assert_allclose(B[0:3, 3:6], k.d_b(a, b)[0, 0] * np.eye(3))     # (pos, vel)


def test_predicted_velocity_is_the_derivative_of_predicted_position():
    s = np.linspace(0, 3, 25)
    pos = np.column_stack([np.sin(s), s ** 2 / 4])
    vel = np.column_stack([np.cos(s), s / 2])
    mu = np.hstack([pos, vel])
    sigma = np.tile(np.diag([0.01, 0.01, 0.05, 0.05]), (25, 1, 1))
    G = np.zeros((25, 1, 4))
    G[:, 0, 2] = -1.0                                 # velocity of output 0 <= 0.6
    m = LcNsKmp(s, mu, sigma, lam=0.5, beta=1.0, G=G, c=np.full((25, 1), -0.6),
                with_velocity=True)
    sq = np.linspace(0.2, 2.8, 14)
    xi = np.array([[0.5, 1.0, 0.0, 0.5]])
    out = m.predict(sq, xi=xi, s_xi=[1.3])
    assert np.count_nonzero(m.alpha_) > 0
    h = 1e-5
    fd = (m.predict(sq + h, xi=xi, s_xi=[1.3])[:, :2] -
          m.predict(sq - h, xi=xi, s_xi=[1.3])[:, :2]) / (2 * h)
    np.testing.assert_allclose(out[:, 2:], fd, atol=1e-6)
    at_ref = m.predict(s, xi=xi, s_xi=[1.3])
    assert at_ref[:, 2].max() <= 0.6 + 1e-6 and vel[:, 0].max() > 0.9
    # without constraints and xi the KMP tracks both the position and velocity reference
    free = LcNsKmp(s, mu, sigma * 0.01, lam=0.1, with_velocity=True).predict(s)
    np.testing.assert_allclose(free, mu, atol=2e-2)
