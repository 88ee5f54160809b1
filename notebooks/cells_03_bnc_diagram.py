"""Cells of notebooks/03_bnc_diagram.ipynb: the BNC diagram piece by piece (see generate.py)."""

CELLS = [
    ('md', '''# 03 — The BNC world as a Drake diagram, piece by piece

The simulated version of the paper's real-robot task (§IV-B): a torque-controlled iiwa14
with a BNC plug at its flange, a BNC jack with two bayonet lugs on a task board, Cartesian
impedance control, wrench, collision and lock sensing. Insertion needs three stages:
**align**, **push** along the axis, and a **quarter turn** that follows the L-slot to the
locked end.

This notebook builds the world one piece at a time with the same public pieces
`kgrl_drake.tasks.bnc.build_bnc_diagram` uses — the plant from the scenario's model
directives, the jack at this episode's pose, the impedance controller, the sensors and
monitors, a scripted policy — connects them, draws the system graph and runs the
insertion.'''),
    ('code', '''import math
import numpy as np
import matplotlib.pyplot as plt
from kgrl_drake.tasks.bnc import DEFAULT_SCENARIO, draw_jack_error, load_scenario

scenario = load_scenario()                        # diagrams/bnc_insertion.yaml: a BncScenario
error = draw_jack_error(scenario, seed=4)          # this episode's jack pose error
print(DEFAULT_SCENARIO.name, "| driver:", scenario.driver, "|", scenario.plant_config)
print("jack error:", {k: round(v, 5) for k, v in error.as_dict().items()})'''),
    ('md', '''## 1. Plant and scene graph from the model directives

SAP with point contact at 2 ms (the YAML gives the measured reasons): the scenario's
`plant_config` is a Drake `MultibodyPlantConfig`. Its `directives` (board, jack, plug) and
`arm.directives` (the iiwa14, welded to the world, the plug welded to its flange) are
Drake `ModelDirective`s. The models resolve offline: `models/package.xml` registers
`package://kgrl_drake_models/...`.'''),
    ('code', '''from pydrake.multibody.parsing import ModelDirectives, Parser, ProcessModelDirectives
from pydrake.multibody.plant import AddMultibodyPlant
from pydrake.systems.framework import DiagramBuilder
from kgrl_drake import resources

builder = DiagramBuilder()
plant, scene_graph = AddMultibodyPlant(scenario.plant_config, builder)
parser = Parser(plant)
parser.package_map().AddPackageXml(str(resources.models_package_xml()))
ProcessModelDirectives(ModelDirectives(directives=scenario.directives + scenario.arm.directives),
                       plant, parser)
for name in ("task_board", "bnc_jack", "bnc_plug", "iiwa14"):
    m = plant.GetModelInstanceByName(name)
    print(f"{name:10s} bodies={len(plant.GetBodyIndices(m))}  joints={len(plant.GetJointIndices(m))}")
plug_tip = plant.GetFrameByName("plug_tip")
print("plug collision pieces (convex sleeve sectors + body):",
      len(plant.GetCollisionGeometriesForBody(plug_tip.body())))'''),
    ('md', '''## 2. The jack at this episode's pose; the target frames

Here the jack is welded to the board at its nominal pose composed with the drawn error
(the builder welds it at the nominal pose and `BncDiagram.apply_jack_error` moves it in a
Context, so one diagram serves every episode). T is the plug's locked pose in the jack
(`X_JT`); T_nom is where T would be without the error. The robot acts in T_nom — it does
not know the error — while the lock monitor judges in the true T.'''),
    ('code', '''from pydrake.math import RigidTransform, RotationMatrix
from kgrl_drake.tasks.bnc import X_JT

jk = scenario.jack
board_top = plant.GetFrameByName("board_top")
jack_base = plant.GetFrameByName("jack_base")
jack_top = plant.GetFrameByName("jack_top")
yaw = math.radians(jk.nominal_yaw_deg)
X_board_jack_nominal = RigidTransform(RotationMatrix.MakeZRotation(yaw), [*jk.nominal_xy, 0.0])
X_board_jack_true = RigidTransform(RotationMatrix.MakeZRotation(yaw + error.dyaw),
                                   [jk.nominal_xy[0] + error.dx, jk.nominal_xy[1] + error.dy, 0.0])
plant.WeldFrames(board_top, jack_base, X_board_jack_true)
plant.Finalize()

iiwa = plant.GetModelInstanceByName("iiwa14")
q_nominal = np.asarray(scenario.arm.q_nominal)
plant.SetDefaultPositions(iiwa, q_nominal)
context = plant.CreateDefaultContext()
X_base_top = jack_base.GetFixedPoseInBodyFrame().inverse() @ jack_top.GetFixedPoseInBodyFrame()
X_WT_nominal = board_top.CalcPoseInWorld(context) @ X_board_jack_nominal @ X_base_top @ X_JT
X_WT_true = jack_top.CalcPoseInWorld(context) @ X_JT
X_TnomT = X_WT_nominal.inverse() @ X_WT_true
print("T in T_nom (what the robot does not know):", np.round(X_TnomT.translation() * 1e3, 3), "mm,",
      round(math.degrees(math.atan2(X_TnomT.rotation().matrix()[1, 0],
                                    X_TnomT.rotation().matrix()[0, 0])), 3), "deg")'''),
    ('md', '''## 3. The Cartesian impedance controller

τ = Jᵀ(K e + D(V_d − V)) − g(q) + Nᵀτ₀ on the plug's compliance centre, in T_nom, with the
gains of the scenario (`[rot; trans]`), a null-space pull to `q_nominal` and the iiwa's
torque limits. The policy gives a pose and its rate; `PoseRateToTwist` turns the rate
into the twist [ω; v] the controller wants.'''),
    ('code', '''from kgrl_drake.systems import CartesianImpedanceController, PoseRateToTwist

arm = scenario.arm
controller = builder.AddNamedSystem("impedance", CartesianImpedanceController(
    plant, plug_tip, model_instance=iiwa, X_WT=X_WT_nominal, stiffness=arm.stiffness,
    damping=arm.damping, nullspace_stiffness=arm.nullspace_stiffness, q_nominal=q_nominal,
    torque_limits=arm.torque_limits))
builder.Connect(plant.get_state_output_port(iiwa), controller.GetInputPort("estimated_state"))
builder.Connect(controller.GetOutputPort("joint_torques"), plant.get_actuation_input_port(iiwa))
to_twist = builder.AddNamedSystem("pose_rate_to_twist", PoseRateToTwist())
builder.Connect(to_twist.GetOutputPort("desired_twist"), controller.GetInputPort("desired_twist"))'''),
    ('md', '''## 4. Sensors and monitors

- `WrenchSensor`: the plug weld's reaction → the wrench at the compliance centre in the
  plug frame, tared, through a 30 Hz first-order filter kept in the discrete state.
- `CollisionMonitor`: the scenario's one collision criterion (`monitor`): an arm link
  touching the board or the jack, the arm's filtered external joint torques above their
  per-joint thresholds, or a sustained F/T force (low-passed again at `force_cutoff_hz`)
  above the threshold; latched in the Context.
- `LockMonitor`: the lugs seated at the slot ends and the plug turned through the lock
  angle, judged in the true T; latched.
- `PlugPoseSensor` (the pose p in T_nom, what the policy observes) and `PlugContactStats`
  (force and penetration statistics of the plug's contacts).'''),
    ('code', '''from kgrl_drake.systems import CollisionMonitor, WrenchSensor
from kgrl_drake.tasks.bnc.contact_stats import PlugContactStats
from kgrl_drake.tasks.bnc.lock_monitor import LockMonitor
from kgrl_drake.tasks.bnc.pose_sensor import PlugPoseSensor

plug_body = plug_tip.body()
weld = next(plant.get_joint(j) for j in plant.GetJointIndices()
            if plant.get_joint(j).child_body().index() == plug_body.index())
mon = scenario.monitor
wrench = builder.AddNamedSystem("wrench_sensor", WrenchSensor(
    plant, weld, sensor_frame=plug_tip, cutoff_hz=mon.wrench_cutoff_hz, period=mon.period,
    tare_time=0.0))
builder.Connect(plant.get_reaction_forces_output_port(), wrench.get_input_port(0))
collision = builder.AddNamedSystem("collision_monitor", CollisionMonitor(
    plant, forbidden_bodies=[iiwa],
    environment_bodies=[plant.GetModelInstanceByName(n) for n in ("task_board", "bnc_jack")],
    force_threshold=mon.force_threshold, force_cutoff_hz=mon.force_cutoff_hz, period=mon.period,
    joint_torque_thresholds=mon.joint_torque_thresholds, torque_cutoff_hz=mon.torque_cutoff_hz))
builder.Connect(plant.get_contact_results_output_port(), collision.get_input_port(0))
builder.Connect(wrench.GetOutputPort("wrench"), collision.GetInputPort("wrench"))
builder.Connect(plant.get_generalized_contact_forces_output_port(iiwa),
                collision.GetInputPort("external_joint_torques"))
lk = scenario.lock
lock = builder.AddNamedSystem("lock_monitor", LockMonitor(
    plant, plug_tip, jack_top, X_JT, depth_tol=lk.depth_tol, lateral_tol=lk.lateral_tol,
    tilt_tol=math.radians(lk.tilt_tol_deg), angle_tol=math.radians(lk.angle_tol_deg),
    period=lk.period))
builder.Connect(plant.get_body_poses_output_port(), lock.get_input_port(0))
pose_sensor = builder.AddNamedSystem("plug_pose_sensor", PlugPoseSensor(plant, plug_tip, X_WT_nominal))
builder.Connect(plant.get_body_poses_output_port(), pose_sensor.get_input_port(0))
stats = builder.AddNamedSystem("plug_contact_stats", PlugContactStats(
    [plug_body.index()], period=scenario.plant_config.time_step))
builder.Connect(plant.get_contact_results_output_port(), stats.get_input_port(0))'''),
    ('md', '''## 5. A policy and a logger

The scripted demonstrator knows the true geometry: align 8 mm above the jack at the
slot-entry twist (−90°), push past the seat, turn to the slot's closed end. Its waypoints
are planned in T and re-expressed in T_nom, where the controller acts; a
`PoseTrajectorySource` (Drake's `TrajectorySource` inside) plays them. A learner would
drive these two ports instead (`kgrl_drake.envs`).'''),
    ('code', '''from pydrake.systems.primitives import VectorLogSink
from kgrl_drake.tasks.bnc import PoseTrajectorySource, scripted_waypoints
from kgrl_drake.tasks.bnc.policies import change_frame

times, poses = scripted_waypoints(0, variation=False)
policy = builder.AddNamedSystem("policy", PoseTrajectorySource(times, change_frame(poses, X_TnomT)))
builder.Connect(policy.GetOutputPort("desired_pose"), controller.GetInputPort("desired_pose"))
builder.Connect(policy.GetOutputPort("desired_pose"), to_twist.GetInputPort("desired_pose"))
builder.Connect(policy.GetOutputPort("desired_pose_rate"), to_twist.GetInputPort("desired_pose_rate"))
logger = builder.AddNamedSystem("pose_log", VectorLogSink(6, 0.01))
builder.Connect(pose_sensor.GetOutputPort("plug_pose"), logger.get_input_port())
diagram = builder.Build()
diagram.set_name("bnc_insertion")
print(f"{len(diagram.GetSystems())} systems; waypoints at t =", np.round(times, 2))'''),
    ('md', '''## 6. The system graph

`Diagram.GetGraphvizString` rendered to SVG by graphviz's `dot` (Debian package
`graphviz`), with the plant split into an input and an output node (`plant/split`) so
the feedback loop reads left to right. The plant's state feeds the controller and the
sensors; the contact results feed the collision monitor and the statistics.'''),
    ('code', '''import re, shutil, subprocess
from IPython.display import SVG, display

if shutil.which("dot") is None:
    raise RuntimeError("this cell needs graphviz's `dot` (Debian: apt-get install graphviz)")
dot = diagram.GetGraphvizString(max_depth=1, options={"plant/split": "I/O"})
svg = subprocess.run(["dot", "-Tsvg"], input=dot.encode(), capture_output=True, check=True).stdout
# Fit the page's width (the viewBox keeps the proportions) instead of dot's point size.
display(SVG(re.sub(rb'<svg width="[^"]*" height="[^"]*"', b'<svg width="100%"', svg)))'''),
    ('md', '''## 7. The scripted insertion

The arm starts with the plug at the first waypoint: inverse kinematics for the plug's
pose, the null-space posture as the initial guess.'''),
    ('code', '''from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.solvers import Solve
from pydrake.systems.analysis import Simulator
from kgrl_drake.systems import pose6_to_rigid_transform

simulator = Simulator(diagram)
root = simulator.get_mutable_context()
plant_context = plant.GetMyMutableContextFromRoot(root)
X_WP = X_WT_nominal @ pose6_to_rigid_transform(change_frame(poses, X_TnomT)[0])
ik = InverseKinematics(plant, plant_context)
ik.AddPositionConstraint(plug_tip, [0, 0, 0], plant.world_frame(),
                         X_WP.translation() - 1e-6, X_WP.translation() + 1e-6)
ik.AddOrientationConstraint(plug_tip, RotationMatrix(), plant.world_frame(), X_WP.rotation(), 1e-5)
ik.get_mutable_prog().AddQuadraticErrorCost(np.eye(7), q_nominal, ik.q())
ik.get_mutable_prog().SetInitialGuess(ik.q(), q_nominal)
solution = Solve(ik.prog())
assert solution.is_success()
plant.SetPositions(plant_context, iiwa, solution.GetSolution(ik.q()))
simulator.Initialize()
simulator.AdvanceTo(float(times[-1]))

lock_context = lock.GetMyContextFromRoot(root)
print("locked:", bool(lock.GetOutputPort("locked").Eval(lock_context)[0]),
      "at t =", round(float(lock.GetOutputPort("lock_time").Eval(lock_context)[0]), 3), "s")
print("arm collision:", bool(collision.GetOutputPort("collision_latched").Eval(
    collision.GetMyContextFromRoot(root))[0]))
print("final wrench [N m, N]:", np.round(wrench.GetOutputPort("wrench").Eval(
    wrench.GetMyContextFromRoot(root)), 2))
assert lock.GetOutputPort("locked").Eval(lock_context)[0] > 0.5'''),
    ('code', '''log = logger.FindLog(root)
t, p = log.sample_times(), log.data().T
fig, ax = plt.subplots(1, 2, figsize=(10, 3.2))
for k, name in enumerate("xyz"):
    ax[0].plot(t, p[:, k] * 1e3, label=name)
ax[0].set(xlabel="t [s]", ylabel="position in T_nom [mm]", title="plug position")
ax[0].legend()
for k, name in zip((3, 4, 5), ("a_z", "a_y", "a_x")):
    ax[1].plot(t, np.degrees(p[:, k]), label=name)
ax[1].axvline(lock.GetOutputPort("lock_time").Eval(lock_context)[0], color="k", ls="--", lw=0.8,
              label="locked")
ax[1].set(xlabel="t [s]", ylabel="angle [deg]", title="plug orientation")
ax[1].legend()
plt.tight_layout()
plt.show()'''),
    ('md', '''`build_bnc_diagram(scenario)` builds this same world in one call (plus the gantry driver,
the jack's friction factor and a meshcat visualiser; `apply_jack_error` then sets the
error in a Context), and
`kgrl sim --task bnc --policy replay --seed S` replays the demonstrations' mean in the
nominal frame — under the jack's pose error it mostly fails (`kgrl bench bnc`), which is
what KGRL fixes.'''),
]
