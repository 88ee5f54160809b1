"""Reward terms of the narrow-passage study, paper Eq. 18-20 (pure functions).

Symbol map (paper → code):
- δp_t  → ``delta_p``: the robot's realised displacement from the LfD trajectory,
  ``p_t - p_t^kmp`` (measured position minus the vanilla KMP mean at the same step). It is
  what the commanded deviation Δp_t (residual) or the null-space shift (KGRL) actually
  produced; it differs from the command where a wall or the obstacle blocks the robot.
  The same ``p^kmp`` is used for all three methods so the costs are comparable.
- d_t   → ``distance``: the distance between the robot's surface and the obstacle's surface
  (0 in contact).
"""
from __future__ import annotations

import numpy as np


def action_cost(delta_p, weight: float = 10.0) -> float:
    """Eq. 18: ``r_a = -10 δpᵀ δp``."""
    d = np.asarray(delta_p, dtype=float)
    return -weight * float(d @ d)


def obstacle_cost(distance: float, weight: float = 100.0, margin: float = 0.04) -> float:
    """Eq. 19: ``r_o = -100 (0.04 - d)`` if ``d <= 0.04`` else 0 (d clipped at 0)."""
    d = max(float(distance), 0.0)
    return -weight * (margin - d) if d <= margin else 0.0


def terminal_reward(success: bool, reward: float = 200.0) -> float:
    """Eq. 20: ``r_T = 200`` at the terminal step of a successful episode, else 0."""
    return float(reward) if success else 0.0


def obstacle_distance(p, center, obstacle_radius: float, robot_radius: float) -> float:
    """Surface-to-surface distance between the robot disc at ``p`` and the obstacle (≥ 0)."""
    gap = float(np.hypot(p[0] - center[0], p[1] - center[1])) - obstacle_radius - robot_radius
    return max(gap, 0.0)
