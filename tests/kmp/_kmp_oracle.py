"""Finite-basis oracle: k = phi^T phi for B Gaussian bumps, and the primal
weight-space LC-NS-KMP QP solved independently (SLSQP for the active set, then an exact KKT
solve on it, verified)."""
from __future__ import annotations

import numpy as np
from scipy.optimize import minimize


class BumpKernel:
    """k(a, b) = sum_b phi_b(a) phi_b(b), phi_b(s) = exp(-||s - c_b||^2 / (2 w^2)).

    Scalar inputs: ``centres`` (B,), inputs (P,). Vector inputs: ``centres`` (B, I),
    inputs (P, I) (one input (I,) is one point)."""

    def __init__(self, centres, width):
        self.c = np.asarray(centres, float)
        self.w = float(width)

    def phi(self, s):
        if self.c.ndim == 2:
            s = np.asarray(s, float).reshape(-1, self.c.shape[1])
            d2 = ((s[:, None, :] - self.c[None]) ** 2).sum(axis=2)
            return np.exp(-d2 / (2 * self.w ** 2))                               # (P, B)
        s = np.atleast_1d(np.asarray(s, float))
        return np.exp(-(s[:, None] - self.c[None]) ** 2 / (2 * self.w ** 2))   # (P, B)

    def dphi(self, s):
        s = np.atleast_1d(np.asarray(s, float))
        return -(s[:, None] - self.c[None]) / self.w ** 2 * self.phi(s)

    def __call__(self, a, b):
        return self.phi(a) @ self.phi(b).T

    def d_a(self, a, b):
        return self.dphi(a) @ self.phi(b).T

    def d_b(self, a, b):
        return self.phi(a) @ self.dphi(b).T

    def d_ab(self, a, b):
        return self.dphi(a) @ self.dphi(b).T


def theta(kernel: BumpKernel, s: float, n_out: int, with_velocity: bool) -> np.ndarray:
    """Theta(s) (B O x D): eta(s) = Theta(s)^T w, w point-major in the basis (b, o)."""
    eye = np.eye(n_out)
    cols = [np.kron(kernel.phi(s).T, eye)]
    if with_velocity:
        cols.append(np.kron(kernel.dphi(s).T, eye))
    return np.hstack(cols)


def _gbar(G):
    N, F, D = G.shape
    out = np.zeros((N * D, N * F))
    for n in range(N):
        out[n * D:(n + 1) * D, n * F:(n + 1) * F] = G[n].T
    return out


def primal_predict(kernel, s, mu, sigma, s_query, *, lam, beta, G=None, c=None, xi=None,
                   s_xi=None, with_velocity=False, G_v=None, c_v=None, derivative=False):
    """Solve the oracle's primal and return Theta(s*)^T w at s_query.

    ``G_v, c_v``: derivative rows g_v^T phi'(s_n)^T w >= c_v (the derivative features of
    a position-only model). ``derivative``: also return phi'(s*)^T w."""
    D = mu.shape[1]
    O = D // 2 if with_velocity else D
    Phi = np.hstack([theta(kernel, sn, O, with_velocity) for sn in s])      # (BO, ND)
    Sinv = np.zeros((len(s) * D, len(s) * D))
    for n in range(len(s)):
        Sinv[n * D:(n + 1) * D, n * D:(n + 1) * D] = np.linalg.inv(sigma[n])
    m = mu.reshape(-1)
    if xi is None:
        w_hat, b = np.zeros(Phi.shape[0]), 0.0
    else:
        Ph = np.hstack([theta(kernel, sx, O, with_velocity) for sx in s_xi])
        w_hat = Ph @ np.linalg.solve(Ph.T @ Ph, np.asarray(xi, float).reshape(-1))
        b = beta
    H = Phi @ Sinv @ Phi.T + (lam + b) * np.eye(Phi.shape[0])
    f = -(Phi @ Sinv @ m + b * w_hat)
    if G is None and G_v is None:
        w = np.linalg.solve(H, -f)
    else:
        rows, rhs = [], []
        if G is not None:
            rows.append(_gbar(G).T @ Phi.T)   # Acon w >= C
            rhs.append(c.reshape(-1))
        if G_v is not None:
            dPhi = np.hstack([np.kron(kernel.dphi(sn).T, np.eye(O)) for sn in s])  # (BO, ND)
            rows.append(_gbar(G_v).T @ dPhi.T)
            rhs.append(c_v.reshape(-1))
        Acon, C = np.vstack(rows), np.concatenate(rhs)
        res = minimize(lambda w: 0.5 * w @ H @ w + f @ w, np.zeros(H.shape[0]),
                       jac=lambda w: H @ w + f, method="SLSQP",
                       constraints=[{"type": "ineq", "fun": lambda w: Acon @ w - C,
                                     "jac": lambda w: Acon}],
                       options={"ftol": 1e-14, "maxiter": 1000})
        act = np.flatnonzero(Acon @ res.x - C < 1e-6)
        # Exact KKT on the active set: [H -A^T; A 0] [w; nu] = [-f; C].
        nb = H.shape[0]
        Aa = Acon[act]
        kkt = np.block([[H, -Aa.T], [Aa, np.zeros((len(act), len(act)))]])
        sol = np.linalg.lstsq(kkt, np.concatenate([-f, C[act]]), rcond=None)[0]
        w, nu = sol[:nb], sol[nb:]
        assert np.all(nu >= -1e-8), f"oracle: active set from SLSQP is not optimal (nu={nu.min()})"
        assert np.all(Acon @ w - C >= -1e-8), "oracle: KKT solution infeasible"
    sq_all = np.atleast_1d(np.asarray(s_query, float))
    out = np.vstack([theta(kernel, sq, O, with_velocity).T @ w for sq in sq_all])
    if not derivative:
        return out
    dout = np.vstack([np.kron(kernel.dphi(sq).T, np.eye(O)).T @ w for sq in sq_all])
    return out, dout
