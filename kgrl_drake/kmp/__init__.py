"""Pure LC-NS-KMP math: demonstrations, GMM/GMR, KMP family, receding-horizon stepper.

Paper (Padalkar et al., KGRL, RA-L 2025, Sec. III) -> code:

=====================  ===============================================================
paper                  here
=====================  ===============================================================
s_n, mu^_n, Sigma^_n   ``s`` (N,), ``mu`` (N, O), ``sigma`` (N, O, O)
s*                     ``s_query`` (Q,)
k(s_i, s_j), l         ``kernel`` (default ``SquaredExponential(l)``), ``l``
lambda, beta, gamma    ``lam``, ``beta``, ``lam + beta``
g_{n,f}, c_{n,f}       ``G[n, f]`` (O,), ``c[n, f]``: g^T eta(s_n) >= c
xi, s^                 ``xi`` (M, O), ``s_xi`` (M,)
alpha                  ``LcNsKmp.alpha_`` / ``StepResult.alpha`` (N F,), point-major
h                      ``RecedingHorizonStepper(horizon=h)``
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
