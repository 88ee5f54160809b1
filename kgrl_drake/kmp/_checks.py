"""Input validation shared by the KMP modules. Each check names the offending field."""
from __future__ import annotations

import math

import numpy as np

from kgrl_drake.kmp.errors import (NonFiniteError, NonIncreasingInputError,
                                   NonPsdCovarianceError, RepeatedInputError, ShapeError)

# Relative tolerance for symmetry / negative eigenvalues of a covariance.
PSD_RTOL = 1e-9


def as_float_array(name: str, value, ndim: int | tuple[int, ...]) -> np.ndarray:
    # None became a NaN array ("non-finite value"), and a complex array lost its imaginary
    # part with only numpy's warning.
    if value is None:
        raise ShapeError(name, "expected an array, got None")
    try:
        complex_values = np.iscomplexobj(value)  # converts: a ragged list raises here
        arr = None if complex_values else np.asarray(value, dtype=float)
    except (TypeError, ValueError) as err:
        raise ShapeError(name, f"cannot be converted to a float array ({err})") from None
    if complex_values:
        raise ShapeError(name, "expected real numbers, got complex values")
    dims = (ndim,) if isinstance(ndim, int) else ndim
    if arr.ndim not in dims:
        want = " or ".join(f"{d}-D" for d in dims)
        raise ShapeError(name, f"expected a {want} array, got shape {arr.shape}")
    check_finite(name, arr)
    return arr


def check_finite(name: str, arr: np.ndarray) -> None:
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise NonFiniteError(name, f"non-finite value at index {tuple(int(i) for i in bad)}")


def check_increasing(name: str, s: np.ndarray) -> None:
    steps = np.diff(s)
    if np.any(steps <= 0):
        n = int(np.argwhere(steps <= 0)[0, 0])
        raise NonIncreasingInputError(
            name, f"must be strictly increasing; {name}[{n + 1}]={s[n + 1]:g} <= "
                  f"{name}[{n}]={s[n]:g}")


def check_shape(name: str, arr: np.ndarray, shape: tuple) -> None:
    """``shape`` may hold None for a free size."""
    ok = arr.ndim == len(shape) and all(w is None or w == g for w, g in zip(shape, arr.shape))
    if not ok:
        want = "(" + ", ".join("?" if w is None else str(w) for w in shape) + ")"
        raise ShapeError(name, f"expected shape {want}, got {arr.shape}")


def check_covariances(name: str, sigma: np.ndarray) -> None:
    """Each sigma[n] symmetric positive semi-definite (to PSD_RTOL of its scale)."""
    scale = np.maximum(np.abs(sigma).reshape(len(sigma), -1).max(axis=1), 1e-300)
    asym = np.abs(sigma - np.swapaxes(sigma, 1, 2)).reshape(len(sigma), -1).max(axis=1)
    bad = np.flatnonzero(asym > PSD_RTOL * scale + 1e-15)
    if bad.size:
        n = int(bad[0])
        raise NonPsdCovarianceError(
            name, f"covariance at n={n} is not symmetric (max |S - S^T| = {asym[n]:.3g})", n)
    eig_min = np.linalg.eigvalsh(sigma).min(axis=1)
    bad = np.flatnonzero(eig_min < -PSD_RTOL * scale)
    if bad.size:
        n = int(bad[0])
        raise NonPsdCovarianceError(
            name, f"covariance at n={n} is not positive semi-definite (smallest eigenvalue "
                  f"{eig_min[n]:.3g}); {bad.size} point(s) affected: {bad[:10].tolist()}", n)


def check_inputs(name: str, s) -> np.ndarray:
    """Reference inputs: (N,) strictly increasing (time-like), or (N, I) vectors, pairwise
    distinct (a state-driven KMP). Returns the float array, its shape kept."""
    s = as_float_array(name, s, (1, 2))
    if s.shape[0] < 1:
        raise ShapeError(name, "needs at least one reference point")
    if s.ndim == 1:
        check_increasing(name, s)
        return s
    if s.shape[1] < 1:
        raise ShapeError(name, f"expected shape (N, I) with I >= 1, got {s.shape}")
    _, first, counts = np.unique(s, axis=0, return_index=True, return_counts=True)
    if np.any(counts > 1):
        row = s[first[np.argmax(counts > 1)]]
        same = np.flatnonzero(np.all(s == row, axis=1))
        raise RepeatedInputError(name, f"reference inputs must be distinct; rows "
                                       f"{same[:5].tolist()} are all {format_input(row)}")
    return s


def format_input(x) -> str:
    """One input for an error message: ``0.5`` or ``(0.5, 1)``."""
    x = np.asarray(x, float)
    return f"{float(x):g}" if x.ndim == 0 else "(" + ", ".join(f"{v:g}" for v in x) + ")"


def check_points(name: str, value, s_ref: np.ndarray, count: str = "Q") -> np.ndarray:
    """Inputs where something is evaluated (``s_query``, ``s_xi``), in the layout of the
    reference inputs ``s_ref``: (count,) (a scalar is one point) for scalar inputs,
    (count, I) for vector inputs."""
    if s_ref.ndim == 1:
        return as_float_array(name, value, (0, 1)).reshape(-1)
    I = s_ref.shape[1]
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as err:
        raise ShapeError(name, f"cannot be converted to a float array ({err})") from None
    if arr.ndim != 2 or arr.shape[1] != I:
        raise ShapeError(name, f"expected shape ({count}, {I}) for the {I}-D inputs of s, "
                               f"got {arr.shape}")
    check_finite(name, arr)
    return arr


def check_reference(s, mu, sigma, *, names=("s", "mu", "sigma")):
    """Validate a reference trajectory; returns float arrays (s (N,) or (N, I), mu (N,O),
    sigma (N,O,O))."""
    ns, nm, nsig = names
    s = check_inputs(ns, s)
    mu = as_float_array(nm, mu, 2)
    sigma = as_float_array(nsig, sigma, 3)
    n = s.shape[0]
    check_shape(nm, mu, (n, None))
    o = mu.shape[1]
    if o < 1:
        raise ShapeError(nm, "needs at least one output dimension")
    check_shape(nsig, sigma, (n, o, o))
    check_covariances(nsig, sigma)
    return s, mu, sigma


def is_whole(value, least: int = 1) -> bool:
    """``value`` is an integer (an int, or a float with an integral value) >= ``least``;
    NaN, infinities, booleans and strings are not (``int(nan)`` would raise a bare ValueError)."""
    if isinstance(value, (bool, str, bytes)):
        return False
    try:
        as_float = float(value)
    except (TypeError, ValueError):
        return False
    return math.isfinite(as_float) and as_float == int(as_float) and as_float >= least


#: The largest seed numpy, gymnasium and SB3 take (a 32-bit unsigned integer).
MAX_SEED = 2**32 - 1


def check_seed(name: str, seed, *, allow_none: bool = False) -> int | None:
    """``seed`` as an int in [0, MAX_SEED] (or None where allowed). The one seed check of
    the package: the CLI's ``--seed``, the envs' ``reset(seed=...)`` and ``fit_gmm`` use it,
    because numpy's, gymnasium's and sklearn's own errors for -1, "a" or 1.5 name no field."""
    if seed is None and allow_none:
        return None
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) \
            or not 0 <= seed <= MAX_SEED:
        allowed = "None or an integer" if allow_none else "an integer"
        raise ShapeError(name, f"must be {allowed} in [0, {MAX_SEED}], got {seed!r}")
    return int(seed)


def check_positive(name: str, value, *, allow_zero: bool = False) -> float:
    # float(True) is 1.0 and float("2") is 2.0: neither a flag nor a string is a weight.
    if isinstance(value, (bool, np.bool_, str, bytes)):
        raise ShapeError(name, f"expected a number, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ShapeError(name, f"expected a number, got {value!r}") from None
    if not np.isfinite(v):
        raise NonFiniteError(name, f"must be finite, got {v}")
    if v < 0 or (v == 0 and not allow_zero):
        raise ShapeError(name, f"must be {'>= 0' if allow_zero else '> 0'}, got {v:g}")
    return v


def check_constraints(G, c, n: int, o: int):
    """G (N,F,O) or (F,O) shared by all points; c (N,F) or (F,). Returns (N,F,O), (N,F)
    or (None, None). F may be 0."""
    if G is None and c is None:
        return None, None
    if G is None or c is None:
        missing = "G" if G is None else "c"
        raise ShapeError(missing, "G and c must be given together")
    G = as_float_array("G", G, (2, 3))
    c = as_float_array("c", c, (1, 2))
    if G.ndim == 2:
        G = np.broadcast_to(G, (n,) + G.shape)
    if c.ndim == 1:
        c = np.broadcast_to(c, (n,) + c.shape)
    check_shape("G", G, (n, None, o))
    check_shape("c", c, (n, G.shape[1]))
    return unit_rows(G, c)


def unit_rows(G: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each row g^T eta >= c divided by |g| (zero rows kept): the same constraint, with its
    value in the output's own units. The acceptance tolerance (``qp.ACCEPT_TOL``) is
    absolute, so without this rows given as 1e-8 g were held only to 1e-7 / 1e-8 = 10 in
    the output's units. Rows of unit length (the box rows of the tasks) are unchanged to
    the bit."""
    peak = np.abs(G).max(axis=-1, initial=0.0)              # |g| without overflow
    safe = np.where(peak > 0, peak, 1.0)
    norm = np.where(peak > 0, safe * np.linalg.norm(G / safe[..., None], axis=-1), 1.0)
    with np.errstate(over="ignore"):
        c_unit = c / norm
    check_finite("c", c_unit)  # c / |g| beyond 1e308: a bound no finite output meets
    return np.ascontiguousarray(G / norm[..., None]), np.ascontiguousarray(c_unit)
