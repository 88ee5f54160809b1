"""Linear constraints learned from the demonstrations (the paper's future work, Sec. V).

The paper writes its constraints by hand: g_{n,f}^T eta(s_n) >= c_{n,f} at every reference
point (Eq. 16-17; x <= 0.6 in Sec. IV-A, the +-2 mm box of Eq. 21 in Sec. IV-B).
:func:`from_demonstrations` extracts them from what was demonstrated instead, in the same
convention and shapes as the rest of :mod:`kgrl_drake.kmp`: ``G`` (N, F, O), ``c`` (N, F),
ready for ``lcns_kmp_predict``, ``LcNsKmp`` and ``RecedingHorizonStepper``.

Two kinds:

``"envelope"``
    Per-point axis-aligned bounds on the chosen outputs j: the demonstrations' minimum and
    maximum at s_n, widened by ``margin``::

        eta_j(s_n) >= min_m eta_{m,j}(s_n) - margin,   -eta_j(s_n) >= -(max_m eta_{m,j}(s_n) + margin)

    Demonstrations have their own timing, so each is aligned to the reference inputs by
    linear interpolation of its samples at s_n (:func:`demonstration_envelope`); a
    demonstration counts at s_n only inside its own input range [s_{m,1}, s_{m,N}] (to
    rounding; it is never extrapolated), and a point that no demonstration covers is an error.

``"covariance"``
    Half-spaces from the GMR covariance Sigma_n (Sec. III-A) of the chosen outputs: along
    each principal axis v_i (eigenvector of Sigma_n, eigenvalue lambda_i), a slab
    mu_n +- (k sqrt(lambda_i) + margin)::

        v_i^T eta(s_n) >= v_i^T mu_n - w_i,   -v_i^T eta(s_n) >= -v_i^T mu_n - w_i,
        w_i = k sqrt(lambda_i) + margin

    an oriented box that follows the demonstrations' correlations.

Rows are point-major as everywhere in the package; at each point, for each chosen output
(envelope) or principal axis in descending eigenvalue order (covariance), the lower bound
then the upper bound: F = 2 x (number of chosen outputs).

**Speed limits.** :func:`speed_limit_rows` builds derivative rows for the same solvers
(``G_v``, ``c_v`` of ``LcNsKmp`` and ``RecedingHorizonStepper``): |d eta_j/ds| <= v_j with
v_j a fraction of the demonstrations' peak speed along output j, as the two rows
d eta_j/ds >= -v_j and -d eta_j/ds >= -v_j.

**Feasible for the reference mean.** A constraint set that excludes the mean mu_n would
make the KGRL mean action (xi_n = mu_n) a constrained, different motion, and a set with
lo > hi none at all. Every returned (G, c) therefore satisfies G_n mu_n >= c_n at every
point; the covariance slabs contain mu_n by construction, and an envelope that does not
(GMR smooths, the demonstrations do not) raises :class:`InfeasibleConstraintsError`
naming the first such point, its output and the margin that would include the mean.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from kgrl_drake.kmp._checks import as_float_array, check_positive
from kgrl_drake.kmp.errors import InfeasibleConstraintsError, KmpInputError, ShapeError

#: The kinds :func:`from_demonstrations` offers.
KINDS = ("envelope", "covariance")

#: Relative slack of the mean-feasibility check: rounding in c = g^T mu - w, not slack in
#: the bounds (the KMP itself verifies its output to 1e-7).
_MEAN_RTOL = 1e-12
#: Relative slack of "s_n inside a demonstration's input range" (rounding only).
_END_RTOL = 1e-9


def _output_indices(outputs, n_outputs: int, names: Sequence[str]) -> np.ndarray:
    """``outputs``: None (all), or a sequence of indices and/or output names."""
    if outputs is None:
        return np.arange(n_outputs)
    if isinstance(outputs, (str, int, np.integer)):
        outputs = [outputs]
    idx = []
    for o in outputs:
        if isinstance(o, str):
            if o not in names:
                raise KmpInputError("outputs", f"unknown output name {o!r}; the outputs are "
                                               f"{tuple(names)}")
            idx.append(list(names).index(o))
        elif isinstance(o, (int, np.integer)) and not isinstance(o, bool):
            if not 0 <= int(o) < n_outputs:
                raise KmpInputError("outputs", f"index {o} out of range for {n_outputs} "
                                               f"outputs")
            idx.append(int(o))
        else:
            raise KmpInputError("outputs", f"expected output indices or names, got {o!r}")
    if not idx:
        raise KmpInputError("outputs", "expected at least one output")
    if len(set(idx)) != len(idx):
        raise KmpInputError("outputs", f"duplicate outputs in {list(outputs)}")
    return np.array(idx)


def _scalar_inputs(demos, what: str) -> np.ndarray:
    """The demonstrations' scalar inputs (M, N) (an (M, N, 1) input squeezed); vector
    inputs raise ``demos: <what> a scalar input (time); got inputs of shape ...``."""
    d_s = np.asarray(demos.s, dtype=float)
    if d_s.ndim == 3 and d_s.shape[2] == 1:
        d_s = d_s[:, :, 0]
    if d_s.ndim != 2:
        raise ShapeError("demos", f"{what} a scalar input (time); got inputs of shape "
                                  f"{d_s.shape}")
    return d_s


def demonstration_envelope(demos, s) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The demonstrations' envelope at the inputs ``s`` (N,): ``(lo (N, O), hi (N, O),
    count (N,))``, the per-point minimum and maximum over the demonstrations and how many
    demonstrations cover each point.

    Each demonstration m is interpolated linearly at s_n from its own samples
    (s_{m,k}, eta_{m,k}); it covers s_n only when s_{m,1} <= s_n <= s_{m,N}. A point that
    no demonstration covers raises :class:`ShapeError` naming it.
    """
    s = as_float_array("s", s, (1, 2))
    if s.ndim == 2:
        if s.shape[1] != 1:
            raise ShapeError("s", f"the envelope aligns demonstrations along a scalar input "
                                  f"(time); got inputs of shape {s.shape}")
        s = s[:, 0]
    d_s = _scalar_inputs(demos, "the envelope aligns demonstrations along")
    eta = np.asarray(demos.eta, dtype=float)
    n, o = len(s), eta.shape[2]
    lo = np.full((n, o), np.inf)
    hi = np.full((n, o), -np.inf)
    count = np.zeros(n, dtype=int)
    for m in range(d_s.shape[0]):
        # Rounding slack at the ends (a mean grid can end 1 ulp past the last sample).
        slack = _END_RTOL * max(1.0, d_s[m, -1] - d_s[m, 0])
        inside = (s >= d_s[m, 0] - slack) & (s <= d_s[m, -1] + slack)
        if not inside.any():
            continue
        values = np.stack([np.interp(s[inside], d_s[m], eta[m, :, j]) for j in range(o)],
                          axis=1)
        lo[inside] = np.minimum(lo[inside], values)
        hi[inside] = np.maximum(hi[inside], values)
        count[inside] += 1
    if np.any(count == 0):
        p = int(np.flatnonzero(count == 0)[0])
        raise ShapeError("s", f"point n={p} (s={s[p]:g}) lies outside every demonstration's "
                              f"input range [{d_s[:, 0].min():g}, {d_s[:, -1].max():g}]")
    return lo, hi, count


def _envelope_rows(demos, ref, idx, margin):
    lo, hi, _ = demonstration_envelope(demos, ref.s)
    n, k = ref.n_points, len(idx)
    G = np.zeros((n, 2 * k, ref.n_outputs))
    c = np.empty((n, 2 * k))
    for r, j in enumerate(idx):
        G[:, 2 * r, j], c[:, 2 * r] = 1.0, lo[:, j] - margin
        G[:, 2 * r + 1, j], c[:, 2 * r + 1] = -1.0, -(hi[:, j] + margin)
    return G, c, lo, hi


def _covariance_rows(ref, idx, k, margin):
    n = ref.n_points
    sub = ref.sigma[:, idx[:, None], idx[None, :]]              # (N, J, J)
    lam, vec = np.linalg.eigh(sub)                              # ascending
    lam, vec = lam[:, ::-1], vec[:, :, ::-1]                    # principal axis first
    # One sign per axis (largest component positive), so the rows do not flip at random.
    big = np.take_along_axis(vec, np.abs(vec).argmax(axis=1)[:, None, :], axis=1)
    vec = vec * np.where(big < 0, -1.0, 1.0)
    width = k * np.sqrt(np.maximum(lam, 0.0)) + margin           # (N, J)
    G = np.zeros((n, 2 * len(idx), ref.n_outputs))
    c = np.empty((n, 2 * len(idx)))
    proj = np.einsum("nji,nj->ni", vec, ref.mu[:, idx])          # v_i^T mu_n
    for i in range(len(idx)):
        G[:, 2 * i, idx] = vec[:, :, i]
        G[:, 2 * i + 1, idx] = -vec[:, :, i]
        c[:, 2 * i] = proj[:, i] - width[:, i]
        c[:, 2 * i + 1] = -proj[:, i] - width[:, i]
    return G, c


def _check_mean_feasible(ref, G, c, *, field: str = "margin") -> None:
    """Raise :class:`InfeasibleConstraintsError` (``field``) naming the first reference
    point n whose mean mu_n violates its rows g_{n,f}^T mu_n >= c_{n,f}."""
    res = np.einsum("nfo,no->nf", G, ref.mu) - c
    tol = _MEAN_RTOL * (1.0 + np.abs(c))
    bad = res < -tol
    if not bad.any():
        return
    p, f = (int(v) for v in np.argwhere(bad)[0])
    points = np.flatnonzero(bad.any(axis=1))
    raise InfeasibleConstraintsError(
        field, f"infeasible for the reference mean at point n={p} (s={_s_text(ref.s[p])}), row "
               f"{f}: g^T mu - c = {res[p, f]:.3g}; {len(points)} point(s) affected",
        points=points, rows=[q * G.shape[1] + g for q, g in np.argwhere(bad)])


def from_demonstrations(demos, ref, *, kind: str = "envelope", margin: float = 0.0,
                        outputs=None, k: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """Constraints g_{n,f}^T eta(s_n) >= c_{n,f} learned from ``demos`` at the reference
    points of ``ref`` (a :class:`~kgrl_drake.kmp.gmm.ReferenceTrajectory`): ``(G (N, F, O),
    c (N, F))`` with F = 2 x len(outputs).

    Args:
        demos: the :class:`~kgrl_drake.kmp.demonstrations.Demonstrations` ``ref`` was
            learned from (for ``"covariance"`` only its output names are used; None is
            accepted there).
        ref: the reference {s_n, mu_n, Sigma_n}; the rows are built at its points.
        kind: ``"envelope"`` (the demonstrations' min/max at s_n, aligned by linear
            interpolation) or ``"covariance"`` (mu_n +- k sigma along the principal axes
            of the GMR covariance); see the module docstring.
        margin: >= 0, added to every half-width, in the outputs' units.
        outputs: which outputs to bound: None (all), indices or output names.
        k: >= 0, the number of standard deviations of the ``"covariance"`` kind.

    The result is always feasible for the reference mean (G_n mu_n >= c_n at every n);
    otherwise :class:`InfeasibleConstraintsError` names the point (field ``margin``).
    """
    if kind not in KINDS:
        raise KmpInputError("kind", f"expected one of {KINDS}, got {kind!r}")
    margin = check_positive("margin", margin, allow_zero=True)
    k = check_positive("k", k, allow_zero=True)
    names = tuple(getattr(demos, "names", ())) if demos is not None else ()
    if demos is not None and demos.n_outputs != ref.n_outputs:
        raise ShapeError("demos", f"{demos.n_outputs} outputs, the reference has "
                                  f"{ref.n_outputs}")
    idx = _output_indices(outputs, ref.n_outputs, names)
    if kind == "envelope":
        if demos is None:
            raise KmpInputError("demos", "the envelope kind needs the demonstrations")
        G, c, lo, hi = _envelope_rows(demos, ref, idx, margin)
        _raise_if_mean_outside(ref, idx, lo, hi, margin)
    else:
        G, c = _covariance_rows(ref, idx, k, margin)
    _check_mean_feasible(ref, G, c)
    return G, c


def _raise_if_mean_outside(ref, idx, lo, hi, margin) -> None:
    """The envelope's own message: which point, which output, which margin would do."""
    mu = ref.mu[:, idx]
    below = lo[:, idx] - margin - mu
    above = mu - hi[:, idx] - margin
    tol = _MEAN_RTOL * (1.0 + np.abs(mu))
    out = np.maximum(below, above)
    bad = out > tol
    if not bad.any():
        return
    p, r = (int(v) for v in np.argwhere(bad)[0])
    j = int(idx[r])
    side = "below" if below[p, r] > tol[p, r] else "above"
    points = np.flatnonzero(bad.any(axis=1))
    need = _ceil_3(float(np.maximum(lo[:, idx] - mu, mu - hi[:, idx]).max()))
    rows = [q * 2 * len(idx) + 2 * rr + (0 if below[q, rr] > tol[q, rr] else 1)
            for q, rr in np.argwhere(bad)]
    raise InfeasibleConstraintsError(
        "margin", f"infeasible for the reference mean at point n={p} (s={_s_text(ref.s[p])}): "
                  f"mu[{p}, {j}]={ref.mu[p, j]:.6g} is {side} the demonstrations' range "
                  f"[{lo[p, j]:.6g}, {hi[p, j]:.6g}] by more than margin={margin:g}; "
                  f"{len(points)} point(s) affected, margin >= {need:.3g} includes the mean "
                  f"everywhere",
        points=points, rows=rows)


def _ceil_3(x: float) -> float:
    """x rounded *up* to 3 significant digits (a margin that is quoted must suffice)."""
    if x <= 0:
        return 0.0
    e = 10.0 ** (np.floor(np.log10(x)) - 2)
    return float(np.ceil(x / e) * e)


def _s_text(s_n) -> str:
    """An input s_n for a message: ``0.31``, or ``[0.1, 2]`` for a vector input."""
    s_n = np.atleast_1d(np.asarray(s_n, dtype=float))
    return f"{s_n[0]:g}" if s_n.size == 1 else "[" + ", ".join(f"{v:g}" for v in s_n) + "]"


def peak_speed(demos) -> np.ndarray:
    """The demonstrations' peak speed per output, max over m and n of |d eta_{m,j}/ds|
    (O,), the derivative taken by central differences along each demonstration's own
    inputs (``np.gradient``; one-sided at its ends). Scalar inputs only."""
    d_s = _scalar_inputs(demos, "a speed d eta/ds needs")
    eta = np.asarray(demos.eta, dtype=float)
    speed = np.stack([np.abs(np.gradient(eta[m], d_s[m], axis=0)).max(axis=0)
                      for m in range(d_s.shape[0])])
    return speed.max(axis=0)


def speed_limit_rows(demos, fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """Derivative rows g_v^T eta_dot >= c_v for |d eta_j/ds| <= fraction * v_peak_j on
    every output j (:func:`peak_speed`), shared by all reference points: ``(G_v (2 O, O),
    c_v (2 O,))``, per output its lower then its upper bound (rows -v_j <= eta_dot_j and
    eta_dot_j <= v_j). ``fraction`` in (0, 1]. With s = t this is a per-axis speed limit in
    the outputs' units per second."""
    try:
        fraction = float(fraction)
    except (TypeError, ValueError):
        raise ShapeError("fraction", f"expected a number in (0, 1], got {fraction!r}") from None
    if not (np.isfinite(fraction) and 0.0 < fraction <= 1.0):
        raise ShapeError("fraction", f"must be in (0, 1], got {fraction:g}")
    v = fraction * peak_speed(demos)
    if not np.all(v > 0):
        j = int(np.flatnonzero(~(v > 0))[0])
        raise ShapeError("demos", f"output {j} never moves in the demonstrations (peak speed "
                                  f"0): no speed limit can be a fraction of it")
    o = len(v)
    G_v = np.zeros((2 * o, o))
    G_v[0::2] = np.eye(o)
    G_v[1::2] = -np.eye(o)
    c_v = np.repeat(-v, 2)
    return G_v, c_v
