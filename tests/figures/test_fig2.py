"""Paper Fig. 2 reproduction: files, constraints at the reference points, and the two
properties the figure illustrates (local modulation by xi, variance-scaled exploration)."""
import numpy as np
import pytest

from kgrl_drake.figures.fig2 import (RECT, T_XI, compute_fig2, constraint_violation,
                                     make_fig2, rectangle_constraints)

TOL = 1e-6


@pytest.fixture(scope="module")
def data():
    return compute_fig2(seed=0, a3_rollouts=3)


def test_make_fig2_writes_three_pngs(tmp_path):
    paths = make_fig2(tmp_path / "fig2", seed=1)
    assert [p.name for p in paths] == ["fig2_a1.png", "fig2_a2.png", "fig2_a3.png"]
    for p in paths:
        assert p.exists() and p.stat().st_size > 10_000, p
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_rectangle_rows_mean_the_rectangle():
    G, c = rectangle_constraints()
    x_min, x_max, y_min, y_max = RECT
    inside = np.array([0.5 * (x_min + x_max), 0.5 * (y_min + y_max)])
    assert np.all(G @ inside - c > 0)
    for outside in ([x_min - 0.1, 0.0], [x_max + 0.1, 0.0], [0.0, y_min - 0.1],
                    [0.0, y_max + 0.1]):
        assert np.any(G @ np.array(outside) - c < 0)


def test_a2_respects_rectangle_and_constraints_matter(data):
    assert constraint_violation(data.a2, data.G, data.c) <= TOL
    assert constraint_violation(data.lc_kmp, data.G, data.c) <= TOL
    # Without constraints the same actions leave the rectangle: the constraints do work.
    assert constraint_violation(data.a2_free, data.G, data.c) > 0.05


def test_a2_modulation_is_local_to_t_xi(data):
    dev = np.linalg.norm(data.a2 - data.lc_kmp[None], axis=2).max(axis=0)   # (N,)
    i_xi = int(np.argmin(np.abs(data.s - T_XI)))
    near = dev[max(0, i_xi - 3):i_xi + 4].max()
    assert near > 0.3                                  # visible modulation at t = 3.2 s
    assert dev[data.s < 1.0].max() < 0.05 * near       # far away: nearly untouched


def test_a3_inside_rectangle_and_variance_scaled(data):
    assert data.a3_solved
    assert constraint_violation(data.a3, data.G, data.c) <= TOL
    assert data.a3_active_fraction > 0.0                 # the rectangle was reached
    dev = np.linalg.norm(data.a3 - data.mu[None], axis=2).mean(axis=0)    # (N,)
    spread = np.sqrt(np.trace(data.sigma, axis1=1, axis2=2))
    wide, narrow = spread >= np.quantile(spread, 0.75), spread <= np.quantile(spread, 0.25)
    # The same random xi moves the command more where the demonstrations vary more.
    assert dev[wide].mean() > 3.0 * dev[narrow].mean()
