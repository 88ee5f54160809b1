"""``LcNsKmpSystem``: the receding-horizon LC-NS-KMP policy (paper Algorithm 1, steps 8-13)
as a Drake LeafSystem.

Paper → code:

- ξ (null-space action from the RL policy π(ξ|q))  → input port ``xi`` (size O, or 2 O with
  velocity outputs)
- E[η(s_n)] of Eq. 17, applied to the robot (step 13) → output port ``command``
- with derivative rows g_vᵀη̇ ≥ c_v in the stepper (``G_v``): d E[η]/ds at s_n, the slope
  of the prediction whose value is the command → output port ``command_rate`` (with
  s = t, the commanded velocity)
- n (current reference index, s_n = t_n in the time-driven case) → discrete state ``step``
- α, the dual QP of Eq. 16 → solved inside ``RecedingHorizonStepper.step`` (kgrl_drake.kmp)

Timing. A periodic discrete update at the policy period does one solve per period: at
t_k = k·period it reads ξ, computes the command for reference index n, stores it and
n + 1 in the Context. ``command``, ``command_rate`` and ``status`` read the state only
(no direct feedthrough), so this system never forms an algebraic loop and costs one QP per period,
however often its outputs are evaluated.

KMP input. By default the KMP is time-driven (s = t, the paper's choice for both tasks):
the index advances by one per period and saturates at the last reference point. For a
KMP whose input is not time, pass ``phase_of_state`` (a function of the measured state
returning s) and ``measured_state_size``: the system then declares an input port
``measured_state`` and, at each update, uses the reference index whose s_n is nearest to
``phase_of_state(measured_state)`` (a number, or an (I,) vector for a stepper over vector
inputs s (N, I): a state-driven KMP, see ``RecedingHorizonStepper.nearest``).

Step bound. With a stepper built with ``max_step`` (|η_j(s_n) − p_j| ≤ max_step_j, p the
command executed last), each update passes the held command (the Context's ``command``
state) as ``previous_command``, and the run-time check also requires the new command to
be within ``max_step`` of it (+ ``constraint_tol``). The held command is what the robot
received at the previous update, so consecutive values of ``command`` never differ by
more than ``max_step``: with s = t, max_step = v · period bounds the finite-difference
speed of the executed commands by v. A failed step holds the command, a change of 0.

Null-space target. ξ is a desired output at s_n (Eq. 15's ξ = Φ̂ᵀμ̂_w). With
``xi_offset`` (N, xi_size), the input is read relative to it: ξ_n = xi_offset[n] + input.
Passing the reference means (``xi_offset=mu``) makes a zero input reproduce the LfD mean
(the "LfD alone" policy) instead of pulling the prediction towards ξ = 0.

Failure path. If the QP fails (``StepResult.solved`` False, a solver exception, a
non-finite measured state or command, or a command that violates the point's constraints g_nᵀη ≥ c_n by more
than ``constraint_tol``; with derivative rows also a missing or non-finite derivative,
or one that violates g_v,nᵀη̇ ≥ c_v,n by more than ``constraint_tol``; with a step bound a
command farther than max_step + ``constraint_tol`` from the held one), the system does
*not* output the new command: it holds the last safe command (and its ``command_rate``,
so the two always come from one verified solution) and reports it on ``status`` =
[qp_solved, qp_failed_holding_last_safe, n_active_constraints] = [0, 1, n_active].

The default Context starts at index 0 holding the zero-input command at s_0, so a
Simulator reset (a fresh or reset Context) restarts the trajectory.

State. Everything that changes during a simulation (n, the held command and its rate, the
status) is in the Context. The stepper keeps only what is a function of the reference:
each window's matrices, built the first time the window is used (and switched for good to
the robust form once rounding breaks the fast one, which changes only the rounding), and
its QP programs, whose cost is rewritten at every solve. No warm start is carried between
updates, so the commands of two Contexts, or of two systems on one stepper, do not depend
on each other.
"""
from __future__ import annotations

from typing import Callable

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from kgrl_drake.kmp.qp import ACCEPT_TOL, check_solver

#: Layout of the ``status`` output.
STATUS_FIELDS = ("qp_solved", "qp_failed_holding_last_safe", "n_active_constraints")


class LcNsKmpSystem(LeafSystem):
    """Receding-horizon LC-NS-KMP (Eq. 15-17, Algorithm 1) at a fixed policy period.

    Args:
        stepper: a fitted ``kgrl_drake.kmp.RecedingHorizonStepper`` (reference trajectory,
            horizon h, constraints G/c, λ, β, kernel). ``step(n, xi)`` must be pure in n.
        period: policy period in seconds; update k happens at t = k·period.
        phase_of_state / measured_state_size: see the module docstring (not time-driven).
        constraint_tol: tolerance of the run-time check of g_nᵀ command ≥ c_n (default the
            stepper's own, 1e-7).
        solver: the dual QP solver (Eq. 16): ``"osqp"`` (Drake ``MathematicalProgram`` +
            OSQP, the design's default), ``"clarabel"`` or ``"active-set"``; None keeps the
            stepper's. The answers agree to 1e-7; only the time per step differs.
    """

    def __init__(self, stepper, period: float, *, phase_of_state: Callable | None = None,
                 measured_state_size: int | None = None, constraint_tol: float = ACCEPT_TOL,
                 xi_offset=None, solver: str | None = "osqp"):
        super().__init__()
        if not (isinstance(period, (int, float)) and np.isfinite(period) and period > 0):
            raise ValueError(f"period: must be a positive number of seconds, got {period!r}")
        for attr in ("step", "n_steps", "output_size", "xi_size"):
            if not hasattr(stepper, attr):
                raise TypeError(f"stepper: needs a RecedingHorizonStepper-like object with "
                                f"{attr!r}, got {type(stepper).__name__}")
        if (phase_of_state is None) != (measured_state_size is None):
            raise ValueError("phase_of_state and measured_state_size: give both or neither")
        if solver is not None and getattr(stepper, "solver", solver) != check_solver(solver):
            if not hasattr(stepper, "with_solver"):
                raise ValueError(f"solver: the stepper {type(stepper).__name__} cannot switch "
                                 f"to {solver!r} (no with_solver)")
            stepper = stepper.with_solver(solver)
        self._stepper = stepper
        self._period = float(period)
        self._phase_of_state = phase_of_state
        self._tol = float(constraint_tol)
        self._G = getattr(stepper, "G", None)
        self._c = getattr(stepper, "c", None)
        self._G_v = getattr(stepper, "G_v", None)
        self._c_v = getattr(stepper, "c_v", None)
        max_step = getattr(stepper, "max_step", None)
        self._max_step = None if max_step is None else np.asarray(max_step, float)
        self._s_ref = np.asarray(getattr(stepper, "s", np.arange(stepper.n_steps)), float)
        n_xi = int(stepper.xi_size)
        if xi_offset is None:
            self._xi_offset = np.zeros((stepper.n_steps, n_xi))
        else:
            self._xi_offset = np.asarray(xi_offset, dtype=float)
            if self._xi_offset.shape != (stepper.n_steps, n_xi):
                raise ValueError(f"xi_offset: expected shape {(stepper.n_steps, n_xi)}, got "
                                 f"{self._xi_offset.shape}")
            if not np.all(np.isfinite(self._xi_offset)):
                raise ValueError("xi_offset: must be finite")

        self._xi_port = self.DeclareVectorInputPort("xi", n_xi)
        self._measured_port = None
        if phase_of_state is not None:
            if int(measured_state_size) != measured_state_size or measured_state_size < 1:
                raise ValueError(f"measured_state_size: must be a positive int, "
                                 f"got {measured_state_size!r}")
            self._measured_port = self.DeclareVectorInputPort("measured_state",
                                                              int(measured_state_size))

        first = stepper.step(0, self._xi_offset[0])
        cmd0 = np.asarray(first.command, float)
        dot0 = self._rate(first)
        if not first.solved or not self._is_safe(0, cmd0, dot0):
            raise ValueError("stepper: the command at s_0 for a zero input is not a "
                             "verified solution; cannot initialise the system")
        self._step_index = self.DeclareDiscreteState(BasicVector([0.0]))
        self._command_index = self.DeclareDiscreteState(cmd0)
        self._status_index = self.DeclareDiscreteState(
            np.array([1.0, 0.0, float(first.n_active)]))
        self._rate_index = None
        if self._G_v is not None:
            self._rate_index = self.DeclareDiscreteState(dot0)
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._update)
        self.DeclareStateOutputPort("command", self._command_index)
        self.DeclareStateOutputPort("status", self._status_index)
        if self._rate_index is not None:
            self.DeclareStateOutputPort("command_rate", self._rate_index)

    # ---- accessors ------------------------------------------------------------------
    @property
    def stepper(self):
        return self._stepper

    @property
    def period(self) -> float:
        return self._period

    def get_xi_input_port(self):
        return self._xi_port

    def get_measured_state_input_port(self):
        if self._measured_port is None:
            raise RuntimeError("measured_state: this LcNsKmpSystem is time-driven; build it "
                               "with phase_of_state and measured_state_size")
        return self._measured_port

    def get_command_output_port(self):
        return self.GetOutputPort("command")

    def get_status_output_port(self):
        return self.GetOutputPort("status")

    @property
    def max_step(self) -> np.ndarray | None:
        """The stepper's bound on the change of ``command`` per update (None: none)."""
        return self._max_step

    @property
    def has_command_rate(self) -> bool:
        """Whether the stepper has derivative rows, so the system outputs ``command_rate``."""
        return self._rate_index is not None

    def get_command_rate_output_port(self):
        if self._rate_index is None:
            raise RuntimeError("command_rate: this LcNsKmpSystem's stepper has no derivative "
                               "rows (G_v); build the stepper with G_v and c_v")
        return self.GetOutputPort("command_rate")

    # ---- the update -----------------------------------------------------------------
    def _rate(self, result) -> np.ndarray | None:
        """The result's d eta/ds when the stepper has derivative rows (else None)."""
        if self._G_v is None or result.command_dot is None:
            return None
        return np.asarray(result.command_dot, float)

    def _is_safe(self, n: int, cmd: np.ndarray, dot: np.ndarray | None = None,
                 previous: np.ndarray | None = None) -> bool:
        if not np.all(np.isfinite(cmd)):
            return False
        if previous is not None and not np.all(np.abs(cmd - previous) <=
                                               self._max_step + self._tol):
            return False
        if self._G_v is not None:
            if dot is None or not np.all(np.isfinite(dot)):
                return False
            g, c = np.asarray(self._G_v[n]), np.asarray(self._c_v[n])
            if not np.all(g @ dot >= c - self._tol):
                return False
        if self._G is None:
            return True
        g, c = np.asarray(self._G[n]), np.asarray(self._c[n])
        return bool(np.all(g @ cmd[: g.shape[1]] >= c - self._tol))

    def _index(self, context, stored: int) -> int:
        if self._measured_port is None:
            return min(stored, self._stepper.n_steps - 1)
        phase = self._phase_of_state(self._measured_port.Eval(context))
        if hasattr(self._stepper, "nearest"):      # scalar or vector inputs (N, I)
            return self._stepper.nearest(np.asarray(phase, float))
        return int(np.argmin(np.abs(self._s_ref - float(phase))))

    def _update(self, context, discrete_state):
        stored = int(round(context.get_discrete_state(self._step_index).GetAtIndex(0)))
        solved, n_active, cmd, dot = False, 0, None, None
        previous = None
        if self._max_step is not None:  # the command executed last, held in the Context
            previous = context.get_discrete_state(self._command_index).CopyToVector()
        try:
            # Inside the try: a non-finite measured state fails this step (hold and flag)
            # like a failed QP does, instead of aborting the simulation.
            n = self._index(context, stored)
            xi = self._xi_offset[n] + self._xi_port.Eval(context)
            if previous is None:
                result = self._stepper.step(n, xi)
            else:
                result = self._stepper.step(n, xi, previous_command=previous)
            cmd = np.asarray(result.command, float)
            dot = self._rate(result)
            n_active = int(result.n_active)
            solved = bool(result.solved) and self._is_safe(n, cmd, dot, previous)
        except (RuntimeError, ValueError, ArithmeticError):
            solved = False
        discrete_state.get_mutable_vector(self._step_index).SetAtIndex(0, float(stored + 1))
        if solved:
            discrete_state.get_mutable_vector(self._command_index).SetFromVector(cmd)
            if self._rate_index is not None:
                discrete_state.get_mutable_vector(self._rate_index).SetFromVector(dot)
            status = (1.0, 0.0, float(n_active))
        else:  # hold the last safe command (already in the state) and flag it
            status = (0.0, 1.0, float(n_active))
        discrete_state.get_mutable_vector(self._status_index).SetFromVector(np.array(status))
