"""Scripted demonstrations for the narrow-passage world (paper Sec. IV-A, Fig. 3).

``D = {{t_{n,m}, p_{n,m}}_{n=1..400}}_{m=1..9}``: nine demonstrations of 400 samples of the
2-D position ``p = [x, y]`` against time ``t``.

How the variance is made, and why it matters: the demonstrator is a "person" who goes from
the start to the goal through the gap. In the open space below the passage each person
swings out sideways by a different amount (lateral offsets spread evenly in
``[-lateral_spread, +lateral_spread]``, zero mean, so the *mean* path runs straight through
the via point where the obstacle is later put). Approaching and inside the passage everybody
lines up with the gap centre (only a hand tremor of ~1 mm is left), and above it the
offsets open up again a little before converging on the goal. Each person also walks at a
different speed (duration ±5 %), which gives variance along the path. So the GMR covariance
is wide in the open space and narrow in the passage: the KGRL null space (Eq. 15/17) then
barely moves the robot near the walls, which is the paper's key effect.

The demonstrations were taken *before* the obstacle and the restricted zone x >= 0.6 existed;
they stay below x = 0.6 (the widest swing reaches ``via_x + lateral_spread``).
"""
from __future__ import annotations

import numpy as np
from scipy.interpolate import PchipInterpolator

from kgrl_drake.kmp.demonstrations import Demonstrations

from .scenario import OUTPUT_NAMES, NarrowPassageScenario, load_scenario

#: Mean duration of a demonstration (s) before it rests at the goal; ±5 % per person.
MEAN_DURATION = 3.3


def _bump(y: np.ndarray, center: float, half_width: float) -> np.ndarray:
    """Smooth cos² window: 1 at ``center``, 0 beyond ``half_width`` (C¹)."""
    z = np.clip((y - center) / half_width, -1.0, 1.0)
    return np.cos(0.5 * np.pi * z) ** 2


def _min_jerk(tau: np.ndarray) -> np.ndarray:
    tau = np.clip(tau, 0.0, 1.0)
    return tau ** 3 * (10 - 15 * tau + 6 * tau ** 2)


def nominal_path(scenario: NarrowPassageScenario):
    """x as a function of y along the demonstrated route: start → via point → straight up
    through the gap centre to the goal. Returns a callable ``x(y)``."""
    x0, y0 = scenario.start
    xv, yv = scenario.demonstrations.via_point
    xg, yg = scenario.goal.position
    x_gap = 0.5 * (scenario.passage_gap[0] + scenario.passage_gap[1])
    y_lo, y_hi = scenario.passage_gap[2], scenario.passage_gap[3]
    if not (y0 < yv < y_lo < y_hi < yg):
        raise ValueError("demonstrations: the route needs start.y < via_point.y < passage < goal.y")
    ys = [y0, 0.5 * (y0 + yv), yv, y_lo - 0.05, y_hi + 0.05, yg]
    xs = [x0, 0.5 * (x0 + xv) + 0.06, xv, x_gap, x_gap, xg]
    return PchipInterpolator(ys, xs)


def generate_demonstrations(n: int = 9, seed: int = 0, n_samples: int = 400, *,
                            scenario: NarrowPassageScenario | None = None) -> Demonstrations:
    """Generate ``n`` demonstrations of ``n_samples`` samples (t, [x, y]), seeded.

    The time grid is the env's: ``t_k = k * policy_period``, so reference point k of a
    time-driven KMP is env step k.
    """
    if int(n) != n or n < 2:
        raise ValueError(f"n: need at least 2 demonstrations, got {n!r}")
    if int(n_samples) != n_samples or n_samples < 10:
        raise ValueError(f"n_samples: need at least 10 samples, got {n_samples!r}")
    sc = scenario if scenario is not None else load_scenario()
    rng = np.random.default_rng(seed)
    n, n_samples = int(n), int(n_samples)
    t = np.arange(n_samples) * sc.policy_period
    x_of_y = nominal_path(sc)
    y0, yg = sc.start[1], sc.goal.position[1]
    yv = sc.demonstrations.via_point[1]
    y_lo, y_hi = sc.passage_gap[2], sc.passage_gap[3]

    # Lateral offsets, evenly spread (stratified), zero mean, max |a| == lateral_spread.
    a = (np.arange(n) + rng.uniform(0.2, 0.8, n)) / n * 2 - 1
    a = rng.permutation(a - a.mean())
    spread = sc.demonstrations.lateral_spread
    a *= spread / np.max(np.abs(a))
    a_top = 0.3 * spread * rng.uniform(-1, 1, n)
    horizon = t[-1]
    durations = np.clip(MEAN_DURATION * (1 + 0.05 * rng.standard_normal(n)),
                        0.85 * MEAN_DURATION, min(1.15 * MEAN_DURATION, 0.97 * horizon))
    # Open-space swing around the via point, zero from 0.05 below the passage upwards.
    w_low = min(yv - y0, y_lo - 0.05 - yv)
    w_top = 0.5 * (yg - (y_hi + 0.03))
    c_top = y_hi + 0.03 + w_top

    eta = np.empty((n, n_samples, 2))
    for m in range(n):
        y = y0 + (yg - y0) * _min_jerk(t / durations[m])
        # Hand tremor: two slow sinusoids, ~1 mm, random phases; zero at start and goal.
        phase = rng.uniform(0, 2 * np.pi, 2)
        tremor = 0.0007 * (np.sin(2 * np.pi * 0.6 * t + phase[0])
                           + np.sin(2 * np.pi * 1.1 * t + phase[1]))
        tremor *= np.sin(np.pi * np.clip(t / durations[m], 0, 1))
        x = (x_of_y(y) + a[m] * _bump(y, yv, w_low) + a_top[m] * _bump(y, c_top, w_top)
             + tremor)
        eta[m, :, 0] = x
        eta[m, :, 1] = y
    s = np.broadcast_to(t, (n, n_samples)).copy()
    return Demonstrations(s, eta, OUTPUT_NAMES, "t")
