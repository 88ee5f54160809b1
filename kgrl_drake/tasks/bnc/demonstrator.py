"""The scripted BNC demonstrator and ``generate_demonstrations``.

The demonstrator knows the true geometry (the jack frame J and the locked pose T, see
``models/bnc/generate_bnc_models.py``). In T's coordinates (z points into the jack, the
lugs enter the axial slots at a_z = −90° and reach the slots' closed end at a_z = 0):

1. align: from a random start above the board to 10 mm above the jack, twisted to −90°;
2. insert: down the axis, slowly, to 0.8 mm past the seat (a gentle push);
3. lock: turn a_z from −90° to just past 0° along the circumferential slot;
4. hold.

Human-like variation between runs (seeded): each phase's speed (×0.9…1.12), pauses
(0–0.15 s), the start pose, small lateral deviations while aligning and inserting (well
inside the 0.2 mm clearance), and the final overshoot of the turn.

Demonstrations (paper §IV-B, D = {{t_n,m, p_n,m}_{n=1..400}}_{m=1..5}) are recorded by
*running* the demonstrator in the simulated world with the jack at its nominal pose and
logging the plug's measured pose p = [x y z a_z a_y a_x] in the target frame (kinesthetic
teaching), resampled to ``n_samples`` per demonstration.
"""
from __future__ import annotations

import math

import numpy as np

from kgrl_drake.kmp import Demonstrations
from kgrl_drake.tasks.bnc.policies import POSE_NAMES

DEG = math.pi / 180.0
ENTRY_TWIST = -90.0 * DEG
ABOVE_Z = -0.010          # 10 mm above the seat (the sleeve mouth 3 mm above the jack)
PUSH_Z = 0.0008           # command 0.8 mm past the seat: ~1.6 N at 2000 N/m


def scripted_waypoints(seed: int | np.random.Generator = 0, *, variation: bool = True):
    """Waypoints (times (K,), poses (K, 6)) of one demonstration in the TRUE target frame.

    With ``variation=False`` the nominal script (no randomness) is returned.
    """
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(
        np.random.SeedSequence([int(seed), 0xDE40]))
    v = 1.0 if variation else 0.0

    def speed():  # duration factor of a phase
        return float(rng.uniform(0.9, 1.12)) if variation else 1.0

    def pause(hi=0.15):
        return float(rng.uniform(0.0, hi)) if variation else 0.075

    def lateral(sigma):
        return rng.normal(0.0, sigma, size=2) * v

    start = np.array([*(rng.uniform(-0.008, 0.008, size=2) * v),
                      -0.030 + float(rng.uniform(-0.004, 0.004)) * v,
                      ENTRY_TWIST + float(rng.normal(0.0, 5.0 * DEG)) * v,
                      float(rng.normal(0.0, 1.0 * DEG)) * v,
                      float(rng.normal(0.0, 1.0 * DEG)) * v])
    times, poses = [0.0], [start]

    def go(duration, pose):
        times.append(times[-1] + duration)
        poses.append(np.asarray(pose, dtype=float))

    # 1. align: above the jack, twisted to the slot entry, upright.
    d = lateral(0.0001)
    go(1.0 * speed(), [d[0], d[1], ABOVE_Z, ENTRY_TWIST, 0.0, 0.0])
    go(0.2 + pause(), poses[-1])
    # 2. insert: a slow push along the axis (10.8 mm in ~1.4 s), small lateral wobble.
    d = lateral(0.00003)
    go(0.4 * speed(), [d[0], d[1], -0.006, ENTRY_TWIST, 0.0, 0.0])
    go(1.0 * speed(), [0.0, 0.0, PUSH_Z, ENTRY_TWIST, 0.0, 0.0])
    go(0.2 + pause(), poses[-1])
    # 3. lock: the quarter turn, to just past the slot's closed end.
    overshoot = float(rng.uniform(0.2, 1.0)) * DEG if variation else 0.5 * DEG
    go(1.8 * speed(), [0.0, 0.0, PUSH_Z, overshoot, 0.0, 0.0])
    # 4. hold.
    go(0.3 + pause(), poses[-1])
    return np.array(times), np.array(poses)


def generate_demonstrations(n: int = 5, seed: int = 0, n_samples: int = 400, *,
                            scenario: dict | None = None, log_period: float = 0.01,
                            return_results: bool = False):
    """Record ``n`` scripted demonstrations in simulation (jack at its nominal pose).

    Returns ``Demonstrations`` with s = t (M, n_samples) and eta = p (M, n_samples, 6),
    p = [x y z a_z a_y a_x] of the plug in the target frame. Raises RuntimeError if a
    demonstration fails to lock (it would not be a demonstration of the task).
    """
    from kgrl_drake.tasks.bnc.episode import run_episode
    from kgrl_drake.tasks.bnc.policies import PoseTrajectorySource
    from kgrl_drake.tasks.bnc.scenario import load_scenario

    if not (isinstance(n, int) and n >= 1):
        raise ValueError(f"n: expected a positive integer, got {n!r}")
    if not (isinstance(n_samples, int) and n_samples >= 2):
        raise ValueError(f"n_samples: expected an integer >= 2, got {n_samples!r}")
    scenario = load_scenario() if scenario is None else scenario
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xD3305]))
    S, ETA, results = [], [], []
    for m in range(n):
        times, poses = scripted_waypoints(rng)
        result = run_episode(scenario, policy=PoseTrajectorySource(times, poses), nominal=True,
                             duration=float(times[-1]), start_pose=poses[0],
                             log_period=log_period)
        if not result["locked"]:
            raise RuntimeError(f"demonstration {m} (seed {seed}) did not lock; "
                               f"lock status {result['final_lock_status']}")
        t_log, p_log = result["log_times"], result["log_poses"]
        s = np.linspace(0.0, float(times[-1]), n_samples)
        eta = np.stack([np.interp(s, t_log, p_log[:, k]) for k in range(6)], axis=1)
        S.append(s)
        ETA.append(eta)
        results.append({k: v for k, v in result.items() if not k.startswith("log_")})
    demos = Demonstrations(np.stack(S), np.stack(ETA), POSE_NAMES, "t")
    return (demos, results) if return_results else demos
