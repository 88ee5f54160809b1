"""KGRL on the BNC insertion (paper §IV-B, Eq. 21-23): a gymnasium env over the BNC world.

Pipeline (everything the LfD part learns is fitted once per process and cached)::

    5 demonstrations x 400 samples of p = [x y z a_z a_y a_x] (the plug in the target
    frame, recorded by the BNC demonstrator with the jack at its nominal pose; cached
    per seed in memory and on disk)
      -> GMM/GMR reference {s_n, mu_n, Sigma_n} on the policy grid s_n = n * period (s = t)
      -> RecedingHorizonStepper (Algorithm 1) with the Eq. 21 box |x| <= 2 mm, |y| <= 2 mm
         at every reference point: g = +-e_x, +-e_y, c = -0.002
      -> LcNsKmpSystem (one dual QP per policy period) -> command (6, in T_nom)
      -> CommandInterpolator (linear ramp over one period, 1 ms after the update)
      -> the impedance controller's desired_pose / desired_pose_rate, in the NOMINAL
         target frame T_nom (the robot does not know the jack's pose error).

Diagram::

    actions ─► KgrlXi ─► xi ─► LcNsKmpSystem ─► command ─► CommandInterpolator ─► bnc_world
                                      │ status                                      │
                                      └──────────► BncKgrlMonitor ◄── plug_pose, wrench,
                                                    │   │   │      locked, lock_status,
                                        observations reward info   arm_collision, contact_stats

Action a ∈ Box(-1, 1)^6, per axis [x y z a_z a_y a_x]. The null-space action of Eq. 17 is
ξ_n = μ_n + diag(xi_scale) a: a = 0 puts ξ on the reference mean, and the command is the
KGRL mean (the LC-NS-KMP prediction with ξ = μ_n), the "LfD alone" policy. The shift of the
command is linear in a with gain (β/γ)(k̂* − k*AK̂) diag(xi_scale): large where the
demonstrations vary (the approach, the turn's timing), small where they agree (the
lateral position during the insertion). ``xi_scale`` is calibrated per axis from the
gains: on x and y the *smallest* shift along the trajectory at |a_j| = 1 equals
``xi_shift[j]`` (1 mm: enough to correct a 1.4 σ jack error where the plug lands), the
Eq. 21 box (±2 mm) caps the larger shifts elsewhere; on z and the angles, which no
constraint bounds, the *largest* shift equals ``xi_shift[j]`` (2 mm, 10°, 2°, 2°). Calibrating
x, y by their largest gain instead (``xi_shift_at: ["max"] * 6``) leaves 0.3 / 0.07 mm of
lateral reach at the landing, less than the 0.7 mm σ of the jack error: measured, TQC then
only succeeds where the KMP mean does. ξ enters through the full GMR covariance, so an
action on one axis also moves the others (e.g. a_y moves y).

Observation q_t = [t, p_t, f_t] (Eq. in §IV-B), float32, normalised and clipped to ±10:
``[t / T, x/0.01, y/0.01, z/0.01, a_z/(π/2), a_y/(π/2), a_x/(π/2), τ/1 N·m (3), f/10 N (3)]``
with T = the episode horizon (s), p the measured plug pose in T_nom (m, rad) and f the
tared, 30 Hz-filtered wrench at the compliance centre, [torque; force] in the plug frame.

Reward (Eq. 22-23): r = r_a + r_f + r_T with r_a = −0.01 aᵀa (a: the normalised action the
agent sends, so |r_a| ≤ 0.06 per step), r_f = −0.01 fᵀf (f in N and N·m, at the end of the
step), r_T = +60 at the step the connector locks, −50 at the step a collision is detected:
an arm link touching the board or jack (the collision monitor,
``kgrl_drake.systems.collision``), or the F/T sensor's force |f| (the tared, 30 Hz
filtered wrench, checked every 1 ms) above ``collision_force`` (default the scenario's
``monitor.force_threshold``, 30 N). Like the paper's robot, which detects collisions from
its joint torques, the detector sees the filtered wrench: the unfiltered net contact
force, which spikes for about a millisecond when the plug lands on the jack (measured up
to ~35 N on a 0.5 mm misaligned landing at the mean's speed, 28 N on the nominal path,
with 1 N of filtered force), is reported (``peak_contact_force``) but is not a collision;
the world's own contact-force criterion is therefore switched off (its threshold is set
to 1e9 N in the env's copy of the scenario).

Episode end: locked (terminated, ``is_success``), collision (terminated, failure), the
time limit = the reference's length + ``settle_time`` (truncated).

``info`` every step: ``is_success``, ``collisions`` (0/1: the episode ends at the first),
``constraint_violations`` (policy steps whose command leaves the ±2 mm XY box, so far;
stays 0), ``qp_failures`` (steps where the QP failed and the last safe command was held),
``r_a``, ``r_f``, ``r_T``, ``r_o`` (= ``r_f``: the task's secondary cost, so that the
``obstacle_cost`` column of ``kgrl train``'s episodes.csv holds the force cost),
``force`` (|f| in N), ``depth_error``, ``lateral_offset``, ``angle_to_lock`` (the lock
monitor's status, true target frame), ``peak_contact_force`` (the largest unfiltered net
contact force on the plug so far, N).

Per-episode uncertainty: each ``reset`` draws the jack's pose error and friction factor
with ``kgrl_drake.tasks.bnc.draw_jack_error(scenario, env.np_random)`` and applies it in the
Context (the pose offset of the jack's ``jack_base`` weld frame, a frame parameter, and the
jack's friction in the SceneGraph context), so the diagram is built once.

    from kgrl_drake.envs.bnc import make_bnc_env
    env = make_bnc_env("kgrl", seed=0)
"""
from __future__ import annotations

import copy
import hashlib
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np

from .drake_env import DrakeEnv

#: KGRL settings of the BNC env (override any with ``make_bnc_env(**{key: value})``).
KGRL_DEFAULTS = {
    "policy_period": 0.05,       # 20 Hz policy over the 1 kHz plant
    "horizon": 10,               # h reference points (0.5 s) per receding-horizon window
    "l": 2.0,                    # SE kernel exp(-l (s_i - s_j)^2), s in seconds (paper)
    "lam": 1.0,                  # λ
    "beta": 1.0,                 # β (null-space weight); γ = λ + β
    "xy_limit": 0.002,           # Eq. 21: |x|, |y| <= 2 mm at every reference point
    # Command shift per axis at |a_j| = 1: on x, y (bounded by the Eq. 21 box) the smallest
    # shift along the trajectory ("min": where the demonstrations agree, e.g. the insertion);
    # on z and the angles (unbounded) the largest ("max").
    "xi_shift": [0.001, 0.001, 0.002, math.radians(10.0), math.radians(2.0), math.radians(2.0)],
    "xi_shift_at": ["min", "min", "max", "max", "max", "max"],
    "xi_scale": None,            # None: calibrated from xi_shift; else 6 numbers (ξ units)
    "settle_time": 1.0,          # s after the reference's end before truncation
    "demo_n": 5,
    "demo_seed": 0,
    "demo_samples": 400,
    "n_components": 8,           # GMM components (BIC's choice on the seed-0 demos; None: BIC)
    "nominal": False,            # True: no jack pose error (every episode nominal)
    "collision_force": None,     # N on the F/T sensor (None: the scenario's monitor.force_threshold)
}
OBS_SCALE = np.array([1.0, 0.01, 0.01, 0.01, math.pi / 2, math.pi / 2, math.pi / 2,
                      1.0, 1.0, 1.0, 10.0, 10.0, 10.0])
OBS_CLIP = 10.0
OBSERVATION_FIELDS = ("t", "x", "y", "z", "a_z", "a_y", "a_x",
                      "tau_x", "tau_y", "tau_z", "f_x", "f_y", "f_z")
INFO_TYPES = {"terminated": bool, "is_success": bool, "collisions": int,
              "constraint_violations": int, "qp_failures": int, "r_a": float, "r_f": float,
              "r_T": float, "r_o": float, "force": float, "depth_error": float,
              "lateral_offset": float, "angle_to_lock": float,
              "peak_contact_force": float}
R_SUCCESS, R_COLLISION, W_ACTION, W_FORCE = 60.0, -50.0, 0.01, 0.01
METHODS = ("kgrl",)


# ---- demonstrations (cached per seed) ------------------------------------------------
_DEMO_CACHE: dict[str, object] = {}


def _source_fingerprint(scenario: dict) -> str:
    """Hash of what the recorded demonstrations depend on: the scenario, the BNC and iiwa
    models, and the code of the BNC task and the Drake systems it uses."""
    root = Path(__file__).resolve().parents[2]
    h = hashlib.sha1(json.dumps(scenario, sort_keys=True, default=str).encode())
    files = (sorted((root / "models" / "bnc").glob("*.sdf"))
             + sorted((root / "models" / "iiwa14").glob("*.sdf"))
             + sorted((root / "kgrl_drake" / "tasks" / "bnc").glob("*.py"))
             + sorted((root / "kgrl_drake" / "systems").glob("*.py")))
    for f in files:
        if f.is_file():
            h.update(f.name.encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


def world_fingerprint(scenario: dict | None = None) -> str:
    """The fingerprint the demonstration cache uses (scenario, models, BNC/systems code):
    two runs with the same value simulate the same world."""
    from kgrl_drake.tasks.bnc import load_scenario

    return _source_fingerprint(load_scenario() if scenario is None else scenario)


def default_cache_dir() -> Path:
    """``$KGRL_DRAKE_CACHE`` or ``~/.cache/kgrl_drake``."""
    env = os.environ.get("KGRL_DRAKE_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "kgrl_drake"


def bnc_demonstrations(seed: int = 0, n: int = 5, n_samples: int = 400, *,
                       scenario: dict | None = None, cache_dir: str | Path | None = None):
    """The BNC demonstrator's recorded demonstrations (``generate_demonstrations``), cached
    in memory and as ``<cache_dir>/bnc_demos/<key>.npz`` (key: seed, n, n_samples and a
    fingerprint of the scenario, the models and the BNC/systems code, so an edited world
    records afresh). ``cache_dir=False`` disables the disk cache."""
    from kgrl_drake.kmp import Demonstrations
    from kgrl_drake.tasks.bnc import generate_demonstrations, load_scenario

    scenario = load_scenario() if scenario is None else scenario
    key = f"s{int(seed)}_n{int(n)}_k{int(n_samples)}_{_source_fingerprint(scenario)}"
    if key in _DEMO_CACHE:
        return _DEMO_CACHE[key]
    path = None
    if cache_dir is not False:
        path = Path(default_cache_dir() if cache_dir is None else cache_dir) / "bnc_demos" / f"{key}.npz"
    if path is not None and path.is_file():
        demos = Demonstrations.load(path)
    else:
        demos = generate_demonstrations(int(n), int(seed), int(n_samples), scenario=scenario)
        if path is not None:
            try:
                demos.save(path)
            except OSError:  # a read-only cache is not an error: the demos are in memory
                pass
    _DEMO_CACHE[key] = demos
    return demos


def kinematic_demonstrations(n: int = 5, seed: int = 0, n_samples: int = 400):
    """The demonstrator's *planned* poses instead of its recorded ones: the same seeded
    human-like waypoints as ``generate_demonstrations`` (first-order hold, in the target
    frame), sampled at ``n_samples`` points, without simulating. Seconds faster; for tests
    and quick experiments. Unlike the recorded poses they include the commanded 0.8 mm push
    past the seat."""
    from kgrl_drake.kmp import Demonstrations
    from kgrl_drake.tasks.bnc import POSE_NAMES, scripted_waypoints

    if isinstance(n, bool) or int(n) != n or n < 1:
        raise ValueError(f"n: expected a positive integer, got {n!r}")
    if isinstance(n_samples, bool) or int(n_samples) != n_samples or n_samples < 2:
        raise ValueError(f"n_samples: expected an integer >= 2, got {n_samples!r}")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xD3305]))
    S, ETA = [], []
    for _ in range(int(n)):
        times, poses = scripted_waypoints(rng)
        s = np.linspace(0.0, float(times[-1]), int(n_samples))
        S.append(s)
        ETA.append(np.stack([np.interp(s, times, poses[:, k]) for k in range(6)], axis=1))
    return Demonstrations(np.stack(S), np.stack(ETA), POSE_NAMES, "t")


# ---- the LfD models --------------------------------------------------------------------
@dataclass(frozen=True)
class BncKgrlModels:
    """Everything learned from the demonstrations.

    ``mean_command`` (N, 6): the KGRL mean, the command at a = 0 (ξ_n = μ_n);
    ``lckmp_command`` (N, 6): the LC-KMP command (β = 0, same constraints) for reference;
    ``kmp_mean`` (N, 6): the vanilla KMP mean (no constraints, no null space);
    ``null_space_gain`` (N, 6): d command_j / d ξ_j per reference point and axis.
    """

    demonstrations: object
    reference: object
    stepper: object
    xi_scale: np.ndarray
    null_space_gain: np.ndarray
    mean_command: np.ndarray
    lckmp_command: np.ndarray
    kmp_mean: np.ndarray
    period: float

    @property
    def n_steps(self) -> int:
        return self.reference.n_points

    def xi(self, n: int, action) -> np.ndarray:
        """ξ_n = μ_n + diag(xi_scale) a."""
        n = min(int(n), self.n_steps - 1)
        return self.reference.mu[n] + self.xi_scale * np.asarray(action, float)


_MODEL_CACHE: dict[str, BncKgrlModels] = {}


def box_constraints(n_points: int, xy_limit: float):
    """Eq. 21: g = ±e_x, ±e_y (6D, zero on z and the angles), c = −xy_limit, every point."""
    g = np.zeros((4, 6))
    g[0, 0], g[1, 0], g[2, 1], g[3, 1] = 1.0, -1.0, 1.0, -1.0
    G = np.tile(g[None], (n_points, 1, 1))
    c = np.full((n_points, 4), -float(xy_limit))
    return G, c


def fit_bnc_kgrl(cfg: dict, scenario: dict, demonstrations=None, *,
                 cache_key: str | None = None) -> BncKgrlModels:
    """Demonstrations → GMR reference on the policy grid → stepper (Eq. 21) → calibration.

    ``cfg``: a full ``KGRL_DEFAULTS``-shaped dict; ``demonstrations``: None records (or
    loads from the cache) the demonstrator's; ``cache_key``: keep the result in this
    process under that key (only used when ``demonstrations`` is None)."""
    from kgrl_drake.kmp import RecedingHorizonStepper, ReferenceTrajectory, lcns_kmp_predict

    period = float(cfg["policy_period"])
    key = cache_key if demonstrations is None else None
    if key is not None and key in _MODEL_CACHE:
        return _MODEL_CACHE[key]
    if demonstrations is None:
        demonstrations = bnc_demonstrations(cfg["demo_seed"], cfg["demo_n"], cfg["demo_samples"],
                                            scenario=scenario)
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1):  # small matrices: BLAS threads only oversubscribe the cores
        return _fit(cfg, demonstrations, period, key, RecedingHorizonStepper,
                    ReferenceTrajectory, lcns_kmp_predict)


def _fit(cfg, demonstrations, period, key, RecedingHorizonStepper, ReferenceTrajectory,
         lcns_kmp_predict) -> BncKgrlModels:
    t_end = float(np.mean(demonstrations.s[:, -1]))
    grid = np.arange(0.0, t_end + 1e-9, period)
    ref = ReferenceTrajectory.from_demonstrations(demonstrations, n_components=cfg["n_components"],
                                                  s_query=grid, seed=int(cfg["demo_seed"]))
    N = ref.n_points
    G, c = box_constraints(N, cfg["xy_limit"])
    kw = dict(l=float(cfg["l"]), lam=float(cfg["lam"]))
    stepper = RecedingHorizonStepper(ref.s, ref.mu, ref.sigma, horizon=int(cfg["horizon"]),
                                     beta=float(cfg["beta"]), G=G, c=c, **kw)
    lckmp = RecedingHorizonStepper(ref.s, ref.mu, ref.sigma, horizon=int(cfg["horizon"]),
                                   beta=0.0, G=G, c=c, **kw)
    mean_cmd = np.zeros((N, 6))
    lc_cmd = np.zeros((N, 6))
    gain = np.zeros((N, 6))
    for n in range(N):
        mean_cmd[n] = stepper.step(n, ref.mu[n]).command
        lc_cmd[n] = lckmp.step(n, ref.mu[n]).command
        for j in range(6):
            xi = ref.mu[n].copy()
            xi[j] += 1.0
            gain[n, j] = abs(float(stepper.step(n, xi).command[j]) - mean_cmd[n, j])
    if cfg["xi_scale"] is not None:
        xi_scale = np.asarray(cfg["xi_scale"], float).reshape(6)
    else:
        shift = np.asarray(cfg["xi_shift"], float).reshape(6)
        ref_gain = np.array([gain[:, j].min() if at == "min" else gain[:, j].max()
                             for j, at in enumerate(cfg["xi_shift_at"])])
        if np.any(ref_gain <= 0):
            raise ValueError(f"xi_shift: the null space has no gain on axes "
                             f"{np.flatnonzero(ref_gain <= 0).tolist()} (zero demonstration "
                             f"variance)")
        xi_scale = shift / ref_gain
    kmp_mean = lcns_kmp_predict(ref.s, ref.mu, ref.sigma, ref.s, **kw)
    models = BncKgrlModels(demonstrations, ref, stepper, xi_scale, gain, mean_cmd, lc_cmd,
                           np.asarray(kmp_mean), period)
    if key is not None:
        _MODEL_CACHE[key] = models
    return models


# ---- Drake systems -------------------------------------------------------------------
def _systems():
    """The env's LeafSystems (defined lazily: pydrake loads only when an env is built)."""
    from pydrake.systems.framework import BasicVector, LeafSystem

    class KgrlXi(LeafSystem):
        """Input ``actions`` (6, in [-1, 1]); output ``xi`` (6) = μ_{n(t)} + diag(xi_scale) a,
        n(t) = min(round(t / period), N − 1): the null-space target of Eq. 17 at s_n."""

        def __init__(self, mu: np.ndarray, xi_scale: np.ndarray, period: float):
            super().__init__()
            self._mu = np.asarray(mu, float)
            self._scale = np.asarray(xi_scale, float)
            self._period = float(period)
            self._a = self.DeclareVectorInputPort("actions", 6)
            self.DeclareVectorOutputPort("xi", 6, self._calc)

        def _calc(self, context, output: BasicVector) -> None:
            n = min(int(round(context.get_time() / self._period)), len(self._mu) - 1)
            output.SetFromVector(self._mu[n] + self._scale * self._a.Eval(context))

    class CommandInterpolator(LeafSystem):
        """Input ``command`` (6, piecewise constant at the policy period); outputs
        ``desired_pose`` (6), a linear ramp from the previous target to the latest command
        over one period, and ``desired_pose_rate`` (6), its slope (zero once reached).

        State [previous (6), target (6), ramp start time]; the periodic update runs
        ``offset`` seconds after the KMP's, so it picks up the command of the same period.
        """

        def __init__(self, initial: np.ndarray, period: float, offset: float):
            super().__init__()
            self._period = float(period)
            self._cmd = self.DeclareVectorInputPort("command", 6)
            x0 = np.concatenate([initial, initial, [0.0]])
            self._state = self.DeclareDiscreteState(x0)
            self.DeclarePeriodicDiscreteUpdateEvent(self._period, float(offset), self._update)
            self.DeclareVectorOutputPort("desired_pose", 6, self._calc_pose,
                                         prerequisites_of_calc={self.xd_ticket(), self.time_ticket()})
            self.DeclareVectorOutputPort("desired_pose_rate", 6, self._calc_rate,
                                         prerequisites_of_calc={self.xd_ticket(), self.time_ticket()})

        def _ramp(self, context):
            x = context.get_discrete_state(self._state).get_value()
            prev, target, t0 = x[:6], x[6:12], x[12]
            s = min(max((context.get_time() - t0) / self._period, 0.0), 1.0)
            return prev, target, s

        def _update(self, context, discrete_state) -> None:
            prev, target, s = self._ramp(context)
            now = prev + s * (target - prev)
            discrete_state.get_mutable_vector(self._state).set_value(
                np.concatenate([now, self._cmd.Eval(context), [context.get_time()]]))

        def _calc_pose(self, context, output: BasicVector) -> None:
            prev, target, s = self._ramp(context)
            output.SetFromVector(prev + s * (target - prev))

        def _calc_rate(self, context, output: BasicVector) -> None:
            prev, target, s = self._ramp(context)
            output.SetFromVector((target - prev) / self._period if s < 1.0 else np.zeros(6))

    class BncKgrlMonitor(LeafSystem):
        """Observation, reward (Eq. 22-23) and info of the BNC KGRL env (see the module).

        Inputs: ``actions`` (6), ``command`` (6), ``kmp_status`` (3), ``plug_pose`` (6),
        ``wrench`` (6), ``locked`` (1), ``lock_status`` (4), ``arm_collision`` (1),
        ``contact_stats`` (6). Outputs: ``observations`` (13), ``reward`` (1), ``info``
        (len(INFO_TYPES)). State: [violations, qp_failures] of the commands of the
        finished policy steps, counted at each policy update after t = 0, and the
        force-collision latch, updated every ``sensor_period``.
        """

        def __init__(self, period: float, horizon_time: float, xy_limit: float,
                     max_force_index: int, collision_force: float, sensor_period: float):
            super().__init__()
            self._fmax = float(collision_force)
            self._horizon = float(horizon_time)
            self._xy = float(xy_limit)
            self._max_force = int(max_force_index)
            self._in = {name: self.DeclareVectorInputPort(name, size) for name, size in (
                ("actions", 6), ("command", 6), ("kmp_status", 3), ("plug_pose", 6),
                ("wrench", 6), ("locked", 1), ("lock_status", 4), ("arm_collision", 1),
                ("contact_stats", 6))}
            self._state = self.DeclareDiscreteState(np.zeros(2))
            self.DeclarePeriodicDiscreteUpdateEvent(float(period), 0.0, self._update)
            self._latch = self.DeclareDiscreteState(np.zeros(1))
            self.DeclarePeriodicDiscreteUpdateEvent(float(sensor_period), 0.0, self._update_latch)
            self.DeclareVectorOutputPort("observations", len(OBSERVATION_FIELDS), self._calc_obs)
            self.DeclareVectorOutputPort("reward", 1, self._calc_reward)
            self.DeclareVectorOutputPort("info", len(INFO_TYPES), self._calc_info)

        def _u(self, context, name):
            return self._in[name].Eval(context)

        def _violates(self, context) -> tuple[float, float]:
            cmd = self._u(context, "command")
            bad = float(np.any(np.abs(cmd[:2]) > self._xy + 1e-6))
            return bad, float(self._u(context, "kmp_status")[1] > 0.5)

        def _update(self, context, discrete_state) -> None:
            if context.get_time() <= 0.0:
                return  # the command before the first update is the default, not a step's
            x = context.get_discrete_state(self._state).get_value()
            discrete_state.get_mutable_vector(self._state).set_value(
                x + np.array(self._violates(context)))

        def _force_over(self, context) -> bool:
            return float(np.linalg.norm(self._u(context, "wrench")[3:])) > self._fmax

        def _update_latch(self, context, discrete_state) -> None:
            if self._force_over(context):
                discrete_state.get_mutable_vector(self._latch).SetAtIndex(0, 1.0)

        def _terms(self, context):
            a = self._u(context, "actions")
            f = self._u(context, "wrench")
            collided = (self._u(context, "arm_collision")[0] > 0.5
                        or context.get_discrete_state(self._latch).GetAtIndex(0) > 0.5
                        or self._force_over(context))
            locked = self._u(context, "locked")[0] > 0.5
            r_T = R_COLLISION if collided else (R_SUCCESS if locked else 0.0)
            return -W_ACTION * float(a @ a), -W_FORCE * float(f @ f), r_T, collided, locked, f

        def _calc_obs(self, context, output: BasicVector) -> None:
            q = np.concatenate([[context.get_time() / self._horizon], self._u(context, "plug_pose"),
                                self._u(context, "wrench")]) / OBS_SCALE
            output.SetFromVector(np.clip(q, -OBS_CLIP, OBS_CLIP))

        def _calc_reward(self, context, output: BasicVector) -> None:
            r_a, r_f, r_T, *_ = self._terms(context)
            output.SetAtIndex(0, r_a + r_f + r_T)

        def _calc_info(self, context, output: BasicVector) -> None:
            r_a, r_f, r_T, collided, locked, f = self._terms(context)
            viol, fails = context.get_discrete_state(self._state).get_value()
            now_v, now_f = self._violates(context) if context.get_time() > 0 else (0.0, 0.0)
            status = self._u(context, "lock_status")
            values = {"terminated": float(collided or locked),
                      "is_success": float(locked and not collided),
                      "collisions": float(collided), "constraint_violations": viol + now_v,
                      "qp_failures": fails + now_f, "r_a": r_a, "r_f": r_f, "r_T": r_T,
                      "r_o": r_f, "force": float(np.linalg.norm(f[3:])),
                      "depth_error": status[0], "lateral_offset": status[1],
                      "angle_to_lock": status[3],
                      "peak_contact_force": self._u(context, "contact_stats")[self._max_force]}
            output.SetFromVector(np.array([values[k] for k in INFO_TYPES]))

    return KgrlXi, CommandInterpolator, BncKgrlMonitor


# ---- the env ---------------------------------------------------------------------------
def _split_overrides(overrides: dict) -> tuple[dict, dict]:
    cfg = copy.deepcopy(KGRL_DEFAULTS)
    scenario_overrides = {}
    for key, value in overrides.items():
        if key in cfg:
            cfg[key] = value
        else:
            scenario_overrides[key] = value
    for name in ("policy_period", "l", "lam", "xy_limit", "settle_time") + (
            ("collision_force",) if cfg["collision_force"] is not None else ()):
        v = cfg[name]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            if not (name == "settle_time" and v == 0):
                raise ValueError(f"{name}: must be a positive number, got {v!r}")
    if isinstance(cfg["beta"], bool) or not isinstance(cfg["beta"], (int, float)) or cfg["beta"] <= 0:
        raise ValueError(f"beta: KGRL needs a null space, beta > 0; got {cfg['beta']!r}")
    for name in ("horizon", "demo_n", "demo_samples"):
        v = cfg[name]
        if isinstance(v, bool) or int(v) != v or v < 1:
            raise ValueError(f"{name}: must be an int >= 1, got {v!r}")
    at = cfg["xi_shift_at"]
    if (not isinstance(at, (list, tuple)) or len(at) != 6
            or any(v not in ("min", "max") for v in at)):
        raise ValueError(f"xi_shift_at: expected 6 of 'min'/'max', got {at!r}")
    for name in ("xi_shift",) + (("xi_scale",) if cfg["xi_scale"] is not None else ()):
        arr = np.asarray(cfg[name], float)
        if arr.shape != (6,) or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
            raise ValueError(f"{name}: expected 6 positive numbers [x y z a_z a_y a_x], "
                             f"got {cfg[name]!r}")
    return cfg, scenario_overrides


class BncKgrlEnv(DrakeEnv):
    """KGRL on the BNC insertion (see the module docstring for spaces, reward and info).

    Args:
        method: only ``"kgrl"`` (the residual baselines are the narrow-passage study's).
        scenario: a BNC scenario path, a loaded scenario dict, or None (the default YAML).
        seed: seeds the first reset (the jack error draws) and the action space.
        demonstrations: a ``Demonstrations`` to learn from instead of recording the
            demonstrator's (e.g. a file loaded with ``Demonstrations.load``).
        jack_error: a fixed ``JackError`` for every episode (overrides the draws).
        overrides: keys of ``KGRL_DEFAULTS``; any other key is a scenario override
            (``load_scenario`` syntax, e.g. ``uncertainty__xy_sigma=0.001``).
    """

    def __init__(self, method: str = "kgrl", *, scenario=None, seed: int | None = None,
                 render_mode: str | None = None, demonstrations=None, jack_error=None,
                 **overrides):
        from pydrake.math import RigidTransform, RotationMatrix
        from pydrake.systems.framework import DiagramBuilder

        from kgrl_drake.systems.lcnskmp_system import LcNsKmpSystem
        from kgrl_drake.tasks.bnc import JackError, build_bnc_diagram, load_scenario
        from kgrl_drake.tasks.bnc.contact_stats import STATS_NAMES

        m = str(method).lower().replace("_", "-")
        if m not in METHODS:
            raise ValueError(f"method: the BNC env implements {METHODS}, got {method!r}")
        if render_mode is not None:
            raise ValueError(f"render_mode: this env does not render, got {render_mode!r}")
        if jack_error is not None and not isinstance(jack_error, JackError):
            raise TypeError(f"jack_error: expected a JackError, got {type(jack_error).__name__}")
        cfg, sc_over = _split_overrides(overrides)
        if isinstance(scenario, dict):
            if sc_over:
                raise ValueError(f"overrides: unknown keys {sorted(sc_over)} (give a scenario "
                                 f"path or None to override scenario fields)")
            from kgrl_drake.tasks.bnc import validate_scenario
            sc = validate_scenario(scenario)
        else:
            sc = load_scenario(scenario, **sc_over)
        if sc["driver"] != "arm":
            raise ValueError(f"scenario field 'driver': the KGRL env needs the arm (its wrench "
                             f"sensor and collision monitor), got {sc['driver']!r}")
        cache_key = None
        if demonstrations is None:
            cache_key = json.dumps([_source_fingerprint(sc), {
                k: v for k, v in cfg.items() if k not in ("nominal", "settle_time",
                                                          "collision_force")}],
                sort_keys=True, default=str)
        if cfg["collision_force"] is None:
            cfg["collision_force"] = float(sc["monitor"]["force_threshold"])
        self.method, self.scenario, self.config = m, sc, cfg
        self.models = fit_bnc_kgrl(cfg, sc, demonstrations, cache_key=cache_key)
        self.fixed_jack_error = jack_error
        self.jack_error = None
        models, period = self.models, float(cfg["policy_period"])
        N = models.n_steps
        self.horizon_time = N * period + float(cfg["settle_time"])
        max_steps = int(round(self.horizon_time / period))

        world_sc = copy.deepcopy(sc)
        world_sc["monitor"]["force_threshold"] = 1e9  # the env detects force collisions itself
        bnc = build_bnc_diagram(world_sc, start_pose=models.mean_command[0])
        self.bnc = bnc
        KgrlXi, CommandInterpolator, BncKgrlMonitor = _systems()
        builder = DiagramBuilder()
        world = builder.AddNamedSystem("bnc_world", bnc.diagram)
        xi = builder.AddNamedSystem("kgrl_xi", KgrlXi(models.reference.mu, models.xi_scale, period))
        kmp = builder.AddNamedSystem("lcns_kmp", LcNsKmpSystem(models.stepper, period))
        interp = builder.AddNamedSystem("command_interpolator", CommandInterpolator(
            models.mean_command[0], period, offset=sc["plant"]["time_step"]))
        monitor = builder.AddNamedSystem("bnc_kgrl_monitor", BncKgrlMonitor(
            period, self.horizon_time, cfg["xy_limit"], STATS_NAMES.index("max_force"),
            cfg["collision_force"], sc["plant"]["time_step"]))
        builder.Connect(xi.GetOutputPort("xi"), kmp.get_xi_input_port())
        builder.Connect(kmp.get_command_output_port(), interp.GetInputPort("command"))
        builder.Connect(interp.GetOutputPort("desired_pose"), world.GetInputPort("desired_pose"))
        builder.Connect(interp.GetOutputPort("desired_pose_rate"),
                        world.GetInputPort("desired_pose_rate"))
        builder.ConnectInput(builder.ExportInput(xi.GetInputPort("actions"), "actions"),
                             monitor.GetInputPort("actions"))
        builder.Connect(kmp.get_command_output_port(), monitor.GetInputPort("command"))
        builder.Connect(kmp.get_status_output_port(), monitor.GetInputPort("kmp_status"))
        for name in ("plug_pose", "wrench", "locked", "lock_status", "arm_collision",
                     "contact_stats"):
            builder.Connect(world.GetOutputPort(name), monitor.GetInputPort(name))
        for name in ("observations", "reward", "info"):
            builder.ExportOutput(monitor.GetOutputPort(name), name)
        builder.ExportOutput(kmp.get_command_output_port(), "command")
        builder.ExportOutput(kmp.get_status_output_port(), "kmp_status")
        builder.ExportOutput(interp.GetOutputPort("desired_pose"), "desired_pose")
        builder.ExportOutput(world.GetOutputPort("plug_pose"), "plug_pose")
        diagram = builder.Build()
        diagram.set_name("bnc_kgrl")

        # The jack's weld frame (a frame parameter) and its geometries (friction).
        plant = bnc.plant
        jack = plant.GetModelInstanceByName("bnc_jack")
        child = sc["jack"]["child_frame"].split("::")
        self._jack_frame = plant.GetFrameByName(child[1], plant.GetModelInstanceByName(child[0]))
        self._X_body_base0 = self._jack_frame.GetFixedPoseInBodyFrame()
        jk = sc["jack"]
        self._X_PC_nom = RigidTransform(RotationMatrix.MakeZRotation(math.radians(jk["nominal_yaw_deg"])),
                                        [*jk["nominal_xy"], 0.0])
        self._jack_geometries = [gid for b in plant.GetBodyIndices(jack)
                                 for gid in plant.GetCollisionGeometriesForBody(plant.get_body(b))]
        self._mu = float(jk["mu"])
        self.action_scale = (f"xi = mu_n + {np.array2string(models.xi_scale, precision=4)} * a "
                             f"(largest command shift per axis at |a| = 1: "
                             f"{np.array2string(np.asarray(cfg['xi_shift']), precision=4)})")
        high = np.full(len(OBSERVATION_FIELDS), OBS_CLIP, dtype=np.float32)
        super().__init__(diagram, action_space=gym.spaces.Box(-1.0, 1.0, (6,), dtype=np.float32),
                         observation_space=gym.spaces.Box(-high, high, dtype=np.float32),
                         time_step=period, max_episode_steps=max_steps, info_types=INFO_TYPES,
                         reset_state=self._reset_state, seed=seed)

    # ---- per-episode uncertainty -------------------------------------------------------
    def apply_jack_error(self, context, error) -> None:
        """Move the jack by ``error`` (a ``JackError``, board frame) and scale its friction,
        in ``context`` (the env's root context)."""
        from pydrake.geometry import ProximityProperties, RoleAssign
        from pydrake.math import RigidTransform, RotationMatrix
        from pydrake.multibody.plant import CoulombFriction

        jk = self.scenario["jack"]
        X_PC_err = RigidTransform(RotationMatrix.MakeZRotation(math.radians(jk["nominal_yaw_deg"])
                                                                + error.dyaw),
                                  [jk["nominal_xy"][0] + error.dx, jk["nominal_xy"][1] + error.dy, 0.0])
        # The weld fixes jack_base at X_PC_nom in the board; the jack body then sits at
        # X_PC_nom X_base_body. Moving jack_base inside the body to
        # X_body_base0 X_PC_err^-1 X_PC_nom puts the body at X_PC_err X_base0_body.
        X_body_base = self._X_body_base0 @ X_PC_err.inverse() @ self._X_PC_nom
        plant_ctx = self.bnc.plant.GetMyMutableContextFromRoot(context)
        self._jack_frame.SetPoseInParentFrame(plant_ctx, X_body_base)
        sg = self.bnc.scene_graph
        sg_ctx = sg.GetMyMutableContextFromRoot(context)
        inspector = sg.model_inspector()
        mu = self._mu * error.friction_scale
        for gid in self._jack_geometries:
            props = ProximityProperties(inspector.GetProximityProperties(gid))
            props.UpdateProperty("material", "coulomb_friction", CoulombFriction(mu, mu))
            sg.AssignRole(sg_ctx, self.bnc.plant.get_source_id(), gid, props, RoleAssign.kReplace)

    def _reset_state(self, context, np_random) -> None:
        from kgrl_drake.tasks.bnc import JackError, draw_jack_error

        if self.fixed_jack_error is not None:
            error = self.fixed_jack_error
        elif self.config["nominal"]:
            error = JackError()
        else:
            error = draw_jack_error(self.scenario, np_random)
        self.jack_error = error
        self.apply_jack_error(context, error)
        self.bnc.set_initial_pose(context, self.models.mean_command[0])

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = super().reset(seed=seed, options=options)
        info["jack_error"] = self.jack_error.as_dict()
        return obs, info


def make_bnc_env(method: str = "kgrl", *, seed: int | None = None, scenario=None,
                 **overrides) -> BncKgrlEnv:
    """The BNC env for ``method`` (``"kgrl"``); the factory signature of
    ``kgrl_drake.rl.envs`` (``factory(method, *, seed, **env_kwargs)``), so
    ``kgrl train --task kgrl_drake.envs.bnc:make_bnc_env`` works."""
    return BncKgrlEnv(method, scenario=scenario, seed=seed, **overrides)


__all__ = ["BncKgrlEnv", "make_bnc_env", "bnc_demonstrations", "world_fingerprint", "kinematic_demonstrations",
           "fit_bnc_kgrl",
           "BncKgrlModels", "KGRL_DEFAULTS", "INFO_TYPES", "OBSERVATION_FIELDS", "OBS_SCALE",
           "box_constraints"]
