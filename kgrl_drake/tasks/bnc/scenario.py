"""The BNC scenario (paper §IV-B, simulated) as a typed Drake scenario.

:class:`BncScenario` mirrors the ``bnc:`` mapping of ``diagrams/bnc_insertion.yaml`` field
by field, with the YAML's values as its defaults (a test keeps the two equal; the YAML's
comments give the measured reason for each value). As in ``manipulation``'s
``LoadScenario``, the plant is a ``MultibodyPlantConfig`` and the models are
``ModelDirective`` lists that the builder hands to ``ProcessModelDirectives``.

:func:`load_scenario` reads the YAML with the generic loader of
:mod:`kgrl_drake.tasks.scenarios` and applies overrides on top: a nested mapping
(``load_scenario(overrides={"kgrl": {"beta": 2.0}})``) or dotted strings
(``load_scenario(overrides=["driver=gantry", "episode.duration=4.0"])``). Every error is a
one-line :class:`ScenarioError` that starts with the field's path, e.g.
``bnc.uncertainty.xy_sigma: must be >= 0, got -1.0``.
"""

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np
from pydrake.common.schema import Rotation, Transform
from pydrake.common.yaml import yaml_dump_typed
from pydrake.multibody.parsing import AddModel, AddWeld, ModelDirective
from pydrake.multibody.plant import MultibodyPlantConfig

from kgrl_drake import resources
from kgrl_drake.kmp.qp import SOLVERS
from kgrl_drake.tasks import scenarios
from kgrl_drake.tasks.bnc.policies import POSE_NAMES
from kgrl_drake.tasks.bnc.reward import W_ACTION, W_FORCE
from kgrl_drake.tasks.scenarios import (MAX_DEMOS, MAX_KMP_WEIGHT, MAX_SAMPLES, ConstraintSettings,
                                        ScenarioError, check_choice, check_directives,
                                        check_number, check_period, check_plant_config,
                                        check_vector)

#: Longest episode a scenario may ask for, in simulated seconds.
MAX_EPISODE_DURATION = 600.0

DEFAULT_SCENARIO = resources.scenario_path("bnc_insertion")
#: The YAML mapping that holds the scenario (and the root of every error's field path).
CHILD_NAME = "bnc"
DRIVERS = ("gantry", "arm")
#: Contact needs small steps: the 0.2 mm clearance is crossed in one step above this.
MAX_TIME_STEP = 0.01

__all__ = ["BncScenario", "ScenarioError", "load_scenario", "scenario_yaml", "DEFAULT_SCENARIO",
           "CHILD_NAME", "Jack", "Uncertainty", "Gantry", "Arm", "Lock", "Monitor", "Episode",
           "KgrlSettings", "DemoSettings"]


def _vector(*values: float):
    return field(default_factory=lambda: np.array(values, dtype=float))


def _positive(name: str, value, size: int, *, allow_zero: bool = False) -> np.ndarray:
    """``value`` as ``size`` finite numbers, each > 0 (>= 0 with ``allow_zero``)."""
    array = check_vector(name, value, size)
    if np.any(array < 0) or (not allow_zero and np.any(array == 0)):
        raise ScenarioError(f"{name}: every entry must be {'>=' if allow_zero else '>'} 0, "
                            f"got {array.tolist()}")
    return array


def _frame_name(name: str, value) -> None:
    if not isinstance(value, str) or "::" not in value:
        raise ScenarioError(f"{name}: expected 'model::frame', got {value!r}")


# ---- defaults = diagrams/bnc_insertion.yaml ----------------------------------------------------
def _plant_config() -> MultibodyPlantConfig:
    return MultibodyPlantConfig(time_step=0.002, discrete_contact_approximation="lagged",
                                contact_model="point")


def _add_model(name: str, file: str) -> ModelDirective:
    return ModelDirective(add_model=AddModel(name=name, file=file))


def _add_weld(parent: str, child: str, translation=None) -> ModelDirective:
    weld = AddWeld(parent=parent, child=child)
    if translation is not None:
        weld.X_PC = Transform(translation=translation, rotation=Rotation())
    return ModelDirective(add_weld=weld)


def _world_directives() -> list[ModelDirective]:
    models = "package://kgrl_drake_models/bnc"
    return [_add_model("task_board", f"{models}/task_board.sdf"),
            _add_weld("world", "task_board::board_top", [0.55, 0.0, 0.10]),
            _add_model("bnc_jack", f"{models}/bnc_jack.sdf"),
            _add_model("bnc_plug", f"{models}/bnc_plug.sdf")]


def _arm_directives() -> list[ModelDirective]:
    return [_add_model("iiwa14", "package://kgrl_drake_models/iiwa14/iiwa14.sdf"),
            _add_weld("world", "iiwa14::iiwa_link_0"),
            _add_weld("iiwa14::iiwa_flange", "bnc_plug::plug_mount")]


# ---- the sections -------------------------------------------------------------------------------
@dataclass
class Jack:
    """Where the jack is welded (nominal pose on its parent frame) and its friction."""

    parent_frame: str = "task_board::board_top"
    child_frame: str = "bnc_jack::jack_base"
    nominal_xy: np.ndarray = _vector(0.0, 0.0)
    nominal_yaw_deg: float = 0.0
    mu: float = 0.3

    def __post_init__(self):
        _frame_name("parent_frame", self.parent_frame)
        _frame_name("child_frame", self.child_frame)
        self.nominal_xy = check_vector("nominal_xy", self.nominal_xy, 2)
        check_number("nominal_yaw_deg", self.nominal_yaw_deg)
        check_number("mu", self.mu, gt=0)


@dataclass
class Uncertainty:
    """Per-episode jack error: dx, dy ~ N(0, xy_sigma²), dyaw ~ N(0, yaw_sigma²), friction
    factor ~ U(friction_scale)."""

    xy_sigma: float = 0.0007
    yaw_sigma_deg: float = 1.0
    friction_scale: np.ndarray = _vector(0.7, 1.3)

    def __post_init__(self):
        check_number("xy_sigma", self.xy_sigma, ge=0)
        check_number("yaw_sigma_deg", self.yaw_sigma_deg, ge=0)
        self.friction_scale = _positive("friction_scale", self.friction_scale, 2)
        lo, hi = self.friction_scale
        if lo > hi:
            raise ScenarioError("friction_scale: expected [low, high] with low <= high, "
                                f"got {self.friction_scale.tolist()}")


@dataclass
class Gantry:
    """The 6-DoF gantry's PD actuators, joint order [x y z a_z a_y a_x]."""

    stiffness: np.ndarray = _vector(2000.0, 2000.0, 2000.0, 60.0, 60.0, 60.0)
    damping: np.ndarray = _vector(60.0, 60.0, 60.0, 0.5, 0.5, 0.5)
    effort_limits: np.ndarray = _vector(40.0, 40.0, 40.0, 5.0, 5.0, 5.0)

    def __post_init__(self):
        self.stiffness = _positive("stiffness", self.stiffness, 6)
        self.damping = _positive("damping", self.damping, 6, allow_zero=True)
        self.effort_limits = _positive("effort_limits", self.effort_limits, 6)


@dataclass
class Arm:
    """The iiwa14 and its Cartesian impedance (Drake's spatial order [rot; trans])."""

    directives: list[ModelDirective] = field(default_factory=_arm_directives)
    q_nominal: np.ndarray = _vector(0.0, 0.5, 0.0, -1.6, 0.0, 1.04, 0.0)
    stiffness: np.ndarray = _vector(60.0, 60.0, 60.0, 2000.0, 2000.0, 2000.0)
    damping: np.ndarray = _vector(2.0, 2.0, 2.0, 200.0, 200.0, 200.0)
    nullspace_stiffness: float = 10.0
    torque_limits: np.ndarray = _vector(320.0, 320.0, 176.0, 176.0, 110.0, 40.0, 40.0)
    # The impedance's spring wrench bound, same order as stiffness (N m, N).
    wrench_limit: np.ndarray = _vector(5.0, 5.0, 5.0, 40.0, 40.0, 40.0)

    def __post_init__(self):
        check_directives("directives", self.directives)
        self.q_nominal = check_vector("q_nominal", self.q_nominal, 7)
        self.wrench_limit = _positive("wrench_limit", self.wrench_limit, 6)
        self.stiffness = _positive("stiffness", self.stiffness, 6)
        self.damping = _positive("damping", self.damping, 6, allow_zero=True)
        check_number("nullspace_stiffness", self.nullspace_stiffness, ge=0)
        self.torque_limits = _positive("torque_limits", self.torque_limits, 7)


@dataclass
class Lock:
    """When the plug counts as locked (``kgrl_drake.tasks.bnc.lock_monitor.LockMonitor``)."""

    depth_tol: float = 0.0005
    lateral_tol: float = 0.001
    tilt_tol_deg: float = 5.0
    angle_tol_deg: float = 8.0
    period: float = 0.01

    def __post_init__(self):
        for name in ("depth_tol", "lateral_tol", "tilt_tol_deg", "angle_tol_deg", "period"):
            check_number(name, getattr(self, name), gt=0)


@dataclass
class Monitor:
    """The one collision criterion (``kgrl_drake.systems.CollisionMonitor``) and the F/T
    sensor's filter. ``force_cutoff_hz``: the F/T force is low-passed at this cutoff before
    ``force_threshold`` (None: compared unfiltered)."""

    period: float = 0.002
    wrench_cutoff_hz: float = 30.0
    force_threshold: float = 10.0
    force_cutoff_hz: float | None = 2.0
    torque_cutoff_hz: float = 10.0
    joint_torque_thresholds: np.ndarray = _vector(15.0, 15.0, 12.0, 12.0, 5.0, 5.0, 5.0)

    def __post_init__(self):
        for name in ("period", "wrench_cutoff_hz", "force_threshold", "torque_cutoff_hz"):
            check_number(name, getattr(self, name), gt=0)
        if self.force_cutoff_hz is not None:
            check_number("force_cutoff_hz", self.force_cutoff_hz, gt=0)
        self.joint_torque_thresholds = _positive("joint_torque_thresholds",
                                                 self.joint_torque_thresholds, 7)


@dataclass
class Episode:
    duration: float = 7.0  # s, of ``run_episode``

    def __post_init__(self):
        # A bound, not a physical limit: 1e300 s simulated for ever (one 7 s episode takes
        # about 4 s of CPU).
        check_number("duration", self.duration, gt=0, le=MAX_EPISODE_DURATION)


@dataclass
class DemoSettings:
    """Which recorded demonstrations KGRL learns from (paper: 5 x 400)."""

    n: int = 5
    seed: int = 0
    samples: int = 400

    def __post_init__(self):
        for name, low, high in (("n", 1, MAX_DEMOS), ("seed", 0, None), ("samples", 2, MAX_SAMPLES)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise ScenarioError(f"{name}: expected an integer, got {value!r}")
            check_number(name, int(value), ge=low, le=high)


def _constraints() -> ConstraintSettings:
    # Learned: the demonstrations' XY envelope at every reference point, 0.25 mm wider (the
    # GMR mean leaves the raw envelope by up to 0.21 mm).
    return ConstraintSettings(source="manual", kind="envelope", margin=2.5e-4,
                              outputs=["x", "y"], k=2.0)


@dataclass
class KgrlSettings:
    """The LC-NS-KMP and action settings of the KGRL env (paper §IV-B, Eq. 17 and 21)."""

    policy_period: float = 0.05
    horizon: int = 10
    l: float = 2.0  # noqa: E741 (the paper's symbol)
    lam: float = 0.05
    beta: float = 1.0
    n_components: int = 8
    xy_limit: float = 0.002  # Eq. 21 box
    output_unit: np.ndarray = _vector(0.001, 0.001, 0.001, 0.1, 1.0, 1.0)
    xi_scale: np.ndarray = _vector(0.015, 0.015, 0.002, 0.25, 0.025, 0.025)
    max_speed: np.ndarray = _vector(0.02, 0.02, 0.04, 2.0, 2.0, 2.0)
    # The observation q_t = [t / T, pose / pose_scale, wrench / wrench_scale] (paper §IV-B),
    # pose [x y z a_z a_y a_x] in m / rad, wrench [tau_x tau_y tau_z f_x f_y f_z] in N m / N.
    pose_scale: np.ndarray = _vector(0.002, 0.002, 0.01, math.pi / 2, math.pi / 2, math.pi / 2)
    wrench_scale: np.ndarray = _vector(0.1, 0.1, 0.1, 2.0, 2.0, 10.0)
    solver: str = "osqp"
    settle_time: float = 1.0
    tracking_tolerance: float = 0.001
    action_cost: float = W_ACTION  # Eq. 22's weights: r_a = -action_cost a^T a,
    force_cost: float = W_FORCE    # r_f = -force_cost f^T f
    demonstrations: DemoSettings = field(default_factory=DemoSettings)
    # manual: the Eq. 21 box |x|, |y| <= xy_limit; learned: from the demonstrations
    # (margin in m / rad, the outputs' SI units).
    constraints: ConstraintSettings = field(default_factory=_constraints)

    def __post_init__(self):
        self.constraints.check_outputs(POSE_NAMES, "the pose is")
        for name in ("policy_period", "l", "lam", "beta", "xy_limit", "tracking_tolerance"):
            check_number(name, getattr(self, name), gt=0,
                         le=MAX_KMP_WEIGHT if name in ("lam", "beta") else None)
        check_number("settle_time", self.settle_time, ge=0)
        for name in ("action_cost", "force_cost"):
            check_number(name, getattr(self, name), ge=0)
        for name in ("horizon", "n_components"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise ScenarioError(f"{name}: expected an integer, got {value!r}")
            check_number(name, int(value), ge=1)
        for name in ("output_unit", "xi_scale", "max_speed", "pose_scale", "wrench_scale"):
            setattr(self, name, _positive(name, getattr(self, name), 6))
        check_choice("solver", self.solver, SOLVERS)


@dataclass
class BncScenario:
    """The whole BNC world: plant, models, jack, uncertainty, driver, monitors, KGRL."""

    plant_config: MultibodyPlantConfig = field(default_factory=_plant_config)
    # The models that do not depend on the driver; the builder adds the jack weld.
    directives: list[ModelDirective] = field(default_factory=_world_directives)
    jack: Jack = field(default_factory=Jack)
    uncertainty: Uncertainty = field(default_factory=Uncertainty)
    driver: str = "arm"
    gantry: Gantry = field(default_factory=Gantry)
    arm: Arm = field(default_factory=Arm)
    lock: Lock = field(default_factory=Lock)
    monitor: Monitor = field(default_factory=Monitor)
    episode: Episode = field(default_factory=Episode)
    kgrl: KgrlSettings = field(default_factory=KgrlSettings)

    def __post_init__(self):
        """Cross-field checks (each section's own ranges are checked by its dataclass)."""
        check_plant_config(self.plant_config)
        check_number("plant_config.time_step", self.plant_config.time_step, le=MAX_TIME_STEP)
        if not self.directives:
            raise ScenarioError("directives: expected a non-empty list of model directives")
        check_directives("directives", self.directives)
        check_choice("driver", self.driver, DRIVERS)
        # A period longer than the episode never updates: the lock, the collision monitor
        # or the policy would be silently off.
        for name, period in (("lock.period", self.lock.period), ("monitor.period", self.monitor.period),
                             ("kgrl.policy_period", self.kgrl.policy_period)):
            if period > self.episode.duration:
                raise ScenarioError(f"{name}: must be <= episode.duration ({self.episode.duration}), "
                                    f"got {period!r}")
            # The policy acts on whole plant steps; the lock and the monitor may run slower.
            check_period(name, period, self.plant_config.time_step,
                         multiple=name == "kgrl.policy_period")


def scenario_yaml(scenario: BncScenario) -> str:
    """The scenario as YAML text (every field, Drake's structs included): what
    ``world_fingerprint`` hashes and what a run records."""
    return yaml_dump_typed(scenario, child_name=CHILD_NAME)


def load_scenario(path: str | Path | None = None, *,
                  overrides: Mapping[str, Any] | Iterable[str] | None = None,
                  defaults: BncScenario | None = None) -> BncScenario:
    """The scenario in ``path`` (default ``diagrams/bnc_insertion.yaml``) with
    ``overrides`` on top: a nested mapping or ``key.sub=value`` strings. With ``defaults``
    (an already loaded scenario) and no ``path``, only the overrides are applied to it."""
    if path is None and defaults is None:
        path = DEFAULT_SCENARIO
    return scenarios.load_scenario(BncScenario, filename=path, child_name=CHILD_NAME,
                                   defaults=defaults, overrides=overrides)
