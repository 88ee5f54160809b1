"""Dense linear algebra shared by the KMP modules: block-diagonal helpers and one SPD
factorisation of K + gamma Sigma (paper Eq. 15's A = (K + gamma Sigma)^{-1})."""
from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from kgrl_drake.kmp.errors import ShapeError

# Relative diagonal jitters tried when K + gamma Sigma is numerically indefinite (a kernel
# matrix of close inputs has rounding eigenvalues ~ -N eps). Adding d I is a white-noise
# kernel term of that size: every quantity is then built from the same factor, so the
# outputs stay consistent with the constraints they are checked against.
_JITTERS = (0.0, 1e-14, 1e-13, 1e-12, 1e-11, 1e-10)


class SpdFactor:
    """Lower Cholesky factor L L^T = M of a symmetric positive definite M (jittered if M is
    indefinite at rounding level); ``field`` names the input blamed when it is not."""

    def __init__(self, M: np.ndarray, field: str = "sigma"):
        # M is symmetric by construction (a kernel matrix plus a block-diagonal of
        # covariances); LAPACK reads its lower triangle only.
        scale = float(np.abs(M.diagonal()).max(initial=0.0)) or 1.0
        for jitter in _JITTERS:
            try:
                Mj = M + (jitter * scale) * np.eye(len(M)) if jitter else M
                self.L = sla.cholesky(Mj, lower=True, check_finite=False)
                self.jitter = jitter * scale
                return
            except np.linalg.LinAlgError:
                continue
        raise ShapeError(field, "K + gamma*Sigma is not positive definite; give positive "
                                "semi-definite covariances or a larger lam")

    def solve(self, b: np.ndarray) -> np.ndarray:
        """M^{-1} b."""
        return sla.cho_solve((self.L, True), b, check_finite=False)

    def half_solve(self, b: np.ndarray) -> np.ndarray:
        """L^{-1} b, so that x^T M^{-1} y = (L^{-1} x)^T (L^{-1} y)."""
        return sla.solve_triangular(self.L, b, lower=True, check_finite=False)

    def half_solve_t(self, b: np.ndarray) -> np.ndarray:
        """L^{-T} b, so that M^{-1} b = L^{-T} (L^{-1} b)."""
        return sla.solve_triangular(self.L, b, lower=True, trans=1, check_finite=False)


def blockdiag_apply(blocks: np.ndarray, x: np.ndarray) -> np.ndarray:
    """blockdiag(blocks) @ x for blocks (N, a, b) and x (N b,) or (N b, k)."""
    n, a, b = blocks.shape
    if x.ndim == 1:
        return np.einsum("nij,nj->ni", blocks, x.reshape(n, b)).reshape(n * a)
    k = x.shape[1]
    return np.einsum("nij,njk->nik", blocks, x.reshape(n, b, k)).reshape(n * a, k)


def blockdiag(blocks: np.ndarray) -> np.ndarray:
    """Dense blockdiag of equally sized blocks (N, a, b) -> (N a, N b)."""
    blocks = np.asarray(blocks, float)
    n, a, b = blocks.shape
    out = np.zeros((n, a, n, b))
    idx = np.arange(n)
    out[idx, :, idx, :] = blocks
    return out.reshape(n * a, n * b)


def Gt_apply(G: np.ndarray, x: np.ndarray) -> np.ndarray:
    """G_bar^T x with G_bar = blockdiag(G_n^T) (ND x NF, rows of alpha n*F + f): x (ND,)
    -> (NF,), or (ND, k) -> (NF, k)."""
    N, F, D = G.shape
    if x.ndim == 1:
        return np.einsum("nfd,nd->nf", G, x.reshape(N, D)).reshape(N * F)
    return np.einsum("nfd,ndk->nfk", G, x.reshape(N, D, -1)).reshape(N * F, -1)


def psd_part(M: np.ndarray) -> np.ndarray:
    """The nearest symmetric positive semi-definite matrix to M (Frobenius norm): the
    symmetric part with its negative eigenvalues set to zero."""
    w, V = np.linalg.eigh(0.5 * (M + M.T))
    Vp = V * np.sqrt(np.maximum(w, 0.0))
    return Vp @ Vp.T


def pivoted_cholesky(k: np.ndarray, rtol: float, max_rank: int) -> np.ndarray | None:
    """Low-rank factor V (N, r) with k ~ V V^T for a symmetric positive semi-definite k:
    greedy diagonal pivoting, stopped once every remaining diagonal entry of k - V V^T is
    at most ``rtol`` times the largest diagonal of k (then |k - V V^T| <= that bound
    entrywise). None when that needs more than ``max_rank`` columns."""
    N = k.shape[0]
    d = np.array(k.diagonal(), dtype=float)
    stop = rtol * float(d.max(initial=0.0))
    V = np.zeros((N, min(max_rank, N)))
    for j in range(min(max_rank, N) + 1):
        p = int(d.argmax())
        if d[p] <= stop:
            return V[:, :j]
        if j == V.shape[1]:
            return None
        col = k[:, p] - V[:, :j] @ V[p, :j]
        V[:, j] = col / np.sqrt(d[p])
        d -= V[:, j] ** 2
        d[p] = 0.0
    return None

