"""``build_bnc_diagram``: the BNC scenario → a Drake diagram with named handles.

Diagram::

    policy ──desired_pose, desired_pose_rate──► driver (gantry PD, or the arm's impedance)
    plant.body_poses ──► LockMonitor ──► locked, lock_status
    plant.body_poses ──► PlugPoseSensor ──► plug_pose (in the NOMINAL target frame)
    plant.reaction_forces ──► WrenchSensor ──► wrench (tared, filtered, in the plug frame)
    plant.contact_results, generalized contact forces, wrench ──► CollisionMonitor ──► collision
    plant.contact_results ──► PlugContactStats ──► contact_stats

With ``policy=None`` the diagram exports the inputs ``desired_pose`` and
``desired_pose_rate`` instead, for a learner (the gym adapter) to drive.

Driver ``arm`` (iiwa14 + ``kgrl_drake.systems.impedance.CartesianImpedanceController``)
turns the rate into a twist [ω; v] for the controller, and its collision criterion adds
the arm's own signals (links touching the board or jack, anomalous joint torques); see
``_add_arm_systems``. The one collision criterion is the scenario's ``monitor`` section.

Frames: J = jack top (z out of the board); T = X_JT, the plug's locked pose (z into the
jack); T_nom = where T would be if the jack sat at its nominal pose. The robot acts in
T_nom (paper §IV-B), the lock monitor judges in the true T. The jack is built at its
nominal pose; ``BncDiagram.apply_jack_error(context, error)`` moves it (and scales its
friction) in a Context, so one diagram serves every episode.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pydrake.geometry import ProximityProperties, RoleAssign, SceneGraph
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.meshcat import ContactVisualizer, ContactVisualizerParams  # noqa: F401
from pydrake.multibody.parsing import ModelDirectives, Parser, ProcessModelDirectives
from pydrake.multibody.plant import AddMultibodyPlant, CoulombFriction, MultibodyPlant
from pydrake.multibody.tree import PdControllerGains
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import Multiplexer

from kgrl_drake.tasks.bnc.lock_monitor import LockMonitor
from kgrl_drake.tasks.bnc.pose_sensor import PlugPoseSensor
from kgrl_drake.tasks.bnc.contact_stats import PlugContactStats
from kgrl_drake.systems.impedance import pose6_to_rigid_transform
from kgrl_drake import resources
from kgrl_drake.tasks.bnc.scenario import BncScenario, ScenarioError
from kgrl_drake.tasks.bnc.uncertainty import NOMINAL, JackError

# The plug's locked pose in the jack frame: seated (P origin on J origin), P z = −J z,
# lugs (J ±x) at the closed end of the slots (P ±x). See models/bnc/generate_bnc_models.py.
X_JT = RigidTransform(RotationMatrix.MakeXRotation(math.pi), [0.0, 0.0, 0.0])
PLUG_MODEL, JACK_MODEL, GANTRY_MODEL = "bnc_plug", "bnc_jack", "bnc_gantry"


@dataclass
class BncDiagram:
    """A built BNC world and its handles."""

    diagram: Diagram
    plant: MultibodyPlant
    scene_graph: SceneGraph
    scenario: BncScenario
    X_WT_nominal: RigidTransform          # the frame the robot acts in
    lock_monitor: LockMonitor
    contact_stats: PlugContactStats
    pose_sensor: PlugPoseSensor
    collision_monitor: Any
    policy: Any = None
    visualizer: Any = None
    driver: str = "gantry"
    handles: dict = field(default_factory=dict)

    def _X_PC(self, error: JackError) -> RigidTransform:
        """The jack weld's pose (child in parent) with ``error`` applied."""
        jk = self.scenario.jack
        return RigidTransform(RotationMatrix.MakeZRotation(math.radians(jk.nominal_yaw_deg)
                                                            + error.dyaw),
                              [jk.nominal_xy[0] + error.dx, jk.nominal_xy[1] + error.dy, 0.0])

    def X_WT_true(self, error: JackError) -> RigidTransform:
        """The true locked pose when the jack has ``error``."""
        h = self.handles
        return h["X_W_parent"] @ self._X_PC(error) @ h["X_child_top"] @ X_JT

    def X_TnomT(self, error: JackError) -> RigidTransform:
        """The true target frame seen from the nominal one (the error the robot doesn't know)."""
        return self.X_WT_nominal.inverse() @ self.X_WT_true(error)

    def apply_jack_error(self, root_context, error: JackError) -> None:
        """Move the jack by ``error`` (board frame) and scale its friction, in ``root_context``
        (a context of ``diagram`` or of a diagram that contains it)."""
        if not isinstance(error, JackError):
            raise TypeError(f"error: expected a JackError, got {type(error).__name__}")
        h = self.handles
        # The weld fixes the child frame at X_PC_nom in the parent; the jack body then sits
        # at X_PC_nom X_child_body. Moving the child frame inside the body to
        # X_body_child0 X_PC_err^-1 X_PC_nom puts the body at X_PC_err X_child0_body.
        X_body_child = h["X_body_child0"] @ self._X_PC(error).inverse() @ self._X_PC(NOMINAL)
        plant_ctx = self.plant.GetMyMutableContextFromRoot(root_context)
        h["jack_child_frame"].SetPoseInParentFrame(plant_ctx, X_body_child)
        sg_ctx = self.scene_graph.GetMyMutableContextFromRoot(root_context)
        mu = float(self.scenario.jack.mu) * error.friction_scale
        inspector = self.scene_graph.model_inspector()
        for gid in h["jack_geometries"]:
            props = ProximityProperties(inspector.GetProximityProperties(gid))
            props.UpdateProperty("material", "coulomb_friction", CoulombFriction(mu, mu))
            self.scene_graph.AssignRole(sg_ctx, self.plant.get_source_id(), gid, props,
                                        RoleAssign.kReplace)

    def start_pose(self) -> np.ndarray:
        """The plug's initial pose in T_nom (set by ``set_initial_pose``)."""
        return np.asarray(self.handles["start_pose"], dtype=float)

    def set_initial_pose(self, root_context, pose_nominal) -> None:
        """Put the plug at ``pose_nominal`` (6, in T_nom), at rest."""
        pose_nominal = np.asarray(pose_nominal, dtype=float)
        plant_context = self.plant.GetMyMutableContextFromRoot(root_context)
        if self.driver == "gantry":
            gantry = self.plant.GetModelInstanceByName(GANTRY_MODEL)
            self.plant.SetPositions(plant_context, gantry, pose_nominal)
            self.plant.SetVelocities(plant_context, gantry, np.zeros(6))
        else:
            self.handles["set_arm_pose"](plant_context, pose_nominal)


def _jack_frames(plant: MultibodyPlant, scenario: BncScenario):
    parent = scenario.jack.parent_frame.split("::")
    child = scenario.jack.child_frame.split("::")
    try:
        parent_frame = plant.GetFrameByName(parent[1], plant.GetModelInstanceByName(parent[0]))
        child_frame = plant.GetFrameByName(child[1], plant.GetModelInstanceByName(child[0]))
    except RuntimeError as err:
        raise ScenarioError(f"jack.parent_frame / jack.child_frame: {err}") from None
    jack = plant.GetModelInstanceByName(JACK_MODEL)
    top = plant.GetFrameByName("jack_top", jack)
    X_child_top = child_frame.GetFixedPoseInBodyFrame().inverse() @ top.GetFixedPoseInBodyFrame()
    return parent_frame, child_frame, X_child_top


def build_bnc_diagram(scenario: BncScenario, *, policy=None, meshcat=None, start_pose=None,
                      publish_period: float = 1 / 32,
                      contact_visualizer: bool = False) -> BncDiagram:
    """Build the BNC world of ``scenario`` (see ``diagrams/bnc_insertion.yaml``), with the
    jack at its nominal pose (``BncDiagram.apply_jack_error`` moves it in a Context).

    policy: a system with outputs ``desired_pose`` and ``desired_pose_rate`` (6 each, in
        T_nom), e.g. ``PoseTrajectorySource``; None exports those two inputs.
    meshcat: a ``Meshcat`` to visualise into (None: no visualiser).
    start_pose: the plug's initial pose in T_nom (default: 30 mm above, at the
        slot-entry twist of −90°).
    """
    if not isinstance(scenario, BncScenario):
        raise TypeError(f"scenario: expected a BncScenario (load_scenario()), "
                        f"got {type(scenario).__name__}")
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(scenario.plant_config, builder)
    parser = Parser(plant)
    parser.package_map().AddPackageXml(str(resources.models_package_xml()))
    driver = scenario.driver
    directives = list(scenario.directives)
    field_name = "directives"
    if driver == "arm":
        directives += scenario.arm.directives
        field_name = "directives / arm.directives"
    try:
        ProcessModelDirectives(ModelDirectives(directives=directives), plant, parser)
    except RuntimeError as err:
        raise ScenarioError(f"{field_name}: {str(err).strip().splitlines()[0]}") from None
    for name in (PLUG_MODEL, JACK_MODEL):
        if not plant.HasModelInstanceNamed(name):
            raise ScenarioError(f"directives: no model named {name!r}")

    # The jack, welded at its nominal pose on the board.
    parent_frame, child_frame, X_child_top = _jack_frames(plant, scenario)
    jk = scenario.jack
    X_PC_nom = RigidTransform(RotationMatrix.MakeZRotation(math.radians(jk.nominal_yaw_deg)),
                              [*jk.nominal_xy, 0.0])
    plant.WeldFrames(parent_frame, child_frame, X_PC_nom)
    # T_nom in the jack's parent frame (the board): where the robot believes T is.
    X_parent_Tnom = X_PC_nom @ X_child_top @ X_JT
    jack = plant.GetModelInstanceByName(JACK_MODEL)
    handles: dict = {"jack_child_frame": child_frame, "X_child_top": X_child_top,
                     "X_body_child0": child_frame.GetFixedPoseInBodyFrame()}
    plug = plant.GetModelInstanceByName(PLUG_MODEL)
    plug_tip = plant.GetFrameByName("plug_tip", plug)
    if driver == "gantry":
        _add_gantry(plant, parser, scenario, parent_frame, X_parent_Tnom, plug_tip)
    plant.Finalize()

    inspector = scene_graph.model_inspector()
    handles["jack_geometries"] = [gid for b in plant.GetBodyIndices(jack)
                                  for gid in plant.GetCollisionGeometriesForBody(plant.get_body(b))]
    for gid in handles["jack_geometries"]:  # the scenario's nominal friction
        props = ProximityProperties(inspector.GetProximityProperties(gid))
        props.UpdateProperty("material", "coulomb_friction", CoulombFriction(jk.mu, jk.mu))
        scene_graph.AssignRole(plant.get_source_id(), gid, props, RoleAssign.kReplace)
    plant_context = plant.CreateDefaultContext()
    handles["X_W_parent"] = parent_frame.CalcPoseInWorld(plant_context)
    X_WT_nom = handles["X_W_parent"] @ X_parent_Tnom
    jack_top = plant.GetFrameByName("jack_top", jack)

    # Command path: the policy's pose (and its rate) in T_nom, to the driver.
    if driver == "gantry":
        mux = builder.AddNamedSystem("desired_state_mux", Multiplexer([6, 6]))
        builder.Connect(mux.get_output_port(0), plant.get_desired_state_input_port(
            plant.GetModelInstanceByName(GANTRY_MODEL)))
        pose_sinks, rate_sinks = [mux.get_input_port(0)], [mux.get_input_port(1)]
    else:
        pose_sinks, rate_sinks = _add_arm_systems(builder, plant, scenario, plug_tip, X_WT_nom,
                                                  handles)
    if policy is not None:
        builder.AddNamedSystem("policy", policy)
        for port in pose_sinks:
            builder.Connect(policy.GetOutputPort("desired_pose"), port)
        for port in rate_sinks:
            builder.Connect(policy.GetOutputPort("desired_pose_rate"), port)
    else:
        for name, sinks in (("desired_pose", pose_sinks), ("desired_pose_rate", rate_sinks)):
            builder.ExportInput(sinks[0], name)
            for port in sinks[1:]:
                builder.ConnectInput(name, port)

    # Sensing.
    lk = scenario.lock
    lock = builder.AddNamedSystem("lock_monitor", LockMonitor(
        plant, plug_tip, jack_top, X_JT, depth_tol=lk.depth_tol,
        lateral_tol=lk.lateral_tol, tilt_tol=math.radians(lk.tilt_tol_deg),
        angle_tol=math.radians(lk.angle_tol_deg), period=lk.period))
    builder.Connect(plant.get_body_poses_output_port(), lock.get_input_port(0))
    sensor = builder.AddNamedSystem("plug_pose_sensor", PlugPoseSensor(plant, plug_tip, X_WT_nom))
    builder.Connect(plant.get_body_poses_output_port(), sensor.get_input_port(0))
    stats = builder.AddNamedSystem("plug_contact_stats", PlugContactStats(
        [plug_tip.body().index()], period=scenario.plant_config.time_step))
    builder.Connect(plant.get_contact_results_output_port(), stats.get_input_port(0))
    builder.ExportOutput(lock.GetOutputPort("locked"), "locked")
    builder.ExportOutput(lock.GetOutputPort("lock_status"), "lock_status")
    builder.ExportOutput(sensor.GetOutputPort("plug_pose"), "plug_pose")
    builder.ExportOutput(stats.GetOutputPort("contact_stats"), "contact_stats")
    builder.ExportOutput(plant.get_state_output_port(), "plant_state")
    wrench, collision = _add_monitors(builder, plant, scenario, plug_tip, handles)
    builder.ExportOutput(wrench.GetOutputPort("wrench"), "wrench")
    builder.ExportOutput(collision.GetOutputPort("collision_latched"), "collision")

    visualizer = None
    if meshcat is not None:
        from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams

        visualizer = MeshcatVisualizer.AddToBuilder(
            builder, scene_graph, meshcat, MeshcatVisualizerParams(publish_period=publish_period))
        if contact_visualizer:
            ContactVisualizer.AddToBuilder(builder, plant, meshcat,
                                           ContactVisualizerParams(newtons_per_meter=200.0))
    diagram = builder.Build()
    diagram.set_name("bnc_insertion")
    if start_pose is None:
        start_pose = np.array([0.0, 0.0, -0.030, -math.pi / 2, 0.0, 0.0])
    handles["start_pose"] = np.asarray(start_pose, dtype=float)
    return BncDiagram(diagram, plant, scene_graph, scenario, X_WT_nom, lock, stats, sensor,
                      collision, policy, visualizer, driver, handles)


def _add_gantry(plant, parser, scenario, parent_frame, X_parent_Tnom, plug_tip) -> None:
    """The 6-DoF gantry, based at T_nom: its joints are the pose [x y z a_z a_y a_x] of P
    in T_nom. SAP's PD actuators make it a diagonal impedance K, D (scenario ``gantry``),
    gravity-compensated (gravity disabled on the gantry and the plug)."""
    (gantry,) = parser.AddModels(url="package://kgrl_drake_models/bnc/bnc_gantry.sdf")
    plant.WeldFrames(parent_frame, plant.GetFrameByName("gantry_base", gantry), X_parent_Tnom)
    plant.WeldFrames(plant.GetFrameByName("gantry_tool", gantry), plug_tip, RigidTransform())
    g = scenario.gantry
    names = ["x", "y", "z", "rz", "ry", "rx"]
    for i, name in enumerate(names):
        act = plant.GetJointActuatorByName(f"gantry_joint_{name}", gantry)
        act.set_controller_gains(PdControllerGains(p=g.stiffness[i], d=g.damping[i]))
        act.set_effort_limit(g.effort_limits[i])
    plant.set_gravity_enabled(gantry, False)
    plant.set_gravity_enabled(plant.GetModelInstanceByName(PLUG_MODEL), False)


def _add_monitors(builder, plant, scenario, plug_tip, handles):
    """The wrench sensor at the plug weld (f_t at the compliance centre P, tared, filtered)
    and the scenario's one collision criterion (``monitor``): the filtered wrench's force,
    low-passed again at ``force_cutoff_hz`` (a sustained force), above ``force_threshold``;
    with the arm also its links touching the board or jack, and its filtered external
    joint torques above ``joint_torque_thresholds``."""
    from kgrl_drake.systems.collision import CollisionMonitor
    from kgrl_drake.systems.wrench import WrenchSensor

    mon = scenario.monitor
    plug_body = plug_tip.body()
    weld = next(plant.get_joint(j) for j in plant.GetJointIndices()
                if plant.get_joint(j).child_body().index() == plug_body.index())
    wrench = builder.AddNamedSystem("wrench_sensor", WrenchSensor(
        plant, weld, sensor_frame=plug_tip, cutoff_hz=mon.wrench_cutoff_hz,
        period=mon.period, tare_time=0.0))
    builder.Connect(plant.get_reaction_forces_output_port(), wrench.get_input_port(0))
    kw = {}
    if scenario.driver == "arm":
        iiwa = plant.GetModelInstanceByName("iiwa14")
        kw = dict(forbidden_bodies=[iiwa],
                  environment_bodies=[plant.GetModelInstanceByName(n)
                                      for n in ("task_board", JACK_MODEL)],
                  joint_torque_thresholds=mon.joint_torque_thresholds,
                  torque_cutoff_hz=mon.torque_cutoff_hz)
    collision = builder.AddNamedSystem("collision_monitor", CollisionMonitor(
        plant, force_threshold=mon.force_threshold, force_cutoff_hz=mon.force_cutoff_hz,
        period=mon.period, **kw))
    builder.Connect(plant.get_contact_results_output_port(), collision.get_input_port(0))
    builder.Connect(wrench.GetOutputPort("wrench"), collision.GetInputPort("wrench"))
    if scenario.driver == "arm":
        builder.Connect(plant.get_generalized_contact_forces_output_port(iiwa),
                        collision.GetInputPort("external_joint_torques"))
    handles.update(wrench_sensor=wrench, collision_monitor=collision)
    return wrench, collision


def _add_arm_systems(builder, plant, scenario, plug_tip, X_WT_nom, handles):
    """The iiwa14 with the Cartesian impedance controller on P (the compliance centre)."""
    from kgrl_drake.systems.impedance import CartesianImpedanceController
    from kgrl_drake.systems.impedance import PoseRateToTwist

    a = scenario.arm
    iiwa = plant.GetModelInstanceByName("iiwa14")
    q0 = np.asarray(a.q_nominal, dtype=float)
    # The model's joint limits are known only once it is parsed: checked here, not in the
    # scenario (a posture beyond them builds and then runs into the limits).
    lower = plant.GetPositionsFromArray(iiwa, plant.GetPositionLowerLimits())
    upper = plant.GetPositionsFromArray(iiwa, plant.GetPositionUpperLimits())
    for i in np.flatnonzero((q0 < lower) | (q0 > upper)):
        raise ScenarioError(f"arm.q_nominal[{i}]: {q0[i]:g} rad is outside the joint's limits "
                            f"[{lower[i]:.3g}, {upper[i]:.3g}]")
    plant.SetDefaultPositions(iiwa, q0)
    ctrl = builder.AddNamedSystem("impedance", CartesianImpedanceController(
        plant, plug_tip, model_instance=iiwa, X_WT=X_WT_nom,
        stiffness=np.asarray(a.stiffness), damping=np.asarray(a.damping),
        nullspace_stiffness=a.nullspace_stiffness, q_nominal=q0,
        torque_limits=np.asarray(a.torque_limits), wrench_limit=np.asarray(a.wrench_limit)))
    builder.Connect(plant.get_state_output_port(iiwa), ctrl.GetInputPort("estimated_state"))
    builder.Connect(ctrl.GetOutputPort("joint_torques"), plant.get_actuation_input_port(iiwa))
    to_twist = builder.AddNamedSystem("pose_rate_to_twist", PoseRateToTwist())
    builder.Connect(to_twist.GetOutputPort("desired_twist"), ctrl.GetInputPort("desired_twist"))

    handles.update(controller=ctrl)

    def set_arm_pose(plant_context, pose_nominal):
        from pydrake.multibody.inverse_kinematics import InverseKinematics
        from pydrake.solvers import Solve

        X_WP = X_WT_nom @ pose6_to_rigid_transform(pose_nominal)
        ik = InverseKinematics(plant, plant_context)
        ik.AddPositionConstraint(plug_tip, [0, 0, 0], plant.world_frame(),
                                 X_WP.translation() - 1e-6, X_WP.translation() + 1e-6)
        ik.AddOrientationConstraint(plug_tip, RotationMatrix(), plant.world_frame(),
                                    X_WP.rotation(), 1e-5)
        prog = ik.get_mutable_prog()
        q = ik.q()
        q_guess = plant.GetPositions(plant_context).copy()
        q_guess[plant.GetPositionsFromArray(iiwa, np.arange(plant.num_positions())).astype(int)] = q0
        prog.AddQuadraticErrorCost(np.eye(len(q)), q_guess, q)
        prog.SetInitialGuess(q, q_guess)
        result = Solve(prog)
        if not result.is_success():
            # Bad input, most often: a jack placed where the arm cannot reach above it.
            raise ValueError("set_initial_pose: the arm cannot reach the start pose "
                             f"{np.round(pose_nominal, 4)} (inverse kinematics failed; check "
                             "jack.nominal_xy, arm.directives and arm.q_nominal)")
        plant.SetPositions(plant_context, result.GetSolution(q))
        plant.SetVelocities(plant_context, iiwa, np.zeros(plant.num_velocities(iiwa)))

    handles["set_arm_pose"] = set_arm_pose
    return ([ctrl.GetInputPort("desired_pose"), to_twist.GetInputPort("desired_pose")],
            [to_twist.GetInputPort("desired_pose_rate")])
