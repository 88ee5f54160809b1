"""Pure LC-NS-KMP math: demonstrations, GMM/GMR, KMP family, receding-horizon stepper.

Paper (Padalkar et al., KGRL, RA-L 2025, Sec. III) -> code:

=====================  ===============================================================
paper                  here
=====================  ===============================================================
s_n, mu^_n, Sigma^_n   ``s`` (N,) or (N, I) (vector inputs), ``mu`` (N, O), ``sigma`` (N, O, O)
s*                     ``s_query`` (Q,) or (Q, I)
k(s_i, s_j), l         ``kernel`` (default ``SquaredExponential(l)``: exp(-l ||a - b||^2)),
                       ``l`` (a number, or (I,) per input dimension)
lambda, beta, gamma    ``lam``, ``beta``, ``lam + beta``
g_{n,f}, c_{n,f}       ``G[n, f]`` (O,), ``c[n, f]``: g^T eta(s_n) >= c
g_v, c_v               ``G_v[n, f]`` (O,), ``c_v[n, f]``: g_v^T eta_dot(s_n) >= c_v
                       (``LcNsKmp``; eta_dot from ``predict_with_derivative``)
xi, s^                 ``xi`` (M, O), ``s_xi`` (M,) or (M, I)
alpha                  ``LcNsKmp.alpha_`` / ``StepResult.alpha`` (N F,), point-major;
                       with derivative rows [alpha_p (N F); alpha_v (N F_v)]
h                      ``RecedingHorizonStepper(horizon=h)``; state-driven:
                       ``window="nearest"``/``"order"``, ``step_at(x, xi)``
Eq. (15)/(17)          ``LcNsKmp.predict`` / ``RecedingHorizonStepper.step``
Eq. (16)               :mod:`kgrl_drake.kmp.qp` (the dual QP, minimisation form)
=====================  ===============================================================

The paper's Eq. (15) prints A = (K + lambda Sigma)^{-1}; the checked form is
A = (K + gamma Sigma)^{-1} (derivation and check: ``docs/lc-ns-kmp.md``).
"""
from kgrl_drake.kmp.demonstrations import Demonstrations
from kgrl_drake.kmp.errors import (DemonstrationsFileError, InfeasibleConstraintsError,
                                   KmpInputError, NonFiniteError, NonIncreasingInputError,
                                   NonPsdCovarianceError, QpSolveError, RepeatedInputError,
                                   ShapeError, XiSizeError)
from kgrl_drake.kmp.gmm import GMM, ReferenceTrajectory, fit_gmm, gmr, responsibilities
from kgrl_drake.kmp.kernels import SquaredExponential, block_kernel
from kgrl_drake.kmp.lcns import LcNsKmp, lcns_kmp_predict
from kgrl_drake.kmp.qp import NonNegativeQp
from kgrl_drake.kmp.stepper import RecedingHorizonStepper, StepResult

__all__ = [
    "Demonstrations", "GMM", "fit_gmm", "gmr", "responsibilities", "ReferenceTrajectory",
    "SquaredExponential", "block_kernel", "LcNsKmp", "lcns_kmp_predict", "NonNegativeQp",
    "RecedingHorizonStepper", "StepResult", "KmpInputError", "ShapeError", "NonFiniteError",
    "NonPsdCovarianceError", "NonIncreasingInputError", "XiSizeError",
    "InfeasibleConstraintsError", "QpSolveError", "DemonstrationsFileError",
    "RepeatedInputError",
]
