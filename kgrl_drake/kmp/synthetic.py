"""Synthetic reference problems shared by the benchmarks and the regression tests.

They are hard in the way real pose references are: a 6D output with a full, correlated
covariance of 1e-4 .. 1e-6 that changes along time, which makes the LC-NS-KMP dual QP
ill-conditioned (the case that once made OSQP report false infeasibility).
"""
from __future__ import annotations

import numpy as np


def pose_reference(seed: int = 0, n_steps: int = 400, t_end: float = 10.0) -> dict:
    """A 6D pose reference [x y z a_z a_y a_x] (400 steps over 10 s) whose covariance is
    full, correlated and changes along time: small at the start and the end (alignment and
    the locked pose), large in the middle."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, t_end, n_steps)
    u = t / t_end
    mu = np.stack([
        0.10 * (1 - u) + 0.02 * np.sin(2 * np.pi * u),
        -0.05 * (1 - u) ** 2,
        0.08 * (1 - u) ** 3,
        0.5 * np.pi * np.clip((u - 0.6) / 0.4, 0.0, 1.0),
        0.05 * np.sin(np.pi * u),
        -0.03 * np.sin(2 * np.pi * u),
    ], axis=1)
    spread = 0.15 + np.exp(-0.5 * ((u - 0.45) / 0.18) ** 2)
    base = np.array([0.01, 0.01, 0.008, 0.05, 0.02, 0.02]) ** 2
    R, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    C = 0.7 * np.eye(6) + 0.3 * R @ np.diag(rng.uniform(0.5, 1.5, 6)) @ R.T
    D = np.sqrt(base)
    corr = C / np.sqrt(np.outer(np.diag(C), np.diag(C)))
    sigma = spread[:, None, None] * (D[:, None] * corr * D[None, :])[None]
    # F = 4 rows, the same at every point: x <= 0.13, z >= -0.01, a_z <= 1.62, a_y >= -0.03.
    g = np.zeros((4, 6))
    g[0, 0], g[1, 2], g[2, 3], g[3, 4] = -1.0, 1.0, -1.0, 1.0
    c = np.array([-0.13, -0.01, -1.62, -0.03])
    return dict(s=t, mu=mu, sigma=sigma, g=g, c=c)
