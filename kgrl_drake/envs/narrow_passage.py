"""The narrow-passage env (paper Sec. IV-A): one gymnasium env, three action wirings.

Observation (identical for all methods): ``[t / T, x, y]`` (float32), with T = 400 steps ·
0.01 s the episode horizon and (x, y) the measured robot position. The paper's policies are
π(ξ|t) and π(Δp|t); the position is added so that a learner can react to where a
collision or the obstacle has put the robot. Nothing method-specific is observed, so the
three methods solve the same POMDP with the same network input.

Action: Box(-1, 1, (2,)) for every method, scaled inside the diagram:

- ``kgrl``: ξ_n = μ_n + ``xi_scale`` · a into the receding-horizon LC-NS-KMP (Eq. 17)
  with g = [-1, 0], c = -0.6 at every reference point (x ≤ 0.6); a = 0 reproduces the
  LfD mean, as a = 0 does for the residual methods. The null-space shift of the
  command is (β/γ)(k̂* − k*AK̂) ξ, largest where the demonstrations vary. ``xi_scale`` is
  calibrated (``methods.kgrl.xi_scale: null``) so that the largest shift anywhere along
  the trajectory at |a| = 1 equals the residual scale, 0.1 per axis. Same action-bound
  semantics as the residual methods; the difference is *where* the agent can move the
  robot: about 0.1 in the open space, under 1e-3 across the passage.
- ``residual``: p̂ = p^kmp + 0.1 · a (p^kmp: the vanilla KMP mean of the same
  demonstrations, λ = 1). 0.1 is enough to clear the obstacle (it needs ≈ 0.08 of
  lateral offset to zero the obstacle cost) and no more.
- ``safe-residual``: the same p̂, projected by active constraints that stop the robot
  0.02 before the restricted zone and the walls (kgrl_drake.tasks.narrow_passage.safety).

Reward (all methods, Eq. 18-20): r = r_a + r_o + r_T with r_a = −10 δpᵀδp (δp = p − p^kmp,
realised), r_o = −100 (0.04 − d) for d ≤ 0.04, r_T = 200 on success.

Episode end: goal reached (terminated, ``is_success``); blocked at the passage for 20
consecutive steps (terminated, failure); 400 steps (truncated).

Rendering: ``render_mode="rgb_array"`` makes ``render()`` return a frame of the world
(walls, obstacle, restricted zone, goal) with the path the robot has taken this episode.

``info`` at every step: ``is_success``, ``collisions`` (wall contact events so far),
``constraint_violations`` (steps with x ≥ 0.6 so far), ``r_a``, ``r_o``, ``r_T``,
``blocked_steps``, ``obstacle_distance``, ``wall_contact``.
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np

from .drake_env import DrakeEnv


class NarrowPassageEnv(DrakeEnv):
    """Narrow-passage env for ``method`` in {"kgrl", "residual", "safe-residual"}.

    ``scenario``: a path to a scenario YAML, a loaded ``NarrowPassageScenario``, or None
    (the default ``diagrams/narrow_passage.yaml``). ``overrides`` are applied on top as a
    nested mapping of its top-level fields, e.g. ``init_noise=0.0`` or
    ``methods={"residual": {"scale": 0.05}}`` — what ``env_kwargs.methods.residual.scale=0.05``
    parses to (``kgrl_drake.overrides.parse_overrides``).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 100}

    #: The columns of ``episodes.csv`` after ``episode, success, return, length``:
    #: wall contact events and restricted-zone steps (cumulative counters, so the last
    #: step's value), and the episode sums of the obstacle (Eq. 19) and action (Eq. 18)
    #: reward terms (≤ 0; Fig. 5 shows them falling towards 0).
    episode_columns = {
        "wall_collisions": ("collisions", "last"),
        "constraint_violations": ("constraint_violations", "last"),
        "obstacle_cost": ("r_o", "sum"),
        "action_cost": ("r_a", "sum"),
    }

    def __init__(self, method: str = "kgrl", *, scenario=None, seed: int | None = None,
                 render_mode: str | None = None, **overrides):
        from kgrl_drake.tasks.narrow_passage.builder import build_diagram, normalise_method
        from kgrl_drake.tasks.narrow_passage.scenario import NarrowPassageScenario, load_scenario
        from kgrl_drake.tasks.narrow_passage.systems import INFO_TYPES, OBSERVATION_FIELDS

        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode: expected None or one of "
                             f"{self.metadata['render_modes']}, got {render_mode!r}")
        self.render_mode = render_mode
        self._path: list[np.ndarray] = []  # robot positions this episode, for render()
        method = normalise_method(method)
        if isinstance(scenario, NarrowPassageScenario):
            sc = load_scenario(defaults=scenario, overrides=overrides)
        else:
            sc = load_scenario(scenario, overrides=overrides)
        self.method = method
        self.scenario = sc
        self.built = build_diagram(method, sc)
        self.action_scale = self.built.action_scale
        low = np.array([0.0, -0.1, -0.1], dtype=np.float32)
        high = np.array([1.0, 1.1, 1.1], dtype=np.float32)
        assert len(low) == len(OBSERVATION_FIELDS)
        super().__init__(
            self.built.diagram,
            action_space=gym.spaces.Box(-1.0, 1.0, (2,), dtype=np.float32),
            observation_space=gym.spaces.Box(low, high, dtype=np.float32),
            time_step=sc.policy_period, max_episode_steps=sc.episode_steps,
            info_types=INFO_TYPES, reset_state=self.built.set_initial_state, seed=seed)

    def _robot_position(self) -> np.ndarray:
        return np.array(self.diagram.GetOutputPort("robot_state").Eval(self.context)[:2])

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        out = super().reset(seed=seed, options=options)
        if self.render_mode is not None:
            self._path = [self._robot_position()]
        return out

    def step(self, action):
        out = super().step(action)
        if self.render_mode is not None:
            self._path.append(self._robot_position())
        return out

    def render(self):
        """The ``rgb_array`` frame: the world and this episode's path (None without a
        render mode, as gymnasium specifies)."""
        if self.render_mode is None:
            return None
        from kgrl_drake.tasks.narrow_passage.plotting import render_frame

        return render_frame(self.scenario, self._path)
