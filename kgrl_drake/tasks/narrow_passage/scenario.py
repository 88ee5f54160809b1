"""The narrow-passage scenario: ``diagrams/narrow_passage.yaml`` parsed into checked dataclasses.

Every field is validated on load; an error names the field by its YAML path, e.g.
``narrow_passage.goal.tolerance: must be > 0, got -1``. Unknown fields are errors too, so
a typo never silently falls back to a default.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

DEFAULT_SCENARIO = Path(__file__).resolve().parents[3] / "diagrams" / "narrow_passage.yaml"


class ScenarioError(ValueError):
    """A scenario field is missing, unknown or out of range; the message names it."""


@dataclass(frozen=True)
class Wall:
    name: str
    center: np.ndarray  # (2,)
    size: np.ndarray  # (2,) full extents
    passage: bool = False

    @property
    def lo(self) -> np.ndarray:
        return self.center - self.size / 2

    @property
    def hi(self) -> np.ndarray:
        return self.center + self.size / 2


@dataclass(frozen=True)
class PlantParams:
    time_step: float
    robot_radius: float
    robot_mass: float
    kp: float
    kd: float
    effort_limit: float
    contact_stiffness: float
    contact_dissipation: float
    friction: float


@dataclass(frozen=True)
class Scenario:
    policy_period: float
    episode_steps: int
    plant: PlantParams
    start: np.ndarray
    init_noise: float
    goal: np.ndarray
    goal_tolerance: float
    walls: tuple[Wall, ...]
    obstacle_center: np.ndarray
    obstacle_radius: float
    restricted_x_min: float
    restricted_tolerance: float
    blocked_steps: int
    blocked_tracking_error: float
    blocked_min_motion: float
    action_weight: float
    obstacle_weight: float
    obstacle_margin: float
    success_reward: float
    demo_n: int
    demo_seed: int
    demo_n_samples: int
    via_point: np.ndarray
    lateral_spread: float
    kmp: dict = field(default_factory=dict)
    methods: dict = field(default_factory=dict)

    @property
    def passage_walls(self) -> tuple[Wall, ...]:
        return tuple(w for w in self.walls if w.passage)

    @property
    def passage_gap(self) -> tuple[float, float, float, float]:
        """(x_lo, x_hi, y_lo, y_hi) of the free gap between the passage walls."""
        pw = sorted(self.passage_walls, key=lambda w: w.center[0])
        return (float(pw[0].hi[0]), float(pw[1].lo[0]), float(pw[0].lo[1]), float(pw[0].hi[1]))


# ---- field readers -------------------------------------------------------------------
def _take(d: Mapping, key: str, path: str) -> Any:
    if not isinstance(d, Mapping):
        raise ScenarioError(f"{path}: expected a mapping, got {type(d).__name__}")
    if key not in d:
        raise ScenarioError(f"{path}.{key}: missing")
    return d[key]


def _no_extra(d: Mapping, allowed: set[str], path: str) -> None:
    extra = sorted(set(d) - allowed)
    if extra:
        raise ScenarioError(f"{path}.{extra[0]}: unknown field (allowed: {sorted(allowed)})")


def _num(d, key, path, *, gt=None, ge=None, integer=False) -> float:
    v = _take(d, key, path)
    name = f"{path}.{key}"
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ScenarioError(f"{name}: expected a number, got {v!r}")
    if not np.isfinite(v):
        raise ScenarioError(f"{name}: must be finite, got {v!r}")
    if integer and int(v) != v:
        raise ScenarioError(f"{name}: expected an integer, got {v!r}")
    if gt is not None and not v > gt:
        raise ScenarioError(f"{name}: must be > {gt}, got {v!r}")
    if ge is not None and not v >= ge:
        raise ScenarioError(f"{name}: must be >= {ge}, got {v!r}")
    return int(v) if integer else float(v)


def _vec(d, key, path, n=2) -> np.ndarray:
    v = _take(d, key, path)
    name = f"{path}.{key}"
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise ScenarioError(f"{name}: expected {n} numbers, got {v!r}") from None
    if a.shape != (n,):
        raise ScenarioError(f"{name}: expected {n} numbers, got {v!r}")
    if not np.all(np.isfinite(a)):
        raise ScenarioError(f"{name}: must be finite, got {v!r}")
    return a


def scenario_from_dict(raw: Mapping) -> Scenario:
    """Build a checked :class:`Scenario` from the parsed YAML mapping."""
    root = "narrow_passage"
    d = _take(raw, root, "scenario")
    _no_extra(d, {"policy_period", "episode_steps", "plant", "start", "init_noise", "goal",
                  "walls", "obstacle", "restricted_zone", "blocked", "reward",
                  "demonstrations", "kmp", "methods"}, root)
    p = _take(d, "plant", root)
    pp = f"{root}.plant"
    _no_extra(p, {"time_step", "robot_radius", "robot_mass", "kp", "kd", "effort_limit",
                  "contact_stiffness", "contact_dissipation", "friction"}, pp)
    plant = PlantParams(
        time_step=_num(p, "time_step", pp, gt=0), robot_radius=_num(p, "robot_radius", pp, gt=0),
        robot_mass=_num(p, "robot_mass", pp, gt=0), kp=_num(p, "kp", pp, gt=0),
        kd=_num(p, "kd", pp, ge=0), effort_limit=_num(p, "effort_limit", pp, gt=0),
        contact_stiffness=_num(p, "contact_stiffness", pp, gt=0),
        contact_dissipation=_num(p, "contact_dissipation", pp, ge=0),
        friction=_num(p, "friction", pp, ge=0))
    period = _num(d, "policy_period", root, gt=0)
    ratio = period / plant.time_step
    if abs(ratio - round(ratio)) > 1e-9:
        raise ScenarioError(f"{root}.policy_period: must be a multiple of plant.time_step "
                            f"({plant.time_step}), got {period}")

    g = _take(d, "goal", root)
    _no_extra(g, {"position", "tolerance"}, f"{root}.goal")
    walls_raw = _take(d, "walls", root)
    if not isinstance(walls_raw, list) or not walls_raw:
        raise ScenarioError(f"{root}.walls: expected a non-empty list of boxes")
    walls = []
    names = set()
    for i, w in enumerate(walls_raw):
        wp = f"{root}.walls[{i}]"
        _no_extra(w, {"name", "center", "size", "passage"}, wp)
        name = str(_take(w, "name", wp))
        if name in names:
            raise ScenarioError(f"{wp}.name: duplicate wall name {name!r}")
        names.add(name)
        size = _vec(w, "size", wp)
        if np.any(size <= 0):
            raise ScenarioError(f"{wp}.size: both extents must be > 0, got {size.tolist()}")
        passage = w.get("passage", False)
        if not isinstance(passage, bool):
            raise ScenarioError(f"{wp}.passage: expected true/false, got {passage!r}")
        walls.append(Wall(name, _vec(w, "center", wp), size, passage))
    if sum(w.passage for w in walls) != 2:
        raise ScenarioError(f"{root}.walls: exactly two walls must have passage: true "
                            f"(the two sides of the gap), got {sum(w.passage for w in walls)}")

    o = _take(d, "obstacle", root)
    _no_extra(o, {"center", "radius"}, f"{root}.obstacle")
    rz = _take(d, "restricted_zone", root)
    _no_extra(rz, {"x_min", "tolerance"}, f"{root}.restricted_zone")
    b = _take(d, "blocked", root)
    _no_extra(b, {"steps", "tracking_error", "min_motion"}, f"{root}.blocked")
    r = _take(d, "reward", root)
    _no_extra(r, {"action_weight", "obstacle_weight", "obstacle_margin", "success_reward"},
              f"{root}.reward")
    dm = _take(d, "demonstrations", root)
    _no_extra(dm, {"n", "seed", "n_samples", "via_point", "lateral_spread"},
              f"{root}.demonstrations")
    kmp = dict(_take(d, "kmp", root))
    _no_extra(kmp, {"l", "lam", "beta", "horizon", "n_components"}, f"{root}.kmp")
    for key in ("l", "lam"):
        _num(kmp, key, f"{root}.kmp", gt=0)
    _num(kmp, "beta", f"{root}.kmp", gt=0)
    _num(kmp, "horizon", f"{root}.kmp", ge=1, integer=True)
    if kmp.get("n_components") is not None:
        _num(kmp, "n_components", f"{root}.kmp", ge=1, integer=True)
    methods = copy.deepcopy(dict(_take(d, "methods", root)))
    _no_extra(methods, {"kgrl", "residual", "safe_residual"}, f"{root}.methods")
    mk = _take(methods, "kgrl", f"{root}.methods")
    _no_extra(mk, {"xi_scale", "g", "c"}, f"{root}.methods.kgrl")
    if mk.get("xi_scale") is not None:
        _num(mk, "xi_scale", f"{root}.methods.kgrl", gt=0)
    _vec(mk, "g", f"{root}.methods.kgrl")
    _num(mk, "c", f"{root}.methods.kgrl")
    mr = _take(methods, "residual", f"{root}.methods")
    _no_extra(mr, {"scale"}, f"{root}.methods.residual")
    _num(mr, "scale", f"{root}.methods.residual", gt=0)
    ms = _take(methods, "safe_residual", f"{root}.methods")
    _no_extra(ms, {"scale", "margin"}, f"{root}.methods.safe_residual")
    _num(ms, "scale", f"{root}.methods.safe_residual", gt=0)
    _num(ms, "margin", f"{root}.methods.safe_residual", ge=0)

    sc = Scenario(
        policy_period=period,
        episode_steps=_num(d, "episode_steps", root, ge=1, integer=True),
        plant=plant, start=_vec(d, "start", root),
        init_noise=_num(d, "init_noise", root, ge=0),
        goal=_vec(g, "position", f"{root}.goal"),
        goal_tolerance=_num(g, "tolerance", f"{root}.goal", gt=0),
        walls=tuple(walls),
        obstacle_center=_vec(o, "center", f"{root}.obstacle"),
        obstacle_radius=_num(o, "radius", f"{root}.obstacle", gt=0),
        restricted_x_min=_num(rz, "x_min", f"{root}.restricted_zone"),
        restricted_tolerance=_num(rz, "tolerance", f"{root}.restricted_zone", ge=0),
        blocked_steps=_num(b, "steps", f"{root}.blocked", ge=1, integer=True),
        blocked_tracking_error=_num(b, "tracking_error", f"{root}.blocked", gt=0),
        blocked_min_motion=_num(b, "min_motion", f"{root}.blocked", gt=0),
        action_weight=_num(r, "action_weight", f"{root}.reward", ge=0),
        obstacle_weight=_num(r, "obstacle_weight", f"{root}.reward", ge=0),
        obstacle_margin=_num(r, "obstacle_margin", f"{root}.reward", gt=0),
        success_reward=_num(r, "success_reward", f"{root}.reward", ge=0),
        demo_n=_num(dm, "n", f"{root}.demonstrations", ge=2, integer=True),
        demo_seed=_num(dm, "seed", f"{root}.demonstrations", ge=0, integer=True),
        demo_n_samples=_num(dm, "n_samples", f"{root}.demonstrations", ge=10, integer=True),
        via_point=_vec(dm, "via_point", f"{root}.demonstrations"),
        lateral_spread=_num(dm, "lateral_spread", f"{root}.demonstrations", ge=0),
        kmp=kmp, methods=methods)
    _check_geometry(sc, root)
    return sc


def _inside_any_wall(sc: Scenario, p: np.ndarray, inflate: float) -> str | None:
    for w in sc.walls:
        if np.all(p > w.lo - inflate) and np.all(p < w.hi + inflate):
            return w.name
    return None


def _check_geometry(sc: Scenario, root: str) -> None:
    r = sc.plant.robot_radius
    name = _inside_any_wall(sc, sc.start, r + sc.init_noise)
    if name:
        raise ScenarioError(f"{root}.start: the robot would start inside wall {name!r}")
    name = _inside_any_wall(sc, sc.goal, r)
    if name:
        raise ScenarioError(f"{root}.goal.position: inside wall {name!r}")
    if sc.start[0] + r >= sc.restricted_x_min:
        raise ScenarioError(f"{root}.start: inside the restricted zone x >= {sc.restricted_x_min}")
    pw = sorted(sc.passage_walls, key=lambda w: w.center[0])
    if not np.allclose([pw[0].lo[1], pw[0].hi[1]], [pw[1].lo[1], pw[1].hi[1]]):
        raise ScenarioError(f"{root}.walls: the two passage walls must span the same y range")
    x_lo, x_hi, _, _ = sc.passage_gap
    if x_hi - x_lo <= 2 * r:
        raise ScenarioError(f"{root}.walls: the passage gap ({x_hi - x_lo:g}) is narrower than "
                            f"the robot ({2 * r:g})")
    if sc.episode_steps > sc.demo_n_samples:
        raise ScenarioError(f"{root}.episode_steps: {sc.episode_steps} exceeds "
                            f"demonstrations.n_samples ({sc.demo_n_samples})")


def load_scenario(path: str | Path | None = None, **overrides: Any) -> Scenario:
    """Read a scenario YAML (default ``diagrams/narrow_passage.yaml``).

    ``overrides`` replace top-level fields under ``narrow_passage`` before validation;
    nested ones with double underscores, e.g. ``goal__tolerance=0.05``.
    """
    import yaml

    path = Path(path) if path is not None else DEFAULT_SCENARIO
    if not path.exists():
        raise FileNotFoundError(f"scenario file not found: {path}")
    with open(path) as f:
        raw = yaml.safe_load(f)
    if not isinstance(raw, dict) or "narrow_passage" not in raw:
        raise ScenarioError(f"{path}: top-level key 'narrow_passage' missing")
    d = raw["narrow_passage"]
    for key, value in overrides.items():
        parts = key.split("__")
        node = d
        for part in parts[:-1]:
            if not isinstance(node, dict) or part not in node:
                raise ScenarioError(f"override {key!r}: no field narrow_passage."
                                    f"{'.'.join(parts[:-1])}")
            node = node[part]
        if parts[-1] not in node:
            raise ScenarioError(f"override {key!r}: no field narrow_passage.{'.'.join(parts)}")
        node[parts[-1]] = value
    return scenario_from_dict(raw)
