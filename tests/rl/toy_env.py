"""A small, fast stand-in for the narrow-passage env, with the same ``info`` contract.

It keeps the RL tests fast and independent of the Drake world. A point robot in the
plane follows a nominal straight path from (0, 0) to the goal (0, 1) at 1/30 per step;
the action (2D, in [-1, 1]) displaces it by ``0.03 * a`` on top of the nominal step.
Walls narrow the corridor to |x| ≤ 0.05 for 0.4 ≤ y ≤ 0.6; hitting them clamps the
motion (so the displacement δp differs from the command, as Eq. 18 needs) and counts a
contact event. The zone x ≥ 0.06 is "restricted": counted, not a wall. An obstacle sits
at (0, 0.8) with the cost of Eq. 19 (d ≤ 0.04). Methods change the action wiring in the
spirit of the real env: ``kgrl`` scales the action by the demonstration "variance" (small
in the passage) and never enters the restricted zone; ``residual`` adds it as is;
``safe-residual`` projects it to stop 0.02 before the zone and the walls.

Used through the real ``kgrl train`` path as ``--task toy_env:make_toy_env`` with
``tests/rl`` on ``PYTHONPATH``.
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np

GOAL = np.array([0.0, 1.0])
OBSTACLE = np.array([0.0, 0.8])
PASSAGE = (0.4, 0.6)
HALF_WIDTH = 0.05
RESTRICTED_X = 0.06


class ToyPassageEnv(gym.Env):
    metadata = {"render_modes": []}
    #: The narrow passage's columns (see kgrl_drake.rl.episodes).
    episode_columns = {
        "wall_collisions": ("collisions", "last"),
        "constraint_violations": ("constraint_violations", "last"),
        "obstacle_cost": ("r_o", "sum"),
        "action_cost": ("r_a", "sum"),
    }

    def __init__(self, method: str = "kgrl", max_steps: int = 40, start_noise: float = 0.02,
                 fail_after: int | None = None):
        if method not in ("kgrl", "residual", "safe-residual"):
            raise ValueError(f"method must be kgrl, residual or safe-residual, got {method!r}")
        self.method = method
        self.max_steps = int(max_steps)
        self.start_noise = float(start_noise)
        self.fail_after = fail_after  # raise in the step after this many steps (a crash)
        self.total_steps = 0
        self.observation_space = gym.spaces.Box(-2.0, 2.0, shape=(3,), dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.p = np.zeros(2)
        self.t = 0
        self.collisions = 0
        self.violations = 0
        self.in_contact = False

    def _obs(self) -> np.ndarray:
        return np.array([self.t / self.max_steps, *self.p], dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.p = np.array([0.0, 0.0]) + self.np_random.normal(0.0, self.start_noise, size=2)
        self.p[0] = np.clip(self.p[0], -0.04, 0.04)
        self.t = 0
        self.collisions = 0
        self.violations = 0
        self.in_contact = False
        return self._obs(), {}

    def step(self, action):
        self.total_steps += 1
        if self.fail_after is not None and self.total_steps > self.fail_after:
            raise RuntimeError("toy env: simulated crash")
        a = np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
        in_passage = PASSAGE[0] - 0.05 <= self.p[1] <= PASSAGE[1] + 0.05
        if self.method == "kgrl":
            delta = 0.03 * a * (0.1 if in_passage else 1.0)
        else:
            delta = 0.03 * a
        command = self.p + np.array([0.0, 1.0 / 30.0]) + delta
        command[0] -= 0.2 * self.p[0]  # the nominal path pulls back to x = 0
        if self.method == "kgrl":
            command[0] = min(command[0], RESTRICTED_X - 1e-3)
        elif self.method == "safe-residual":
            command[0] = min(command[0], RESTRICTED_X - 0.02)
            if PASSAGE[0] <= command[1] <= PASSAGE[1]:
                command[0] = np.clip(command[0], -HALF_WIDTH + 0.02, HALF_WIDTH - 0.02)
        new = command.copy()
        contact = False
        if PASSAGE[0] <= new[1] <= PASSAGE[1] and abs(new[0]) > HALF_WIDTH:
            new[0] = np.sign(new[0]) * HALF_WIDTH
            contact = True
        if contact and not self.in_contact:
            self.collisions += 1
        self.in_contact = contact
        displacement = new - self.p
        self.p = new
        self.t += 1
        if self.p[0] >= RESTRICTED_X:
            self.violations += 1
        d = float(np.linalg.norm(self.p - OBSTACLE))
        r_a = -10.0 * float(displacement @ displacement)
        r_o = -100.0 * (0.04 - d) if d <= 0.04 else 0.0
        success = bool(np.linalg.norm(self.p - GOAL) < 0.05)
        r_T = 200.0 if success else 0.0
        truncated = (not success) and self.t >= self.max_steps
        info = {"is_success": success, "collisions": self.collisions,
                "constraint_violations": self.violations, "r_a": r_a, "r_o": r_o, "r_T": r_T}
        return self._obs(), r_a + r_o + r_T, success, truncated, info


def make_toy_env(method: str, *, seed: int | None = None, **kwargs) -> gym.Env:
    """Factory with the ``kgrl_drake.envs.make_env`` signature, minus the task."""
    return ToyPassageEnv(method, **kwargs)


class _WithoutSuccess(gym.Wrapper):
    """The toy env with ``is_success`` left out of its info (a custom env that forgot it)."""

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, {k: v for k, v in info.items() if k != "is_success"}


def make_toy_env_without_success(method: str, *, seed: int | None = None, **kwargs) -> gym.Env:
    return _WithoutSuccess(ToyPassageEnv(method, **kwargs))
