"""One builder that turns ``diagrams/narrow_passage.yaml`` into a Drake diagram.

The world (paper Sec. IV-A, Fig. 3): a planar point robot, a sphere of radius 0.01 on x and
y prismatic joints in a discrete MultibodyPlant (SAP, point contact), driven by the
plant's own PD-controlled actuators (implicit in SAP, so the gains can be stiff). The
desired velocity is zero: a critically damped PD with non-negative impulse response never
overshoots a bounded command, so a command that satisfies x ≤ 0.6 keeps the robot out of
the restricted zone too. Where the robot hits a wall or the obstacle, its displacement δp
differs from the command (Eq. 18). Walls: two boxes forming the passage plus the
boundary; the obstacle: a cylinder on the demonstrations' mean path; the restricted zone
x ≥ 0.6 is virtual (counted by the monitor, not a wall).

Diagram (all three methods; exported ports follow pydrake.gym's naming)::

    actions ─► [command system] ─► command ─► [MatrixGain: [p; 0]] ─► plant.desired_state
                     ▲                 └──────────────► [monitor] ─► observations, reward, info
                     └── robot_state ◄── plant/scene_graph ── geometry_query ─┘

Command systems, per method:
- ``kgrl``: actions → Gain(ξ scale) → :class:`LcNsKmpSystem` with ξ_n = μ_n + scaled
  action (Eq. 17, g = [-1, 0], c = -0.6 at every reference point, or the bounds learned
  from the demonstrations with ``constraints.source: learned``; with
  ``constraints.speed_limit`` also |d eta/dt| <= a fraction v of the demonstrations' peak
  speed, exported as ``command_rate``, and |command_n - command_{n-1}| <= v * period, so
  the executed commands move no faster than v either): a zero action is the LfD mean;
- ``residual``: :class:`ResidualCommand`, p̂ = p^kmp + scale·a;
- ``safe-residual``: the same, through the active-constraint projection.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np
from pydrake.geometry import (AddContactMaterial, Box, Cylinder, ProximityProperties,
                              SceneGraph, Sphere)
from pydrake.math import RigidTransform
from pydrake.common.yaml import yaml_dump_typed
from pydrake.multibody.plant import AddMultibodyPlant, CoulombFriction, MultibodyPlant
from pydrake.multibody.tree import PdControllerGains, PrismaticJoint, SpatialInertia, UnitInertia
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Gain, MatrixGain

from kgrl_drake.systems.lcnskmp_system import LcNsKmpSystem

from .demonstrations import generate_demonstrations
from .scenario import CHILD_NAME, NarrowPassageScenario, load_scenario
from .systems import NarrowPassageMonitor, ResidualCommand, make_safety_filter

METHODS = ("kgrl", "residual", "safe-residual")
_WALL_HEIGHT = 0.1


@dataclass
class World:
    """The MultibodyPlant part of the diagram."""

    plant: MultibodyPlant
    scene_graph: SceneGraph
    robot: object  # ModelInstanceIndex
    wall_ids: tuple  # GeometryId of every wall
    passage_ids: tuple  # GeometryId of the two passage walls
    obstacle_id: object


def _proximity(scenario: NarrowPassageScenario) -> ProximityProperties:
    contact = scenario.contact
    props = ProximityProperties()
    AddContactMaterial(dissipation=contact.hunt_crossley_dissipation,
                       point_stiffness=contact.point_stiffness,
                       friction=CoulombFriction(contact.friction, contact.friction),
                       properties=props)
    return props


def add_world(builder: DiagramBuilder, scenario: NarrowPassageScenario) -> World:
    """Add the plant (robot, walls, obstacle) and SceneGraph to ``builder``; finalised.

    The plant follows ``scenario.plant_config`` (time step, SAP, point contact, unsampled
    output ports: see ``diagrams/narrow_passage.yaml``)."""
    p = scenario.robot
    plant, scene_graph = AddMultibodyPlant(scenario.plant_config, builder)
    plant.set_name("plant")
    plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, 0.0])  # top-down plane
    robot = plant.AddModelInstance("robot")
    # x carriage (light) then the robot sphere on a y joint: a planar point robot.
    carriage = plant.AddRigidBody("carriage", robot, SpatialInertia(
        1e-3 * p.mass, np.zeros(3), UnitInertia.SolidSphere(p.radius)))
    body = plant.AddRigidBody("robot", robot, SpatialInertia(
        p.mass, np.zeros(3), UnitInertia.SolidSphere(p.radius)))
    jx = plant.AddJoint(PrismaticJoint("x", plant.world_frame(), carriage.body_frame(),
                                       [1.0, 0.0, 0.0]))
    jy = plant.AddJoint(PrismaticJoint("y", carriage.body_frame(), body.body_frame(),
                                       [0.0, 1.0, 0.0]))
    for j in (jx, jy):
        act = plant.AddJointActuator(f"{j.name()}_motor", j, p.effort_limit)
        act.set_controller_gains(PdControllerGains(p=p.kp, d=p.kd))
    props = _proximity(scenario)
    plant.RegisterCollisionGeometry(body, RigidTransform(), Sphere(p.radius), "robot", props)
    plant.RegisterVisualGeometry(body, RigidTransform(), Sphere(p.radius), "robot",
                                 [0.1, 0.3, 0.9, 1.0])
    world = plant.world_body()
    wall_ids, passage_ids = [], []
    for w in scenario.walls:
        X = RigidTransform([w.center[0], w.center[1], 0.0])
        shape = Box(w.size[0], w.size[1], _WALL_HEIGHT)
        gid = plant.RegisterCollisionGeometry(world, X, shape, w.name, props)
        plant.RegisterVisualGeometry(world, X, shape, w.name, [0.4, 0.4, 0.4, 1.0])
        wall_ids.append(gid)
        if w.passage:
            passage_ids.append(gid)
    X = RigidTransform([*scenario.obstacle.center, 0.0])
    shape = Cylinder(scenario.obstacle.radius, _WALL_HEIGHT)
    obstacle_id = plant.RegisterCollisionGeometry(world, X, shape, "obstacle", props)
    plant.RegisterVisualGeometry(world, X, shape, "obstacle", [0.8, 0.2, 0.2, 1.0])
    plant.Finalize()
    return World(plant, scene_graph, robot, tuple(wall_ids), tuple(passage_ids), obstacle_id)


# ---- the LfD models (fitted once per process and scenario) ----------------------------
@dataclass(frozen=True)
class NarrowPassageModels:
    """Everything learned from the demonstrations, shared by the three methods."""

    demonstrations: object  # Demonstrations
    reference: object  # ReferenceTrajectory (GMR: s, mu, sigma)
    p_kmp: np.ndarray  # (N, 2) vanilla KMP mean at the reference points (residual's p^kmp)
    stepper: object  # RecedingHorizonStepper with the KGRL constraints (.G, .c)
    null_space_gain: np.ndarray  # (N, 2): |d x_cmd / d xi_x|, |d y_cmd / d xi_y| per point
    xi_scale: float  # action 1 -> xi
    # (2,): the commands' speed limit per axis |d eta/dt| (constraints.speed_limit times
    # the demonstrations' peak speed); None when off. The stepper then also bounds the
    # change of the command per policy period by speed_limit * policy_period (max_step).
    speed_limit: np.ndarray | None = None


def _scenario_key(sc: NarrowPassageScenario) -> str:
    """A hash of every field the demonstrations and the fitted models depend on."""
    parts = [yaml_dump_typed(part) for part in (sc.demonstrations, sc.kmp, sc.methods, sc.goal,
                                                sc.constraints, *sc.walls)]
    parts += [repr(sc.start.tolist()), repr(sc.policy_period), repr(sc.restricted_zone.x_min)]
    return hashlib.sha1("\n".join(parts).encode()).hexdigest()


_MODEL_CACHE: dict[str, NarrowPassageModels] = {}


def kgrl_constraints(sc: NarrowPassageScenario, demos, ref) -> tuple[np.ndarray, np.ndarray]:
    """KGRL's (G (N, F, 2), c (N, F)): with ``constraints.source: manual`` the paper's
    ``methods.kgrl.g``, ``c`` at every reference point (x <= 0.6); with ``learned`` the
    demonstrations' bounds (:func:`kgrl_drake.kmp.constraints.from_demonstrations`)."""
    if sc.constraints.learned:
        return sc.constraints.learn(demos, ref, path=f"{CHILD_NAME}.constraints")
    n = ref.n_points
    return (np.tile(sc.methods.kgrl.g[None, None, :], (n, 1, 1)),
            np.full((n, 1), sc.methods.kgrl.c))


def kgrl_speed_limit(sc: NarrowPassageScenario, demos):
    """KGRL's speed limit: ``(limit (2,), G_v (4, 2), c_v (4,))``, the per-axis limit v_j =
    ``constraints.speed_limit`` times the demonstrations' peak speed along axis j
    (:func:`kgrl_drake.kmp.constraints.peak_speed`) and its derivative rows |d eta_j/dt| <=
    v_j (:func:`kgrl_drake.kmp.constraints.speed_limit_rows`); ``(None, None, None)`` when
    the limit is off."""
    from kgrl_drake.kmp.constraints import peak_speed, speed_limit_rows

    fraction = sc.constraints.speed_limit
    if fraction is None:
        return None, None, None
    G_v, c_v = speed_limit_rows(demos, fraction)
    return fraction * peak_speed(demos), G_v, c_v


def fit_models(scenario: NarrowPassageScenario | None = None) -> NarrowPassageModels:
    """Demonstrations → GMR reference → vanilla KMP mean and the KGRL stepper (with
    :func:`kgrl_constraints`, and with :func:`kgrl_speed_limit`'s derivative rows when
    ``constraints.speed_limit`` is set, together with the step bound
    ``max_step = limit * policy_period``: the derivative rows bound the slope of each
    step's prediction, the step bound the executed commands' finite-difference speed).

    The KGRL ξ scale: the null-space shift at s_n is linear in ξ (Eq. 17, last term), with
    gain ``(β/γ)(k̂* − k*AK̂)`` — largest where the demonstrations vary. With
    ``methods.kgrl.xi_scale: null`` the scale is set so that the *largest* shift any
    reference point allows for |action| = 1 equals the residual's ``scale`` (0.1): both
    methods then have the same action-bound semantics, "a unit action moves the robot at
    most 0.1 per axis", and KGRL's reach shrinks where the demonstrations agree. The gain
    is measured on the stepper without the speed limit (the limit clips shifts, it does
    not change the null space), so a speed limit leaves ``xi_scale`` and the meaning of an
    action as they are.
    Cached per process by the scenario's model-relevant fields.
    """
    from kgrl_drake.kmp import RecedingHorizonStepper, ReferenceTrajectory, lcns_kmp_predict

    sc = scenario if scenario is not None else load_scenario()
    key = _scenario_key(sc)
    if key in _MODEL_CACHE:
        return _MODEL_CACHE[key]
    settings = sc.demonstrations
    demos = generate_demonstrations(settings.n, settings.seed, settings.n_samples, scenario=sc)
    kmp = sc.kmp
    ref = ReferenceTrajectory.from_demonstrations(demos, n_components=kmp.n_components,
                                                  seed=settings.seed)
    p_kmp = lcns_kmp_predict(ref.s, ref.mu, ref.sigma, ref.s, l=kmp.l, lam=kmp.lam)
    G, c = kgrl_constraints(sc, demos, ref)
    stepper_kw = dict(horizon=kmp.horizon, l=kmp.l, lam=kmp.lam, beta=kmp.beta, G=G, c=c,
                      solver=kmp.solver)
    stepper = RecedingHorizonStepper(ref.s, ref.mu, ref.sigma, **stepper_kw)
    n = ref.n_points
    mk = sc.methods.kgrl
    gain = np.zeros((n, 2))
    cross = 0.0
    for k in range(n):
        base = stepper.step(k, ref.mu[k]).command
        for i, e in enumerate(np.eye(2)):
            shift = np.abs(stepper.step(k, ref.mu[k] + e).command[:2] - base[:2])
            gain[k, i] = shift[i]
            cross = max(cross, shift[1 - i])
    if mk.xi_scale is not None:
        xi_scale = mk.xi_scale
    else:
        xi_scale = float(sc.methods.residual.scale / max(gain.max(), cross))
    limit, G_v, c_v = kgrl_speed_limit(sc, demos)
    if limit is not None:
        from threadpoolctl import threadpool_limits

        # The derivative windows' maps are 100 wide: BLAS threads only oversubscribe the
        # cores (30x slower on a busy 2-core machine).
        with threadpool_limits(1):
            stepper = RecedingHorizonStepper(ref.s, ref.mu, ref.sigma, G_v=G_v, c_v=c_v,
                                             max_step=limit * sc.policy_period, **stepper_kw)
    models = NarrowPassageModels(demos, ref, p_kmp, stepper, gain, xi_scale, limit)
    _MODEL_CACHE[key] = models
    return models


# ---- the diagram -----------------------------------------------------------------------
@dataclass
class NarrowPassageDiagram:
    """A built diagram and handles to its parts."""

    diagram: object
    world: World
    command_system: object
    monitor: NarrowPassageMonitor
    scenario: NarrowPassageScenario
    models: NarrowPassageModels
    method: str
    action_scale: str  # human-readable: what |action| = 1 means for this method

    @property
    def plant(self) -> MultibodyPlant:
        return self.world.plant

    def set_initial_state(self, context, np_random=None) -> np.ndarray:
        """Put the robot at the start (plus seeded uniform noise), at rest; returns p0."""
        sc = self.scenario
        noise = (np_random.uniform(-sc.init_noise, sc.init_noise, 2)
                 if np_random is not None and sc.init_noise > 0 else np.zeros(2))
        p0 = sc.start + noise
        pc = self.plant.GetMyMutableContextFromRoot(context)
        self.plant.SetPositions(pc, self.world.robot, p0)
        self.plant.SetVelocities(pc, self.world.robot, np.zeros(2))
        return p0


def normalise_method(method: str) -> str:
    m = str(method).lower().replace("_", "-")
    if m not in METHODS:
        raise ValueError(f"method: expected one of {METHODS}, got {method!r}")
    return m


def build_diagram(method: str, scenario: NarrowPassageScenario | None = None,
                  models: NarrowPassageModels | None = None) -> NarrowPassageDiagram:
    """Build the narrow-passage diagram for ``method`` (``kgrl``, ``residual``,
    ``safe-residual``). Exported ports: input ``actions`` (2, in [-1, 1]); outputs
    ``observations`` (3), ``reward`` (1), ``info``, ``command`` (2), ``robot_state`` (4)
    and, for KGRL, ``kmp_status`` (3) and, with ``constraints.speed_limit``,
    ``command_rate`` (2): d command/dt of the prediction the command is the value of,
    checked against the limit."""
    method = normalise_method(method)
    sc = scenario if scenario is not None else load_scenario()
    models = models if models is not None else fit_models(sc)
    builder = DiagramBuilder()
    world = add_world(builder, sc)
    plant = world.plant
    period = sc.policy_period

    if method == "kgrl":
        scale = builder.AddNamedSystem("xi_scale", Gain(models.xi_scale, 2))
        cmd_sys = builder.AddNamedSystem("lcns_kmp", LcNsKmpSystem(
            models.stepper, period, xi_offset=models.reference.mu))
        builder.Connect(scale.get_output_port(), cmd_sys.get_xi_input_port())
        builder.ExportInput(scale.get_input_port(), "actions")
        builder.ExportOutput(cmd_sys.get_status_output_port(), "kmp_status")
        if cmd_sys.has_command_rate:  # constraints.speed_limit: the checked d eta/dt
            builder.ExportOutput(cmd_sys.get_command_rate_output_port(), "command_rate")
        action_scale = (f"xi = mu_n + {models.xi_scale:.4g} * action (null-space shift <= "
                        f"{sc.methods.residual.scale:g} per axis at |action| = 1)")
    else:
        cfg = sc.methods.residual if method == "residual" else sc.methods.safe_residual
        safety = make_safety_filter(sc, cfg.margin) if method == "safe-residual" else None
        cmd_sys = builder.AddNamedSystem(
            "residual_command", ResidualCommand(models.p_kmp, period, cfg.scale, safety=safety))
        builder.ExportInput(cmd_sys.GetInputPort("actions"), "actions")
        builder.Connect(plant.get_state_output_port(world.robot),
                        cmd_sys.GetInputPort("robot_state"))
        action_scale = f"dp = {cfg.scale:g} * action per axis"
    command = cmd_sys.GetOutputPort("command")
    to_state = builder.AddNamedSystem(
        "desired_state", MatrixGain(np.vstack([np.eye(2, command.size()),
                                               np.zeros((2, command.size()))])))
    builder.Connect(command, to_state.get_input_port())
    builder.Connect(to_state.get_output_port(), plant.get_desired_state_input_port(world.robot))

    monitor = builder.AddNamedSystem(
        "monitor", NarrowPassageMonitor(sc, models.p_kmp, world.wall_ids, world.passage_ids))
    builder.Connect(plant.get_state_output_port(world.robot), monitor.GetInputPort("robot_state"))
    builder.Connect(world.scene_graph.get_query_output_port(),
                    monitor.GetInputPort("geometry_query"))
    if command.size() == 2:
        builder.Connect(command, monitor.GetInputPort("command"))
    else:  # position + velocity: the monitor needs the position part
        pos = builder.AddNamedSystem("command_position",
                                     MatrixGain(np.eye(2, command.size())))
        builder.Connect(command, pos.get_input_port())
        builder.Connect(pos.get_output_port(), monitor.GetInputPort("command"))
    for name in ("observations", "reward", "info"):
        builder.ExportOutput(monitor.GetOutputPort(name), name)
    builder.ExportOutput(command, "command")
    builder.ExportOutput(plant.get_state_output_port(world.robot), "robot_state")
    diagram = builder.Build()
    diagram.set_name(f"narrow_passage_{method}")
    return NarrowPassageDiagram(diagram, world, cmd_sys, monitor, sc, models, method,
                                action_scale)
