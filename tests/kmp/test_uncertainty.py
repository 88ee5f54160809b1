"""Uncertainty-awareness (paper Sec. III-C): the same xi moves the output more where the
demonstrations' covariance is larger."""
import numpy as np

from kgrl_drake.kmp import LcNsKmp, RecedingHorizonStepper


def _ref():
    s = np.linspace(0, 6, 61)
    mu = np.column_stack([s, np.sin(s)])
    var = np.where((s > 3.5) & (s < 5.0), 0.2, 0.002)       # wide in [3.5, 5]
    sigma = var[:, None, None] * np.eye(2)[None]
    return s, mu, sigma


def test_same_offset_moves_more_where_sigma_is_larger():
    s, mu, sigma = _ref()
    m = LcNsKmp(s, mu, sigma, lam=1.0, beta=1.0)
    delta = np.array([0.0, 0.5])
    moves = {}
    for n in (15, 42):                                        # s = 1.5 (narrow), 4.2 (wide)
        base = m.predict([s[n]], xi=mu[n][None], s_xi=[s[n]])[0]
        moved = m.predict([s[n]], xi=(mu[n] + delta)[None], s_xi=[s[n]])[0]
        moves[n] = np.linalg.norm(moved - base)
    assert moves[42] > 10 * moves[15], moves


def test_stepper_exploration_scales_with_sigma():
    s, mu, sigma = _ref()
    st = RecedingHorizonStepper(s, mu, sigma, horizon=10, beta=1.0)
    delta = np.array([0.3, -0.3])
    narrow = np.linalg.norm(st.step(15, mu[15] + delta).command - st.step(15, mu[15]).command)
    wide = np.linalg.norm(st.step(42, mu[42] + delta).command - st.step(42, mu[42]).command)
    assert wide > 10 * narrow
