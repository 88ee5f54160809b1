"""Errors raised by :mod:`kgrl_drake.kmp`. All are ``ValueError`` subclasses (bad input),
except :class:`QpSolveError`, which reports a solver that failed on a feasible problem.

The solver errors (:class:`NnqpError` and subclasses) are raised by
:func:`kgrl_drake.kmp.active_set.solve_nnqp` and caught by the QP layer.

Every input error carries ``field``: the name of the argument that is wrong.
"""
from __future__ import annotations


class KmpInputError(ValueError):
    """Bad input to a KMP function; ``field`` names the offending argument."""

    def __init__(self, field: str, message: str):
        super().__init__(f"{field}: {message}")
        self.field = field
        self.reason = message  # the message without the field, for argparse's own prefix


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


class RepeatedInputError(KmpInputError):
    """Two vector reference inputs ``s`` (N, I) are equal."""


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


class DemonstrationsFileError(KmpInputError):
    """A demonstrations file cannot be read. ``field`` is the file; the message says what
    is wrong with it (for a CSV cell: its row and column)."""


class QpSolveError(RuntimeError):
    """No verified solution of the dual QP (Eq. 16) and no certificate of infeasibility.

    ``min_residual`` is the worst constraint value g^T eta - c of the best answer found
    (negative: violated), ``status`` the solvers' statuses.
    """

    def __init__(self, message: str, min_residual: float = float("nan"), status: str = ""):
        super().__init__(message)
        self.min_residual = float(min_residual)
        self.status = status


class NnqpError(Exception):
    """Base class of the errors raised by :func:`kgrl_drake.kmp.active_set.solve_nnqp`."""


class NnqpNotConvergedError(NnqpError, RuntimeError):
    """No KKT point within ``max_iter`` subproblem solves, or the final KKT check failed.

    ``alpha`` is the best iterate (feasible: alpha >= 0), ``active`` its support,
    ``residual`` its natural KKT residual and ``iterations`` the solves used.
    """

    def __init__(self, message: str, alpha, residual: float, iterations: int):
        super().__init__(message)
        self.alpha = alpha
        self.active = alpha > 0
        self.residual = residual
        self.iterations = iterations


class NnqpInfeasibleError(NnqpError, ValueError):
    """The dual is unbounded below, so the primal constraints are infeasible.

    ``rows`` are the constraint rows (flat index n*F + f in the LC-NS-KMP layout) of the
    certificate: a ray d >= 0 with Q d = 0 and q^T d < 0, given as ``ray`` (length n).
    """

    def __init__(self, message: str, rows, ray):
        super().__init__(message)
        self.rows = tuple(int(r) for r in rows)
        self.ray = ray
