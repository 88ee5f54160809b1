"""BNC demonstrations: recorded in simulation, expressed in each demonstration's last frame.

Paper §IV-B: D = {{t_n,m, p_n,m}_{n=1..400}}_{m=1..5}, p = [x y z a_z a_y a_x] of the
end effector "in the target frame, ... assumed to be the last frame of each successful
demonstration". ``generate_demonstrations`` runs the scripted demonstrator
(``kgrl_drake.tasks.bnc.demonstrator``) in the simulated world with the jack at its
nominal pose, logs the plug's measured pose, and re-expresses demonstration m in the frame
of its own last sample, so every demonstration ends at p = 0. (Those last frames lie within
0.1 mm and 0.1° of the geometric locked pose: the robot acts in the nominal locked pose.)

``bnc_demonstrations`` caches the recording in memory and on disk, keyed by a fingerprint
of the scenario, the models and the code that produces it (an edited world records anew).
``kinematic_demonstrations`` returns the demonstrator's *planned* poses without
simulating, in the same convention: seconds faster, for tests and quick experiments.
"""
from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np

from kgrl_drake.kmp import Demonstrations
from kgrl_drake.tasks.bnc.demonstrator import scripted_waypoints

POSE_NAMES = ("x", "y", "z", "a_z", "a_y", "a_x")
_CACHE: dict[str, Demonstrations] = {}


def in_last_frame(poses: np.ndarray) -> np.ndarray:
    """Poses (K, 6) of P in T re-expressed in the frame of the last one (the paper's
    target frame of one demonstration): X_{T_K P} = X_{T T_K}^-1 X_{T P}."""
    from kgrl_drake.systems.impedance import pose6_to_rigid_transform
    from kgrl_drake.tasks.bnc.policies import change_frame

    return change_frame(poses, pose6_to_rigid_transform(poses[-1]).inverse())


def _check_counts(n, n_samples) -> None:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n: expected a positive integer, got {n!r}")
    if isinstance(n_samples, bool) or not isinstance(n_samples, (int, np.integer)) or n_samples < 2:
        raise ValueError(f"n_samples: expected an integer >= 2, got {n_samples!r}")


def _demo_rng(seed: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed), 0xD3305]))


def generate_demonstrations(n: int = 5, seed: int = 0, n_samples: int = 400, *,
                            scenario=None, log_period: float = 0.01,
                            return_results: bool = False, progress=None):
    """Record ``n`` scripted demonstrations in simulation (jack at its nominal pose).

    Returns ``Demonstrations`` with s = t (M, n_samples) and eta = p (M, n_samples, 6) in
    each demonstration's last frame. Raises RuntimeError if a demonstration fails to lock
    or collides (it would not be a demonstration of the task). ``progress`` is called with
    the number of demonstrations recorded so far.
    """
    from kgrl_drake.tasks.bnc.episode import run_episode
    from kgrl_drake.tasks.bnc.policies import PoseTrajectorySource
    from kgrl_drake.tasks.bnc.scenario import load_scenario

    _check_counts(n, n_samples)
    scenario = load_scenario() if scenario is None else scenario
    rng = _demo_rng(seed)
    S, ETA, results = [], [], []
    for m in range(int(n)):
        times, poses = scripted_waypoints(rng)
        result = run_episode(scenario, policy=PoseTrajectorySource(times, poses), nominal=True,
                             duration=float(times[-1]), start_pose=poses[0],
                             log_period=log_period)
        if not result["locked"] or result["collision"]:
            raise RuntimeError(f"demonstration {m} (seed {seed}) did not lock without a "
                               f"collision; lock status {result['final_lock_status']}")
        t_log, p_log = result["log_times"], in_last_frame(result["log_poses"])
        s = np.linspace(0.0, float(times[-1]), int(n_samples))
        S.append(s)
        ETA.append(np.stack([np.interp(s, t_log, p_log[:, k]) for k in range(6)], axis=1))
        results.append({k: v for k, v in result.items() if not k.startswith("log_")})
        if progress is not None:
            progress(m + 1)
    demos = Demonstrations(np.stack(S), np.stack(ETA), POSE_NAMES, "t")
    return (demos, results) if return_results else demos


def kinematic_demonstrations(n: int = 5, seed: int = 0, n_samples: int = 400) -> Demonstrations:
    """The demonstrator's *planned* poses (the same seeded waypoints as
    ``generate_demonstrations``, first-order hold, each in its last frame), without
    simulating. Unlike the recorded poses they include the commanded push past the seat."""
    _check_counts(n, n_samples)
    rng = _demo_rng(seed)
    S, ETA = [], []
    for _ in range(int(n)):
        times, poses = scripted_waypoints(rng)
        poses = in_last_frame(poses)
        s = np.linspace(0.0, float(times[-1]), int(n_samples))
        S.append(s)
        ETA.append(np.stack([np.interp(s, times, poses[:, k]) for k in range(6)], axis=1))
    return Demonstrations(np.stack(S), np.stack(ETA), POSE_NAMES, "t")


def world_fingerprint(scenario=None) -> str:
    """Hash of what recorded demonstrations depend on: the scenario, the BNC and iiwa
    models, and the code of the BNC task and the Drake systems. Two runs with the same
    value simulate the same world."""
    import kgrl_drake
    from kgrl_drake import resources
    from kgrl_drake.tasks.bnc.scenario import load_scenario, scenario_yaml

    scenario = load_scenario() if scenario is None else scenario
    # The typed dump holds every field, Drake's structs included, in a fixed order.
    h = hashlib.sha1(scenario_yaml(scenario).encode())
    models = resources.models_package_xml().parent
    code = Path(kgrl_drake.__file__).parent
    # Every file of the two models, meshes included: the sleeve's convex pieces are OBJ files
    # that the SDF only names (regenerated with another slot, they left the SDF unchanged
    # and the cache served demonstrations of the old geometry).
    model_files = [f for folder in (models / "bnc", models / "iiwa14")
                   for f in sorted(folder.rglob("*")) if f.is_file()]
    code_files = sorted((code / "tasks" / "bnc").glob("*.py")) + sorted((code / "systems").glob("*.py"))
    for name, f in ([(str(f.relative_to(models)), f) for f in model_files]
                    + [(f.name, f) for f in code_files]):
        h.update(name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def default_cache_dir() -> Path:
    """``$KGRL_DRAKE_CACHE`` or ``~/.cache/kgrl_drake``."""
    env = os.environ.get("KGRL_DRAKE_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "kgrl_drake"


def bnc_demonstrations(seed: int = 0, n: int = 5, n_samples: int = 400, *, scenario=None,
                       cache_dir: str | Path | None | bool = None) -> Demonstrations:
    """``generate_demonstrations``, cached in memory and as
    ``<cache_dir>/bnc_demos/<key>.npz`` (key: seed, n, n_samples, ``world_fingerprint``).
    ``cache_dir=False`` disables the disk cache."""
    from kgrl_drake.tasks.bnc.scenario import load_scenario

    scenario = load_scenario() if scenario is None else scenario
    key = f"s{int(seed)}_n{int(n)}_k{int(n_samples)}_{world_fingerprint(scenario)}"
    if key in _CACHE:
        return _CACHE[key]
    path = None
    if cache_dir is not False:
        root = default_cache_dir() if cache_dir is None else Path(cache_dir)
        path = root / "bnc_demos" / f"{key}.npz"
    if path is not None and path.is_file():
        demos = Demonstrations.load(path)
    else:
        demos = generate_demonstrations(int(n), int(seed), int(n_samples), scenario=scenario)
        if path is not None:
            try:
                demos.save(path)
            except OSError:  # a read-only cache is not an error: the demos are in memory
                pass
    _CACHE[key] = demos
    return demos
