"""GMM over the joint [s, eta] (scikit-learn EM) and Gaussian Mixture Regression.

Paper Sec. III-A: P(s, eta) ~ sum_c p_c N(mu_c, Sigma_c); GMR gives the reference trajectory
T_r = {mu^_n, Sigma^_n} at new inputs. Symbol map: p_c -> ``GMM.weights``,
mu_c -> ``GMM.means``, Sigma_c -> ``GMM.covariances``, mu^_n -> ``ReferenceTrajectory.mu``,
Sigma^_n -> ``ReferenceTrajectory.sigma``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import logsumexp

from kgrl_drake.kmp._checks import (as_float_array, check_inputs, check_reference, check_seed,
                                   check_shape, is_whole)
from kgrl_drake.kmp.errors import ShapeError


@dataclass(frozen=True)
class GMM:
    """Gaussian mixture over the joint vector [s (in_dim), eta (O)]."""

    weights: np.ndarray       # (C,)
    means: np.ndarray         # (C, in_dim + O)
    covariances: np.ndarray   # (C, in_dim + O, in_dim + O)
    in_dim: int = 1
    bic: float | None = None  # BIC of the chosen model (when fitted)

    @property
    def n_components(self) -> int:
        return len(self.weights)

    @property
    def n_outputs(self) -> int:
        return self.means.shape[1] - self.in_dim


def fit_gmm(s, eta, n_components: int | None = None, max_components: int = 10,
            seed: int = 0) -> GMM:
    """Fit a full-covariance GMM to samples ``s`` (P,) or (P, I) and ``eta`` (P, O) with EM
    (``sklearn.mixture.GaussianMixture``, seeded). ``n_components=None`` picks the number
    of components with the lowest BIC over ``1..max_components``."""
    from sklearn.mixture import GaussianMixture

    seed = check_seed("seed", seed)
    s = as_float_array("s", s, (1, 2))
    eta = as_float_array("eta", eta, 2)
    if s.ndim == 1:
        s = s[:, None]
    check_shape("eta", eta, (s.shape[0], None))
    data = np.hstack([s, eta])
    n_samples = data.shape[0]
    if n_components is not None:
        if not is_whole(n_components):
            raise ShapeError("n_components", f"must be a positive int or None, got {n_components!r}")
        if n_components > n_samples:
            raise ShapeError("n_components", f"{n_components} components need at least as many "
                                             f"samples, got {n_samples}")
        candidates = [int(n_components)]
    else:
        if not is_whole(max_components):
            raise ShapeError("max_components", f"must be a positive int, got {max_components!r}")
        candidates = list(range(1, min(int(max_components), n_samples) + 1))
    best, best_bic = None, np.inf
    for k in candidates:
        gm = GaussianMixture(n_components=k, covariance_type="full", random_state=seed,
                             reg_covar=1e-6, n_init=1, max_iter=300, tol=1e-4)
        gm.fit(data)
        bic = gm.bic(data)
        if bic < best_bic:
            best, best_bic = gm, bic
    return GMM(weights=best.weights_.copy(), means=best.means_.copy(),
               covariances=best.covariances_.copy(), in_dim=s.shape[1], bic=float(best_bic))


def _query(gmm: GMM, s_query) -> np.ndarray:
    """Query inputs as (Q, in_dim): (Q,) or (Q, 1) for a scalar input, (Q, I) for I > 1."""
    sq = as_float_array("s_query", s_query, (1, 2))
    if gmm.in_dim == 1 and sq.ndim == 1:
        return sq[:, None]
    if sq.ndim != 2 or sq.shape[1] != gmm.in_dim:
        raise ShapeError("s_query", f"expected shape (Q, {gmm.in_dim}) for a GMM over "
                                    f"{gmm.in_dim}-D inputs, got {sq.shape}")
    return sq


def responsibilities(gmm: GMM, s_query) -> np.ndarray:
    """h_c(s) = p_c N(s | mu_c^s, Sigma_c^ss) / sum_c' (...), computed with log-sum-exp so
    that inputs far from every component keep finite, normalised weights. (Q, C).
    ``s_query`` (Q,) for a scalar input, (Q, I) for a vector input."""
    sq = _query(gmm, s_query)
    i = gmm.in_dim
    log_p = np.empty((sq.shape[0], gmm.n_components))
    for c in range(gmm.n_components):
        m = gmm.means[c, :i]
        S = gmm.covariances[c, :i, :i]
        L = np.linalg.cholesky(S)
        z = np.linalg.solve(L, (sq - m).T)
        log_det = 2.0 * np.log(np.diag(L)).sum()
        log_p[:, c] = (np.log(gmm.weights[c]) - 0.5 * (z * z).sum(axis=0)
                       - 0.5 * (log_det + i * np.log(2 * np.pi)))
    return np.exp(log_p - logsumexp(log_p, axis=1, keepdims=True))


def gmr(gmm: GMM, s_query) -> tuple[np.ndarray, np.ndarray]:
    """Gaussian Mixture Regression at ``s_query`` (Q,), or (Q, I) for a GMM over vector
    inputs: ``(mu (Q, O), sigma (Q, O, O))``, the joint GMM conditioned on the input.

    Per component: mu_c(s) = mu_c^eta + S_c^{eta s} (S_c^{ss})^{-1} (s - mu_c^s),
    S_c = S_c^{eta eta} - S_c^{eta s} (S_c^{ss})^{-1} S_c^{s eta}; mixed with the law of
    total covariance: sigma = sum_c h_c (S_c + mu_c mu_c^T) - mu mu^T.
    """
    if not isinstance(gmm, GMM):
        raise TypeError(f"gmm: expected a GMM (from fit_gmm), got {type(gmm).__name__}")
    sq = _query(gmm, s_query)
    i = gmm.in_dim
    h = responsibilities(gmm, sq)
    o = gmm.n_outputs
    mu = np.zeros((sq.shape[0], o))
    second = np.zeros((sq.shape[0], o, o))
    for c in range(gmm.n_components):
        m_s, m_e = gmm.means[c, :i], gmm.means[c, i:]
        S = gmm.covariances[c]
        gain = np.linalg.solve(S[:i, :i], S[:i, i:]).T          # (O, in_dim)
        mc = m_e + (sq - m_s) @ gain.T                           # (Q, O)
        Sc = S[i:, i:] - gain @ S[:i, i:]
        mu += h[:, c:c + 1] * mc
        second += h[:, c, None, None] * (Sc[None] + mc[:, :, None] * mc[:, None, :])
    sigma = second - mu[:, :, None] * mu[:, None, :]
    sigma = 0.5 * (sigma + np.swapaxes(sigma, 1, 2))
    return mu, sigma


@dataclass(frozen=True)
class ReferenceTrajectory:
    """T_r = {s_n, mu^_n, Sigma^_n}: the KMP's reference, validated on construction.
    ``s`` is (N,) strictly increasing (time) or (N, I) distinct vectors (a state-driven
    KMP)."""

    s: np.ndarray       # (N,) or (N, I)
    mu: np.ndarray      # (N, O)
    sigma: np.ndarray   # (N, O, O)

    def __post_init__(self):
        s, mu, sigma = check_reference(self.s, self.mu, self.sigma)
        for name, arr in (("s", s), ("mu", mu), ("sigma", sigma)):
            arr = arr.copy()
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def n_points(self) -> int:
        return len(self.s)

    @property
    def n_outputs(self) -> int:
        return self.mu.shape[1]

    @property
    def input_dim(self) -> int | None:
        """I for vector inputs (N, I), None for scalar inputs (N,)."""
        return None if self.s.ndim == 1 else self.s.shape[1]

    @classmethod
    def from_gmm(cls, gmm: GMM, s_query) -> "ReferenceTrajectory":
        """GMR of ``gmm`` at ``s_query``: (N,) for a scalar input (kept 1-D), (N, I) for a
        vector input."""
        s_query = check_inputs("s_query", s_query)  # increasing (or distinct), named as given
        mu, sigma = gmr(gmm, s_query)
        return cls(s_query, mu, sigma)

    @classmethod
    def from_demonstrations(cls, demos, n_components: int | None = None, s_query=None,
                            seed: int = 0, max_components: int = 10) -> "ReferenceTrajectory":
        """Fit a GMM to all samples of ``demos`` (a :class:`Demonstrations`) and evaluate GMR
        at ``s_query`` (default: the demonstrations' mean input grid, (N,) or (N, I); for
        vector inputs a chosen set of states is usually the better reference)."""
        if not hasattr(demos, "stacked"):
            raise TypeError(f"demos: expected a Demonstrations, got {type(demos).__name__}")
        s_all, eta_all = demos.stacked()
        gmm = fit_gmm(s_all, eta_all, n_components=n_components,
                      max_components=max_components, seed=seed)
        if s_query is None:
            s_query = demos.s.mean(axis=0)
        return cls.from_gmm(gmm, s_query)
