"""Errors raised by :mod:`kgrl_drake.kmp`. All are ``ValueError`` subclasses (bad input),
except :class:`QpSolveError`, which reports a solver that failed on a feasible problem.

Every error carries ``field``: the name of the argument that is wrong.
"""
from __future__ import annotations


class KmpInputError(ValueError):
    """Bad input to a KMP function; ``field`` names the offending argument."""

    def __init__(self, field: str, message: str):
        super().__init__(f"{field}: {message}")
        self.field = field


class ShapeError(KmpInputError):
    """An array has the wrong number of dimensions or the wrong sizes."""


class NonFiniteError(KmpInputError):
    """An array holds NaN or inf."""


class NonPsdCovarianceError(KmpInputError):
    """A covariance is not symmetric positive semi-definite; ``index`` is the point n."""

    def __init__(self, field: str, message: str, index: int):
        super().__init__(field, message)
        self.index = index


class NonIncreasingInputError(KmpInputError):
    """The reference inputs ``s`` are not strictly increasing."""


class XiSizeError(KmpInputError):
    """The null-space action ``xi`` (or ``s_xi``) has the wrong size."""


class InfeasibleConstraintsError(KmpInputError):
    """The linear constraints g_{n,f}^T eta(s_n) >= c_{n,f} admit no solution.

    ``points`` lists the reference indices n whose own rows are infeasible (empty when the
    rows are only jointly infeasible through the kernel), ``rows`` the flat constraint rows
    n*F + f involved.
    """

    def __init__(self, field: str, message: str, points=(), rows=()):
        super().__init__(field, message)
        self.points = tuple(int(p) for p in points)
        self.rows = tuple(int(r) for r in rows)


class QpSolveError(RuntimeError):
    """The dual QP solver failed although the constraints are feasible."""
