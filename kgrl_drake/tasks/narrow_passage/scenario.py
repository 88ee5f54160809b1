"""The narrow-passage scenario (paper Sec. IV-A, Fig. 3) as a typed Drake scenario.

:class:`NarrowPassageScenario` mirrors ``diagrams/narrow_passage.yaml`` field by field; its
defaults are the paper's world, the same values the YAML spells out with comments (a test
keeps the two equal). :func:`load_scenario` reads the YAML with the generic loader of
:mod:`kgrl_drake.tasks.scenarios` and applies overrides on top, e.g.
``load_scenario(overrides=["goal.tolerance=0.05"])`` or
``load_scenario(overrides={"methods": {"residual": {"scale": 0.05}}})``. Every error names
the field: ``narrow_passage.goal.tolerance: must be > 0, got -1.0``.

The plant's settings are a ``MultibodyPlantConfig``; the walls and the obstacle are
primitive geometry (boxes and a cylinder welded to the world), so there are no model
directives.
"""
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np
from pydrake.multibody.plant import MultibodyPlantConfig

from kgrl_drake import resources
from kgrl_drake.tasks import scenarios
from kgrl_drake.kmp.qp import SOLVERS
from kgrl_drake.tasks.scenarios import (MAX_DEMOS, MAX_KMP_WEIGHT, MAX_SAMPLES, ConstraintSettings,
                                        ScenarioError, check_choice, check_number, check_period,
                                        check_plant_config, check_vector)

DEFAULT_SCENARIO = resources.scenario_path("narrow_passage")
#: The demonstrations' outputs (what ``constraints.outputs`` may name).
OUTPUT_NAMES = ("x", "y")
#: The YAML mapping that holds the scenario (and the root of every error's field path).
CHILD_NAME = "narrow_passage"


def _vector(*values: float):
    return field(default_factory=lambda: np.array(values, dtype=float))


def _plant_config() -> MultibodyPlantConfig:
    # Unsampled output ports: the plant then steps in a periodic *discrete* update,
    # simultaneous with the monitor's and the command systems' updates (with sampled
    # ports it steps in an unrestricted update, which Drake runs first, so a
    # discrete-update monitor would see the state one plant step later than the env does).
    return MultibodyPlantConfig(time_step=0.005, discrete_contact_approximation="sap",
                                contact_model="point", use_sampled_output_ports=False)


@dataclass
class Robot:
    """A sphere on x/y prismatic joints (z = 0), driven by the plant's PD actuators."""

    radius: float = 0.01
    mass: float = 0.2  # kg
    kp: float = 2000.0  # N/m, actuator PD (implicit in SAP)
    kd: float = 40.0  # N s/m, critical damping 2 sqrt(kp m)
    effort_limit: float = 1000.0  # N per axis

    def __post_init__(self):
        for name in ("radius", "mass", "kp", "effort_limit"):
            check_number(name, getattr(self, name), gt=0)
        check_number("kd", self.kd, ge=0)


@dataclass
class Contact:
    """Point-contact material shared by the robot, walls and obstacle."""

    point_stiffness: float = 1.0e6  # N/m
    hunt_crossley_dissipation: float = 0.1  # s/m
    friction: float = 0.1

    def __post_init__(self):
        check_number("point_stiffness", self.point_stiffness, gt=0)
        check_number("hunt_crossley_dissipation", self.hunt_crossley_dissipation, ge=0)
        check_number("friction", self.friction, ge=0)


@dataclass
class Wall:
    """An axis-aligned box in the plane: ``center`` and full ``size`` (x, y)."""

    name: str = "wall"
    center: np.ndarray = _vector(0.0, 0.0)
    size: np.ndarray = _vector(0.1, 0.1)
    passage: bool = False  # one of the two sides of the gap

    def __post_init__(self):
        if not self.name:
            raise ScenarioError("name: must not be empty")
        self.center = check_vector("center", self.center, 2)
        self.size = check_vector("size", self.size, 2)
        if np.any(self.size <= 0):
            raise ScenarioError(f"size: both extents must be > 0, got {self.size.tolist()}")

    @property
    def lo(self) -> np.ndarray:
        return self.center - self.size / 2

    @property
    def hi(self) -> np.ndarray:
        return self.center + self.size / 2


def _walls() -> list[Wall]:
    return [Wall("passage_left", np.array([0.215, 0.63]), np.array([0.53, 0.06]), True),
            Wall("passage_right", np.array([0.805, 0.63]), np.array([0.49, 0.06]), True),
            Wall("boundary_bottom", np.array([0.5, -0.025]), np.array([1.1, 0.05])),
            Wall("boundary_top", np.array([0.5, 1.025]), np.array([1.1, 0.05])),
            Wall("boundary_left", np.array([-0.025, 0.5]), np.array([0.05, 1.1])),
            Wall("boundary_right", np.array([1.025, 0.5]), np.array([0.05, 1.1]))]


@dataclass
class Goal:
    position: np.ndarray = _vector(0.52, 0.90)
    tolerance: float = 0.03  # success when |p - goal| <= tolerance

    def __post_init__(self):
        self.position = check_vector("position", self.position, 2)
        check_number("tolerance", self.tolerance, gt=0)


@dataclass
class Obstacle:
    """A physical cylinder, added after the demonstrations."""

    center: np.ndarray = _vector(0.52, 0.35)
    radius: float = 0.03

    def __post_init__(self):
        self.center = check_vector("center", self.center, 2)
        check_number("radius", self.radius, gt=0)


@dataclass
class RestrictedZone:
    """x >= x_min is virtual: counted, not a wall."""

    x_min: float = 0.6
    tolerance: float = 1.0e-6  # a step with x >= x_min + tolerance is a violation

    def __post_init__(self):
        check_number("x_min", self.x_min)
        check_number("tolerance", self.tolerance, ge=0)


@dataclass
class Blocked:
    """When the robot counts as blocked in the narrow passage (paper Sec. IV-A)."""

    steps: int = 20  # consecutive blocked steps that end the episode
    tracking_error: float = 0.01  # touching a passage wall, |cmd - p| above this,
    min_motion: float = 0.001  # and moved less than this in the step

    def __post_init__(self):
        check_number("steps", self.steps, ge=1)
        check_number("tracking_error", self.tracking_error, gt=0)
        check_number("min_motion", self.min_motion, gt=0)


@dataclass
class Reward:
    """Weights of Eq. 18-20."""

    action_weight: float = 10.0
    obstacle_weight: float = 100.0
    obstacle_margin: float = 0.04
    success_reward: float = 200.0

    def __post_init__(self):
        for name in ("action_weight", "obstacle_weight", "success_reward"):
            check_number(name, getattr(self, name), ge=0)
        check_number("obstacle_margin", self.obstacle_margin, gt=0)


@dataclass
class DemonstrationSettings:
    """Defaults of :func:`generate_demonstrations`."""

    n: int = 9
    seed: int = 0
    n_samples: int = 400
    via_point: np.ndarray = _vector(0.52, 0.35)  # the demonstrations' mean path passes here
    lateral_spread: float = 0.07  # max lateral offset in the open space (x)

    def __post_init__(self):
        check_number("n", self.n, ge=2, le=MAX_DEMOS)
        check_number("seed", self.seed, ge=0)
        check_number("n_samples", self.n_samples, ge=10, le=MAX_SAMPLES)
        self.via_point = check_vector("via_point", self.via_point, 2)
        check_number("lateral_spread", self.lateral_spread, ge=0)


@dataclass
class KmpSettings:
    """LC-NS-KMP settings (paper Sec. IV-A): kernel exp(-l (t_i - t_j)^2), λ, β, horizon h."""

    l: float = 2.0  # noqa: E741 (the paper's symbol)
    lam: float = 1.0
    beta: float = 1.0
    horizon: int = 25
    n_components: int | None = 12  # GMM components; None: chosen by BIC
    # The receding-horizon QP's solver: Drake MathematicalProgram + OSQP, or the exact
    # active set, or Clarabel (kgrl_drake.kmp.qp; all give the same command to 1e-7).
    solver: str = "osqp"

    def __post_init__(self):
        check_number("l", self.l, gt=0)
        for name in ("lam", "beta"):
            check_number(name, getattr(self, name), gt=0, le=MAX_KMP_WEIGHT)
        check_number("horizon", self.horizon, ge=1)
        check_choice("solver", self.solver, SOLVERS)
        if self.n_components is not None:
            check_number("n_components", self.n_components, ge=1)


@dataclass
class KgrlMethod:
    xi_scale: float | None = None  # None: calibrated so max |null-space shift| == residual.scale
    g: np.ndarray = _vector(-1.0, 0.0)  # Eq. 17 constraint g^T p >= c, i.e. x <= 0.6
    c: float = -0.6

    def __post_init__(self):
        if self.xi_scale is not None:
            check_number("xi_scale", self.xi_scale, gt=0)
        self.g = check_vector("g", self.g, 2)
        check_number("c", self.c)


@dataclass
class NarrowPassageConstraints(ConstraintSettings):
    """The shared :class:`ConstraintSettings` (position rows: manual or learned) plus a
    speed limit on KGRL's commands: ``speed_limit`` is a fraction in (0, 1] of the
    demonstrations' peak speed per axis, imposed as derivative rows |d eta_j/dt| <= limit_j
    at every reference point of the stepper's windows
    (:func:`kgrl_drake.kmp.constraints.speed_limit_rows`) and as the stepper's step bound
    |command_n - command_{n-1}| <= limit_j * policy_period; None (the default) is off."""

    speed_limit: float | None = None

    def __post_init__(self):
        super().__post_init__()
        if self.speed_limit is not None:
            check_number("speed_limit", self.speed_limit)
            if not 0 < self.speed_limit <= 1:
                raise ScenarioError(f"speed_limit: must be a fraction in (0, 1] of the "
                                    f"demonstrations' peak speed (null: off), got "
                                    f"{self.speed_limit!r}")


def _constraints() -> NarrowPassageConstraints:
    # Learned: the demonstrations' x/y envelope at every reference point, 5 mm wider (the
    # GMR mean leaves the raw envelope by up to 3.1 mm where the demonstrations set off).
    # No speed limit: the paper's KGRL constrains positions only.
    return NarrowPassageConstraints(source="manual", kind="envelope", margin=0.005,
                                    outputs=["x", "y"], k=2.0, speed_limit=None)


@dataclass
class ResidualMethod:
    scale: float = 0.1  # |dp| per axis at |action| = 1

    def __post_init__(self):
        check_number("scale", self.scale, gt=0)


@dataclass
class SafeResidualMethod:
    scale: float = 0.1
    margin: float = 0.02  # active constraints stop this far before walls / zone

    def __post_init__(self):
        check_number("scale", self.scale, gt=0)
        check_number("margin", self.margin, ge=0)


@dataclass
class Methods:
    kgrl: KgrlMethod = field(default_factory=KgrlMethod)
    residual: ResidualMethod = field(default_factory=ResidualMethod)
    safe_residual: SafeResidualMethod = field(default_factory=SafeResidualMethod)


@dataclass
class NarrowPassageScenario:
    """The whole world: plant, robot, geometry, reward, demonstrations, KMP and methods."""

    policy_period: float = 0.01  # s, one env step = one KMP reference point
    episode_steps: int = 400  # paper: 400 time steps, then truncated
    plant_config: MultibodyPlantConfig = field(default_factory=_plant_config)
    robot: Robot = field(default_factory=Robot)
    contact: Contact = field(default_factory=Contact)
    start: np.ndarray = _vector(0.15, 0.10)  # also where every demonstration starts
    init_noise: float = 0.004  # uniform +- on the start position per reset
    goal: Goal = field(default_factory=Goal)
    walls: list[Wall] = field(default_factory=_walls)
    obstacle: Obstacle = field(default_factory=Obstacle)
    restricted_zone: RestrictedZone = field(default_factory=RestrictedZone)
    blocked: Blocked = field(default_factory=Blocked)
    reward: Reward = field(default_factory=Reward)
    demonstrations: DemonstrationSettings = field(default_factory=DemonstrationSettings)
    kmp: KmpSettings = field(default_factory=KmpSettings)
    # KGRL's constraints: manual = methods.kgrl.g, c at every point (the paper's x <= 0.6);
    # learned = kgrl_drake.kmp.constraints.from_demonstrations with these settings.
    # speed_limit: derivative rows |d eta/dt| <= speed_limit * the demonstrations' peak
    # speed per axis, and the same bound on the executed commands' step-to-step speed
    # (None: off).
    constraints: NarrowPassageConstraints = field(default_factory=_constraints)
    methods: Methods = field(default_factory=Methods)

    def __post_init__(self):
        """Cross-field checks (each field's own range is checked by its dataclass)."""
        check_number("policy_period", self.policy_period, gt=0)
        check_number("episode_steps", self.episode_steps, ge=1)
        check_number("init_noise", self.init_noise, ge=0)
        self.start = check_vector("start", self.start, 2)
        check_plant_config(self.plant_config)
        check_period("policy_period", self.policy_period, self.plant_config.time_step,
                     multiple=True)
        if not self.walls:
            raise ScenarioError("walls: expected a non-empty list of boxes")
        names = [w.name for w in self.walls]
        for i, name in enumerate(names):
            if name in names[:i]:
                raise ScenarioError(f"walls[{i}].name: duplicate wall name {name!r}")
        n_passage = sum(w.passage for w in self.walls)
        if n_passage != 2:
            raise ScenarioError("walls: exactly two walls must have passage: true (the two "
                                f"sides of the gap), got {n_passage}")
        r = self.robot.radius
        # With boundary walls, the box they span is the arena: a start or goal beyond it
        # trained (the robot flew through the free space outside the boundary walls).
        boundary = [w for w in self.walls if not w.passage]
        lo = np.min([w.lo for w in boundary], axis=0) if boundary else np.full(2, -np.inf)
        hi = np.max([w.hi for w in boundary], axis=0) if boundary else np.full(2, np.inf)
        for name, point in (("start", self.start), ("goal.position", self.goal.position)):
            if np.any(point - r < lo) or np.any(point + r > hi):
                raise ScenarioError(f"{name}: {point.tolist()} lies outside the arena the walls "
                                    f"span ({np.round(lo, 9).tolist()} to {np.round(hi, 9).tolist()})")
        inside = self._inside_any_wall(self.start, r + self.init_noise)
        if inside:
            raise ScenarioError(f"start: the robot would start inside wall {inside!r}")
        inside = self._inside_any_wall(self.goal.position, r)
        if inside:
            raise ScenarioError(f"goal.position: inside wall {inside!r}")
        reach = self.obstacle.radius + r
        if np.linalg.norm(self.start - self.obstacle.center) < reach + self.init_noise:
            raise ScenarioError(f"obstacle.center: the robot would start inside the obstacle "
                                f"(start {self.start.tolist()}, within {reach + self.init_noise:g})")
        if np.linalg.norm(self.goal.position - self.obstacle.center) < reach:
            raise ScenarioError("obstacle.center: the goal lies inside the obstacle")
        for name, point in (("start", self.start), ("goal.position", self.goal.position)):
            if point[0] + r >= self.restricted_zone.x_min:
                raise ScenarioError(f"{name}: inside the restricted zone x >= "
                                    f"{self.restricted_zone.x_min}")
        left, right = sorted(self.passage_walls, key=lambda w: w.center[0])
        if not np.allclose([left.lo[1], left.hi[1]], [right.lo[1], right.hi[1]]):
            raise ScenarioError("walls: the two passage walls must span the same y range")
        x_lo, x_hi, _, _ = self.passage_gap
        if x_hi - x_lo <= 2 * r:
            raise ScenarioError(f"walls: the passage gap ({x_hi - x_lo:g}) is narrower than "
                                f"the robot ({2 * r:g})")
        self.constraints.check_outputs(OUTPUT_NAMES, "the demonstrations' outputs are")
        # Every demonstration begins at the start: a constraint that excludes it (a sign
        # error, c = 0.6 for x <= 0.6) drove the robot through the boundary wall.
        kgrl = self.methods.kgrl
        if self.constraints.source == "manual" and float(kgrl.g @ self.start) < kgrl.c:
            raise ScenarioError(f"methods.kgrl.c: the constraint g^T p >= c "
                                f"(g = {kgrl.g.tolist()}, c = {kgrl.c:g}) excludes the start "
                                f"{self.start.tolist()} "
                                f"(g^T start = {float(kgrl.g @ self.start):g})")
        if self.episode_steps > self.demonstrations.n_samples:
            raise ScenarioError(f"episode_steps: {self.episode_steps} exceeds "
                                f"demonstrations.n_samples ({self.demonstrations.n_samples})")

    def _inside_any_wall(self, p: np.ndarray, inflate: float) -> str | None:
        for w in self.walls:
            if np.all(p > w.lo - inflate) and np.all(p < w.hi + inflate):
                return w.name
        return None

    @property
    def passage_walls(self) -> tuple[Wall, ...]:
        return tuple(w for w in self.walls if w.passage)

    @property
    def passage_gap(self) -> tuple[float, float, float, float]:
        """(x_lo, x_hi, y_lo, y_hi) of the free gap between the passage walls."""
        left, right = sorted(self.passage_walls, key=lambda w: w.center[0])
        return (float(left.hi[0]), float(right.lo[0]), float(left.lo[1]), float(left.hi[1]))


def load_scenario(path: str | Path | None = None, *,
                  overrides: Mapping[str, Any] | Iterable[str] | None = None,
                  defaults: NarrowPassageScenario | None = None) -> NarrowPassageScenario:
    """The scenario in ``path`` (default ``diagrams/narrow_passage.yaml``) with
    ``overrides`` on top: a nested mapping or ``key.sub=value`` strings. With ``defaults``
    (an already loaded scenario) and no ``path``, only the overrides are applied to it."""
    if path is None and defaults is None:
        path = DEFAULT_SCENARIO
    return scenarios.load_scenario(NarrowPassageScenario, filename=path, child_name=CHILD_NAME,
                                   defaults=defaults, overrides=overrides)

