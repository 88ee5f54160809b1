"""The BNC KGRL env's own LeafSystems: the command interpolator and the monitor that turns
the world's signals into the observation, the reward (Eq. 22-23) and the info vector.
"""
from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from kgrl_drake.tasks.bnc.reward import step_reward

#: Observation q_t = [t, p_t, f_t] (paper §IV-B), each divided by its scale (the
#: scenario's ``kgrl.pose_scale`` and ``wrench_scale``) and clipped.
OBSERVATION_FIELDS = ("t", "x", "y", "z", "a_z", "a_y", "a_x",
                      "tau_x", "tau_y", "tau_z", "f_x", "f_y", "f_z")
OBS_CLIP = 10.0
#: The info vector's entries and types (``DrakeEnv``'s ``info_types``).
INFO_TYPES = {"terminated": bool, "is_success": bool, "collisions": int,
              "constraint_violations": int, "command_violations": int,
              "max_xy_excursion_mm": float, "qp_failures": int, "r_a": float, "r_f": float,
              "r_T": float, "force": float, "depth_error": float,
              "lateral_offset": float, "angle_to_lock": float}
#: The per-episode columns of ``kgrl train``'s episodes.csv: column -> (info key, reduction).
EPISODE_COLUMNS = {"collisions": ("collisions", "last"),
                   "constraint_violations": ("constraint_violations", "last"),
                   "command_violations": ("command_violations", "last"),
                   "max_xy_excursion_mm": ("max_xy_excursion_mm", "last"),
                   "qp_failures": ("qp_failures", "last"),
                   "force_cost": ("r_f", "sum"), "action_cost": ("r_a", "sum"),
                   "mean_force": ("force", "mean"), "peak_force": ("force", "max")}

# The monitor's discrete state.
_CMD_VIOL, _QP_FAIL, _PHYS_VIOL, _MAX_EXC = 0, 1, 2, 3


class CommandInterpolator(LeafSystem):
    """Input ``command`` (6, piecewise constant at the policy period); outputs
    ``desired_pose`` (6), which moves from where it was towards the latest command at
    most ``max_speed`` per axis (m/s, rad/s) and over at least one period, and
    ``desired_pose_rate`` (6), its slope (zero once there): the impedance controller gets
    a continuous, speed-limited reference instead of 20 Hz steps. The limit is above
    every demonstrated speed, so it shapes only exploration's jumps (a full-reach jump
    across the 4 mm box in one period would otherwise reach 80 mm/s, overshoot the box
    by 1.7 mm and hit the jack).

    State [start (6), target (6), start time]; the periodic update runs ``offset`` seconds
    after the KMP's, so it picks up the command of the same period.
    """

    def __init__(self, initial: np.ndarray, period: float, offset: float, max_speed):
        super().__init__()
        self._period = float(period)
        self._vmax = np.asarray(max_speed, dtype=float)
        self._cmd = self.DeclareVectorInputPort("command", 6)
        x0 = np.concatenate([initial, initial, [0.0]])
        self._state = self.DeclareDiscreteState(x0)
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, float(offset), self._update)
        deps = {self.xd_ticket(), self.time_ticket()}
        self.DeclareVectorOutputPort("desired_pose", 6, self._calc_pose, prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort("desired_pose_rate", 6, self._calc_rate,
                                     prerequisites_of_calc=deps)

    def _motion(self, context):
        """(pose, rate) at this time: each axis at speed max(|d| / period, ...) capped by
        max_speed, from the start towards the target, then held."""
        x = context.get_discrete_state(self._state).get_value()
        start, d, t0 = x[:6], x[6:12] - x[:6], x[12]
        speed = np.minimum(np.abs(d) / self._period, self._vmax)
        elapsed = max(context.get_time() - t0, 0.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            done = np.where(speed > 0, elapsed * speed >= np.abs(d), True)
        pose = np.where(done, start + d, start + np.sign(d) * speed * elapsed)
        return pose, np.where(done, 0.0, np.sign(d) * speed)

    def _update(self, context, discrete_state) -> None:
        pose, _ = self._motion(context)
        discrete_state.get_mutable_vector(self._state).set_value(
            np.concatenate([pose, self._cmd.Eval(context), [context.get_time()]]))

    def _calc_pose(self, context, output: BasicVector) -> None:
        output.SetFromVector(self._motion(context)[0])

    def _calc_rate(self, context, output: BasicVector) -> None:
        output.SetFromVector(self._motion(context)[1])


class BncKgrlMonitor(LeafSystem):
    """Observation, reward (Eq. 22-23) and info of the BNC KGRL env.

    Inputs: ``actions`` (6), ``command`` (6, m/rad), ``kmp_status`` (3), ``plug_pose`` (6),
    ``wrench`` (6), ``locked`` (1), ``lock_status`` (4), ``collision`` (1, the world's
    latched criterion). Outputs: ``observations`` (13), ``reward`` (1), ``info``
    (len(INFO_TYPES)).

    Counted at each policy update after t = 0, in the discrete state:
    * ``constraint_violations``, the *physical* ones: policy steps where the measured plug
      position leaves the Eq. 21 box, max(|x|, |y|) > xy_limit + tracking_tolerance;
    * ``max_xy_excursion_mm``: the largest max(|x|, |y|) measured so far;
    * ``command_violations``: commands outside the box (the QP guarantees 0);
    * ``qp_failures``: steps where the QP failed and the last safe command was held.
    """

    def __init__(self, period: float, horizon_time: float, xy_limit: float,
                 tracking_tolerance: float, action_cost: float, force_cost: float,
                 pose_scale, wrench_scale):
        super().__init__()
        self._weights = {"w_action": float(action_cost), "w_force": float(force_cost)}
        self._horizon = float(horizon_time)
        self._obs_scale = np.concatenate([[1.0], pose_scale, wrench_scale]).astype(float)
        assert self._obs_scale.shape == (len(OBSERVATION_FIELDS),)
        self._xy = float(xy_limit)
        self._tol = float(tracking_tolerance)
        self._in = {name: self.DeclareVectorInputPort(name, size) for name, size in (
            ("actions", 6), ("command", 6), ("kmp_status", 3), ("plug_pose", 6),
            ("wrench", 6), ("locked", 1), ("lock_status", 4), ("collision", 1))}
        self._state = self.DeclareDiscreteState(np.zeros(4))
        self.DeclarePeriodicDiscreteUpdateEvent(float(period), 0.0, self._update)
        self.DeclareVectorOutputPort("observations", len(OBSERVATION_FIELDS), self._calc_obs)
        self.DeclareVectorOutputPort("reward", 1, self._calc_reward)
        self.DeclareVectorOutputPort("info", len(INFO_TYPES), self._calc_info)

    def _u(self, context, name):
        return self._in[name].Eval(context)

    def _counts_now(self, context) -> np.ndarray:
        """This instant's increments of the state's counters, and its excursion."""
        cmd = self._u(context, "command")
        excursion = float(np.max(np.abs(self._u(context, "plug_pose")[:2])))
        return np.array([float(np.any(np.abs(cmd[:2]) > self._xy + 1e-6)),
                         float(self._u(context, "kmp_status")[1] > 0.5),
                         float(excursion > self._xy + self._tol), excursion])

    def _update(self, context, discrete_state) -> None:
        if context.get_time() <= 0.0:
            return  # the command before the first update is the default, not a step's
        x = discrete_state.get_mutable_vector(self._state).get_mutable_value()
        now = self._counts_now(context)
        x[:_MAX_EXC] += now[:_MAX_EXC]
        x[_MAX_EXC] = max(x[_MAX_EXC], now[_MAX_EXC])

    def _terms(self, context):
        collided = self._u(context, "collision")[0] > 0.5
        locked = self._u(context, "locked")[0] > 0.5
        f = self._u(context, "wrench")
        r_a, r_f, r_T = step_reward(self._u(context, "actions"), f, locked=locked,
                                    collided=collided, **self._weights)
        return r_a, r_f, r_T, collided, locked, f

    def _calc_obs(self, context, output: BasicVector) -> None:
        q = np.concatenate([[context.get_time() / self._horizon], self._u(context, "plug_pose"),
                            self._u(context, "wrench")]) / self._obs_scale
        output.SetFromVector(np.clip(q, -OBS_CLIP, OBS_CLIP))

    def _calc_reward(self, context, output: BasicVector) -> None:
        r_a, r_f, r_T, *_ = self._terms(context)
        output.SetAtIndex(0, r_a + r_f + r_T)

    def _calc_info(self, context, output: BasicVector) -> None:
        r_a, r_f, r_T, collided, locked, f = self._terms(context)
        x = context.get_discrete_state(self._state).get_value()
        now = self._counts_now(context) if context.get_time() > 0 else np.zeros(4)
        status = self._u(context, "lock_status")
        values = {"terminated": float(collided or locked),
                  "is_success": float(locked and not collided),
                  "collisions": float(collided),
                  "constraint_violations": x[_PHYS_VIOL] + now[_PHYS_VIOL],
                  "command_violations": x[_CMD_VIOL] + now[_CMD_VIOL],
                  "max_xy_excursion_mm": 1e3 * max(x[_MAX_EXC], now[_MAX_EXC]),
                  "qp_failures": x[_QP_FAIL] + now[_QP_FAIL], "r_a": r_a, "r_f": r_f,
                  "r_T": r_T, "force": float(np.linalg.norm(f[3:])),
                  "depth_error": status[0], "lateral_offset": status[1],
                  "angle_to_lock": status[3]}
        output.SetFromVector(np.array([values[k] for k in INFO_TYPES]))
