"""LeafSystems of the narrow-passage world: the residual command source and the monitor
(reward Eq. 18-20, termination, collision and constraint counting, observations).

Timing convention (shared with :class:`~kgrl_drake.systems.LcNsKmpSystem`): env step k
spans [t_k, t_{k+1}], t_k = k·period. At t_k the command systems latch action k in a
periodic discrete update; the plant then runs ``period / time_step`` steps. The monitor's
outputs evaluate step k from the plant state at t_{k+1} and the monitor's state (committed
at t_k); its periodic update at t_{k+1} commits exactly those values. So the env reads
step k's reward and counts right after ``AdvanceTo(t_{k+1})``, and every count lives in
the Context (a Simulator reset restarts them).
"""
from __future__ import annotations

import numpy as np
from pydrake.common.value import Value
from pydrake.geometry import QueryObject
from pydrake.systems.framework import LeafSystem

from .reward import action_cost, obstacle_cost, obstacle_distance, terminal_reward
from .safety import inflated_boxes, project_to_safe

#: Layout of the monitor's ``info`` output (the gym adapter turns it into the info dict).
INFO_FIELDS = ("is_success", "terminated", "collisions", "constraint_violations", "r_a",
               "r_o", "r_T", "blocked_steps", "obstacle_distance", "wall_contact")
INFO_TYPES = {"is_success": bool, "terminated": bool, "collisions": int,
              "constraint_violations": int, "r_a": float, "r_o": float, "r_T": float,
              "blocked_steps": int, "obstacle_distance": float, "wall_contact": bool}
#: Layout of the ``observations`` output.
OBSERVATION_FIELDS = ("t_normalised", "x", "y")

# monitor state layout
_COLL, _VIOL, _BLOCK, _CONTACT, _SUCCESS, _PX, _PY = range(7)


class ResidualCommand(LeafSystem):
    """Residual RL command p̂_t = p_t^kmp + Δp_t (paper Sec. IV-A), optionally through the
    active-constraint safety filter (safe residual RL, Fig. 4b).

    Input ``actions`` (2) in [-1, 1]; Δp = ``scale`` · actions (per axis). Input
    ``robot_state`` (4: x, y, vx, vy) is used by the predictive safety filter. Output
    ``command`` (2), read from the discrete state latched at each policy period.
    """

    def __init__(self, p_kmp: np.ndarray, period: float, scale: float, *, safety=None):
        super().__init__()
        p_kmp = np.asarray(p_kmp, dtype=float)
        if p_kmp.ndim != 2 or p_kmp.shape[1] != 2:
            raise ValueError(f"p_kmp: expected shape (N, 2), got {p_kmp.shape}")
        if not scale > 0:
            raise ValueError(f"scale: must be > 0, got {scale!r}")
        self._p = p_kmp
        self._period = float(period)
        self._scale = float(scale)
        self._safety = safety  # None or (boxes, x_max, hard_boxes)
        self._actions = self.DeclareVectorInputPort("actions", 2)
        self._robot = self.DeclareVectorInputPort("robot_state", 4)
        self._cmd = self.DeclareDiscreteState(p_kmp[0].copy())
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._update)
        self.DeclareStateOutputPort("command", self._cmd)

    def _update(self, context, discrete_state):
        k = min(int(round(context.get_time() / self._period)), len(self._p) - 1)
        a = np.clip(self._actions.Eval(context), -1.0, 1.0)
        cmd = self._p[k] + self._scale * a
        if self._safety is not None:
            boxes, x_max, hard, lead = self._safety
            x = self._robot.Eval(context)
            # Predictive: also protect the point the robot's momentum carries it to
            # (the peak coasting displacement of the critically damped PD, v / (e ω)).
            cmd = project_to_safe(cmd, x[:2], boxes, x_max, hard, lead=lead * x[2:])
        discrete_state.get_mutable_vector(self._cmd).SetFromVector(cmd)


def make_safety_filter(scenario, margin: float):
    """(boxes, x_max, hard_boxes, lead) for :class:`ResidualCommand`: walls grown by robot
    radius + margin, x ≤ x_restricted − margin, walls grown by the robot radius + margin/2
    (never crossed, even from inside the margin), and the momentum lead time 1/(e ω),
    ω = sqrt(kp / m)."""
    robot = scenario.robot
    r = robot.radius
    lead = 1.0 / (np.e * np.sqrt(robot.kp / robot.mass))
    return (inflated_boxes(scenario.walls, r + margin), scenario.restricted_zone.x_min - margin,
            inflated_boxes(scenario.walls, r + 0.5 * margin), lead)


class NarrowPassageMonitor(LeafSystem):
    """Per-step reward (Eq. 18-20), termination and safety counts of the narrow passage.

    Inputs: ``robot_state`` (4), ``geometry_query`` (SceneGraph's QueryObject),
    ``command`` (2, the position the controller is tracking).
    Outputs: ``observations`` (3: [t/T, x, y], T = episode_steps·period), ``reward`` (1:
    r_a + r_o + r_T), ``info`` (:data:`INFO_FIELDS`).

    Definitions:
    - wall collision: a rising edge of contact between the robot and any wall geometry,
      sampled once per step (the obstacle is not a wall; touching it shows in r_o);
    - constraint violation: a step that ends with the robot centre at
      x ≥ x_restricted + tolerance (``restricted_zone.tolerance``, 1e-6: the precision to
      which the QP enforces x ≤ 0.6);
    - blocked: the robot touches a passage wall, has moved less than
      ``blocked.min_motion`` during the step, and the command is more than
      ``blocked.tracking_error`` away (pressed against the wall, not sliding along it);
      ``blocked.steps`` consecutive blocked steps end the episode (terminated, failure);
    - success: |p − goal| ≤ goal tolerance (terminated, r_T = 200).
    """

    def __init__(self, scenario, p_kmp: np.ndarray, wall_ids, passage_ids):
        super().__init__()
        self._sc = scenario
        self._p_kmp = np.asarray(p_kmp, dtype=float)
        self._walls = frozenset(wall_ids)
        self._passage = frozenset(passage_ids)
        self._period = scenario.policy_period
        self._horizon = scenario.episode_steps * scenario.policy_period
        self._robot = self.DeclareVectorInputPort("robot_state", 4)
        self._query = self.DeclareAbstractInputPort("geometry_query", Value(QueryObject()))
        self._command = self.DeclareVectorInputPort("command", 2)
        self._state = self.DeclareDiscreteState(7)
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._commit)
        self.DeclareVectorOutputPort("observations", len(OBSERVATION_FIELDS), self._calc_obs)
        self.DeclareVectorOutputPort("reward", 1, self._calc_reward)
        self.DeclareVectorOutputPort("info", len(INFO_FIELDS), self._calc_info)

    # ---- the step evaluation (shared by outputs and the commit) -----------------------
    def _contact_flags(self, context) -> tuple[bool, bool]:
        # Penetration at the current positions, straight from SceneGraph.
        wall = passage = False
        for pair in self._query.Eval(context).ComputePointPairPenetration():
            for gid in (pair.id_A, pair.id_B):
                if gid in self._walls:
                    wall = True
                if gid in self._passage:
                    passage = True
        return wall, passage

    def _evaluate(self, context) -> dict:
        sc = self._sc
        stored = context.get_discrete_state(self._state).value()
        x = self._robot.Eval(context)
        p = x[:2]
        k = min(int(round(context.get_time() / self._period)), len(self._p_kmp) - 1)
        wall, passage = self._contact_flags(context)
        cmd = self._command.Eval(context)
        moved = float(np.hypot(p[0] - stored[_PX], p[1] - stored[_PY]))
        blocked = (passage and moved < sc.blocked.min_motion
                   and float(np.linalg.norm(cmd - p)) > sc.blocked.tracking_error)
        blocked_steps = stored[_BLOCK] + 1 if blocked else 0.0
        success = float(np.linalg.norm(p - sc.goal.position)) <= sc.goal.tolerance
        d = obstacle_distance(p, sc.obstacle.center, sc.obstacle.radius, sc.robot.radius)
        weights = sc.reward
        r_a = action_cost(p - self._p_kmp[k], weights.action_weight)
        r_o = obstacle_cost(d, weights.obstacle_weight, weights.obstacle_margin)
        r_t = terminal_reward(success, weights.success_reward)
        zone = sc.restricted_zone
        return {
            "is_success": success,
            "terminated": success or blocked_steps >= sc.blocked.steps,
            "collisions": stored[_COLL] + (1 if wall and stored[_CONTACT] < 0.5 else 0),
            "constraint_violations": stored[_VIOL] + (
                1 if p[0] >= zone.x_min + zone.tolerance else 0),
            "r_a": r_a, "r_o": r_o, "r_T": r_t, "blocked_steps": blocked_steps,
            "obstacle_distance": d, "wall_contact": wall, "position": p,
        }

    def _commit(self, context, discrete_state):
        out = discrete_state.get_mutable_vector(self._state)
        if context.get_time() < 0.5 * self._period:
            # t = 0: the reset state is not a step; only remember the contact state.
            wall, _ = self._contact_flags(context)
            p = self._robot.Eval(context)[:2]
            out.SetFromVector(np.array([0.0, 0.0, 0.0, float(wall), 0.0, p[0], p[1]]))
            return
        e = self._evaluate(context)
        out.SetFromVector(np.array([e["collisions"], e["constraint_violations"],
                                    e["blocked_steps"], float(e["wall_contact"]),
                                    float(e["is_success"]), *e["position"]]))

    # ---- outputs ----------------------------------------------------------------------
    def _calc_obs(self, context, output):
        p = self._robot.Eval(context)[:2]
        output.SetFromVector(np.array([min(context.get_time() / self._horizon, 1.0), p[0], p[1]]))

    def _calc_reward(self, context, output):
        e = self._evaluate(context)
        output.SetAtIndex(0, e["r_a"] + e["r_o"] + e["r_T"])

    def _calc_info(self, context, output):
        e = self._evaluate(context)
        output.SetFromVector(np.array([float(e[f]) for f in INFO_FIELDS]))
