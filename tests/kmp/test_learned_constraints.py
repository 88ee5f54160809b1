"""Constraints learned from the demonstrations (kgrl_drake.kmp.constraints).

What must hold: the shapes and row convention of the project's G (N, F, O), c (N, F);
the envelope contains every demonstration (aligned to the reference inputs) at margin 0;
every returned set is feasible for the reference mean, and where it cannot be, the error
names the point; the covariance slabs contain the k-sigma ellipse and nothing wider; the
KMP honours the learned rows.
"""
import re

import numpy as np
import pytest

from kgrl_drake.kmp import Demonstrations, ReferenceTrajectory, lcns_kmp_predict
from kgrl_drake.kmp import LcNsKmp
from kgrl_drake.kmp.constraints import (demonstration_envelope, from_demonstrations,
                                        peak_speed, speed_limit_rows)
from kgrl_drake.kmp.errors import InfeasibleConstraintsError, KmpInputError, ShapeError


def _demos(seed=0, m=6, n=60, own_timing=True):
    """M 2-D demonstrations of one motion, each with its own duration (own_timing) and a
    random offset and scale, so the envelope is wide and varies along s."""
    rng = np.random.default_rng(seed)
    s, eta = [], []
    for k in range(m):
        dur = 2.0 * (1 + (0.15 * rng.uniform(-1, 1) if own_timing else 0.0))
        t = np.linspace(0.0, dur, n)
        u = t / dur
        x = np.sin(np.pi * u) * (1 + 0.2 * rng.normal()) + 0.05 * rng.normal()
        y = u ** 2 + 0.1 * rng.normal() * np.sin(2 * np.pi * u)
        s.append(t)
        eta.append(np.stack([x, y], axis=1))
    return Demonstrations(np.array(s), np.array(eta), ("x", "y"))


def _mean_reference(demos, s):
    """A reference whose mean is the average of the demonstrations aligned at s (inside
    the envelope by construction) and whose covariance is their spread."""
    aligned = np.stack([np.stack([np.interp(s, demos.s[m], demos.eta[m, :, j])
                                  for j in range(demos.n_outputs)], axis=1)
                        for m in range(demos.n_demos)])
    mu = aligned.mean(axis=0)
    dev = aligned - mu
    sigma = np.einsum("mni,mnj->nij", dev, dev) / demos.n_demos + 1e-8 * np.eye(2)
    return ReferenceTrajectory(s, mu, sigma)


def _common_range(demos, n=40):
    return np.linspace(demos.s[:, 0].max(), demos.s[:, -1].min(), n)


def test_shapes_and_row_convention():
    demos = _demos()
    ref = _mean_reference(demos, _common_range(demos))
    G, c = from_demonstrations(demos, ref, kind="envelope", margin=0.01)
    assert G.shape == (40, 4, 2) and c.shape == (40, 4)
    # Lower then upper bound per output: +e_x, -e_x, +e_y, -e_y.
    assert np.array_equal(G[5], [[1, 0], [-1, 0], [0, 1], [0, -1]])
    lo, hi, count = demonstration_envelope(demos, ref.s)
    assert np.allclose(c[:, 0], lo[:, 0] - 0.01) and np.allclose(c[:, 1], -(hi[:, 0] + 0.01))
    assert np.all(count == demos.n_demos)
    G1, c1 = from_demonstrations(demos, ref, kind="envelope", outputs=["y"])
    assert G1.shape == (40, 2, 2) and np.array_equal(G1[0], [[0, 1], [0, -1]])
    G2, _ = from_demonstrations(demos, ref, kind="envelope", outputs=[1])
    assert np.array_equal(G1, G2)
    Gc, cc = from_demonstrations(None, ref, kind="covariance", k=1.5)
    assert Gc.shape == (40, 4, 2) and cc.shape == (40, 4)
    assert np.allclose(np.linalg.norm(Gc, axis=2), 1.0)     # unit principal axes
    assert np.allclose(Gc[:, 0], -Gc[:, 1])                  # a slab: both sides


def test_envelope_at_margin_zero_contains_every_demonstration():
    demos = _demos(seed=1)
    # The reference grid is demonstration 0's own sample times: its raw samples must lie
    # inside (no interpolation), and every other one as aligned at those inputs.
    s = demos.s[0][(demos.s[0] >= demos.s[:, 0].max()) & (demos.s[0] <= demos.s[:, -1].min())]
    ref = _mean_reference(demos, s)
    G, c = from_demonstrations(demos, ref, kind="envelope", margin=0.0)
    own = demos.eta[0][np.isin(demos.s[0], s)]
    assert np.all(np.einsum("nfo,no->nf", G, own) - c >= 0.0)
    tight = np.zeros(G.shape[:2], dtype=bool)
    for m in range(demos.n_demos):
        eta_m = np.stack([np.interp(s, demos.s[m], demos.eta[m, :, j]) for j in range(2)], 1)
        res = np.einsum("nfo,no->nf", G, eta_m) - c
        assert res.min() >= -1e-12, m
        tight |= np.abs(res) < 1e-12
    assert tight.all()  # and no wider: every bound is touched by some demonstration


def test_envelope_counts_a_demonstration_only_inside_its_own_input_range():
    demos = _demos(seed=2)
    s_end = demos.s[:, -1]
    longest = int(np.argmax(s_end))
    s = np.array([0.5, 0.5 * (np.sort(s_end)[-2] + s_end[longest])])  # 2nd: only the longest
    lo, hi, count = demonstration_envelope(demos, s)
    assert count.tolist() == [demos.n_demos, 1]
    expected = [np.interp(s[1], demos.s[longest], demos.eta[longest, :, j]) for j in range(2)]
    assert np.allclose(lo[1], expected) and np.allclose(hi[1], expected)
    with pytest.raises(ShapeError, match=r"^s: point n=1 \(s=9\) lies outside every "):
        demonstration_envelope(demos, [0.5, 9.0])


@pytest.mark.parametrize("seed", range(20))
def test_learned_constraints_always_hold_at_the_reference_mean(seed):
    rng = np.random.default_rng(seed)
    demos = _demos(seed=seed, m=int(rng.integers(2, 8)))
    ref = _mean_reference(demos, _common_range(demos, int(rng.integers(5, 60))))
    margin = float(rng.choice([0.0, rng.uniform(0, 0.1)]))
    for kind in ("envelope", "covariance"):
        G, c = from_demonstrations(demos, ref, kind=kind, margin=margin,
                                   k=float(rng.uniform(0, 3)))
        assert np.all(np.einsum("nfo,no->nf", G, ref.mu) - c >= -1e-12)


def test_a_mean_outside_the_envelope_names_the_point_and_a_margin_that_suffices():
    demos = _demos(seed=3)
    good = _mean_reference(demos, _common_range(demos))
    lo, hi, _ = demonstration_envelope(demos, good.s)
    mu = good.mu.copy()
    mu[7, 1] = hi[7, 1] + 0.03          # 3 cm above every demonstration at n = 7
    mu[12, 0] = lo[12, 0] - 0.01        # and 1 cm below at n = 12
    ref = ReferenceTrajectory(good.s, mu, good.sigma)
    with pytest.raises(InfeasibleConstraintsError) as err:
        from_demonstrations(demos, ref, kind="envelope", margin=0.005)
    e = err.value
    assert e.field == "margin" and e.points == (7, 12)
    assert e.rows == (7 * 4 + 3, 12 * 4 + 0)   # y's upper bound at 7, x's lower at 12
    assert re.search(r"point n=7 \(s=[0-9.]+\): mu\[7, 1\]=[0-9.]+ is above the "
                     r"demonstrations' range", str(e)) and "\n" not in str(e)
    need = float(re.search(r"margin >= ([0-9.e-]+) includes", str(e)).group(1))
    assert 0.03 <= need < 0.0301
    G, c = from_demonstrations(demos, ref, kind="envelope", margin=need)   # it suffices
    assert np.all(np.einsum("nfo,no->nf", G, ref.mu) - c >= 0)


def test_covariance_slabs_contain_the_k_sigma_ellipse_and_no_more():
    rng = np.random.default_rng(4)
    n = 30
    A = rng.normal(size=(n, 3, 3))
    sigma = np.einsum("nij,nkj->nik", A, A) * 1e-2
    ref = ReferenceTrajectory(np.linspace(0, 1, n), rng.normal(size=(n, 3)), sigma)
    k, margin = 1.7, 0.002
    G, c = from_demonstrations(None, ref, kind="covariance", k=k, margin=margin)
    assert G.shape == (n, 6, 3)
    L = np.linalg.cholesky(sigma)
    u = rng.normal(size=(n, 200, 3))
    u /= np.linalg.norm(u, axis=2, keepdims=True)
    on_ellipse = ref.mu[:, None, :] + k * np.einsum("nij,npj->npi", L, u)
    assert np.all(np.einsum("nfo,npo->npf", G, on_ellipse) - c[:, None, :] >= -1e-12)
    lam, vec = np.linalg.eigh(sigma)
    for i in range(3):   # the half-width along each axis is exactly k sqrt(lambda) + margin
        w = k * np.sqrt(lam[:, i]) + margin
        for sign in (1.0, -1.0):
            edge = ref.mu + sign * w[:, None] * vec[:, :, i]
            res = np.einsum("nfo,no->nf", G, edge) - c
            assert np.allclose(res.min(axis=1), 0.0, atol=1e-12)
            past = ref.mu + sign * (w + 1e-6)[:, None] * vec[:, :, i]
            assert np.all((np.einsum("nfo,no->nf", G, past) - c).min(axis=1) < 0)


def test_the_kmp_honours_learned_constraints_under_any_xi():
    demos = _demos(seed=5)
    ref = _mean_reference(demos, _common_range(demos, 30))
    rng = np.random.default_rng(5)
    for kind in ("envelope", "covariance"):
        G, c = from_demonstrations(demos, ref, kind=kind, margin=0.0, k=1.0)
        for _ in range(5):
            xi = ref.mu[[10]] + rng.normal(scale=2.0, size=(1, 2))
            eta = lcns_kmp_predict(ref.s, ref.mu, ref.sigma, ref.s, l=2.0, lam=1.0, beta=1.0,
                                   G=G, c=c, xi=xi, s_xi=ref.s[[10]])
            assert np.all(np.einsum("nfo,no->nf", G, eta) - c >= -1e-7)


def test_bad_input_is_a_one_line_error_naming_the_field():
    demos = _demos()
    ref = _mean_reference(demos, _common_range(demos))
    cases = [(dict(kind="hull"), KmpInputError, "kind"),
             (dict(margin=-0.1), ShapeError, "margin"),
             (dict(k=float("nan"), kind="covariance"), KmpInputError, "k"),
             (dict(outputs=["z"]), KmpInputError, "outputs"),
             (dict(outputs=[2]), KmpInputError, "outputs"),
             (dict(outputs=["x", 0]), KmpInputError, "outputs"),
             (dict(outputs=[]), KmpInputError, "outputs")]
    for kwargs, cls, field in cases:
        with pytest.raises(cls) as err:
            from_demonstrations(demos, ref, **kwargs)
        assert err.value.field == field and "\n" not in str(err.value), kwargs
    with pytest.raises(KmpInputError, match="^demos: the envelope kind needs"):
        from_demonstrations(None, ref, kind="envelope")
    three = ReferenceTrajectory(ref.s, np.c_[ref.mu, ref.mu[:, :1]],
                                np.tile(np.eye(3), (len(ref.s), 1, 1)))
    with pytest.raises(ShapeError, match="^demos: 2 outputs, the reference has 3"):
        from_demonstrations(demos, three)


def test_the_envelope_needs_a_scalar_input():
    demos = _demos(seed=6)
    s = _common_range(demos, 10)
    as_column = Demonstrations(demos.s[:, :, None], demos.eta, demos.names, ("t",))
    assert all(np.array_equal(a, b) for a, b in zip(demonstration_envelope(as_column, s),
                                                    demonstration_envelope(demos, s)))
    planar = Demonstrations(np.stack([demos.s, demos.s], axis=2), demos.eta, demos.names,
                            ("u", "v"))
    with pytest.raises(ShapeError, match=r"^demos: the envelope aligns demonstrations along "
                                         r"a scalar input"):
        demonstration_envelope(planar, s)
    with pytest.raises(ShapeError, match=r"^s: the envelope aligns"):
        demonstration_envelope(demos, np.c_[s, s])


# ---- speed limits from the demonstrations' peak speed ----------------------------------
def test_peak_speed_is_the_fastest_demonstrated_motion_per_output():
    # Straight lines at known speeds: central differences are exact.
    t = np.linspace(0.0, 2.0, 41)
    eta = np.stack([np.stack([v * t, -w * t], axis=1) for v, w in ((0.3, 0.1), (0.5, 0.2))])
    demos = Demonstrations(np.stack([t, t]), eta, ("x", "y"))
    np.testing.assert_allclose(peak_speed(demos), [0.5, 0.2], rtol=1e-12)
    # A demonstration's own timing counts: the same path in half the time is twice as fast.
    fast = Demonstrations(np.stack([t, t / 2]), eta, ("x", "y"))
    np.testing.assert_allclose(peak_speed(fast), [1.0, 0.4], rtol=1e-12)


def test_speed_limit_rows_bound_each_output_from_both_sides():
    demos = _demos(seed=2)
    G_v, c_v = speed_limit_rows(demos, 0.8)
    v = 0.8 * peak_speed(demos)
    assert G_v.shape == (4, 2) and c_v.shape == (4,)
    # rows: x lower, x upper, y lower, y upper (g_v^T eta_dot >= c_v)
    np.testing.assert_array_equal(G_v, [[1, 0], [-1, 0], [0, 1], [0, -1]])
    np.testing.assert_allclose(c_v, [-v[0], -v[0], -v[1], -v[1]])
    for eta_dot, ok in (([0.0, 0.0], True), (v, True), (-v, True), (v * [1.01, 0], False),
                        (-v * [0, 1.01], False)):
        assert bool(np.all(G_v @ np.asarray(eta_dot) >= c_v - 1e-12)) == ok, eta_dot


def test_the_kmp_honours_the_speed_limit_rows():
    demos = _demos(seed=3)
    ref = _mean_reference(demos, _common_range(demos, 30))
    G_v, c_v = speed_limit_rows(demos, 0.5)
    kmp = LcNsKmp(ref.s, ref.mu, ref.sigma, l=2.0, lam=1.0, beta=1.0, G_v=G_v, c_v=c_v)
    rng = np.random.default_rng(3)
    xi = ref.mu[[10]] + rng.normal(scale=2.0, size=(1, 2))
    _, eta_dot = kmp.predict_with_derivative(ref.s, xi=xi, s_xi=ref.s[[10]])
    assert np.all(np.abs(eta_dot) <= -c_v[0::2] + 1e-6)
    free = LcNsKmp(ref.s, ref.mu, ref.sigma, l=2.0, lam=1.0, beta=1.0)
    _, free_dot = free.predict_with_derivative(ref.s, xi=xi, s_xi=ref.s[[10]])
    assert (np.abs(free_dot) / -c_v[0::2]).max() > 1.2  # the rows bind for this xi


def test_speed_limit_errors_name_the_field():
    demos = _demos()
    for fraction in (0.0, -0.5, 1.2, float("nan"), "fast", None):
        with pytest.raises(ShapeError) as err:
            speed_limit_rows(demos, fraction)
        assert err.value.field == "fraction" and "\n" not in str(err.value), fraction
    still = Demonstrations(demos.s, np.stack([demos.eta[:, :, 0],
                                              np.zeros_like(demos.eta[:, :, 0])], axis=2),
                           ("x", "y"))
    with pytest.raises(ShapeError, match="^demos: output 1 never moves"):
        speed_limit_rows(still, 0.8)
    planar = Demonstrations(np.stack([demos.s, demos.s], axis=2), demos.eta, demos.names,
                            ("u", "v"))
    with pytest.raises(ShapeError, match="^demos: a speed d eta/ds needs a scalar input"):
        speed_limit_rows(planar, 0.8)
