"""CartesianImpedanceController on the iiwa14 SDF with a 0.3 kg tool, SAP at 1 ms."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from arm_fixture import Q_NOMINAL, build_arm, build_controlled_arm  # noqa: E402
from pydrake.common.value import AbstractValue  # noqa: E402
from pydrake.math import RigidTransform, RotationMatrix  # noqa: E402
from pydrake.common.eigen_geometry import AngleAxis  # noqa: E402
from pydrake.multibody.tree import JacobianWrtVariable  # noqa: E402

from kgrl_drake.systems.impedance import (  # noqa: E402
    CartesianImpedanceController,
    pose6_to_rigid_transform,
    rigid_transform_to_pose6,
    rotation_log,
)

IIWA_TORQUE_LIMITS = np.array([320, 320, 176, 176, 110, 40, 40], dtype=float)


def _rot_err(X_a: RigidTransform, X_b: RigidTransform) -> float:
    return float(np.linalg.norm(rotation_log(X_a.rotation() @ X_b.rotation().inverse())))


# --- pure helpers --------------------------------------------------------------------------

def test_pose6_is_zyx_euler_and_round_trips():
    p6 = np.array([0.1, -0.2, 0.3, 0.4, -0.5, 0.6])  # x y z a_z a_y a_x
    X = pose6_to_rigid_transform(p6)
    R_expected = (RotationMatrix.MakeZRotation(0.4) @ RotationMatrix.MakeYRotation(-0.5)
                  @ RotationMatrix.MakeXRotation(0.6))
    np.testing.assert_allclose(X.rotation().matrix(), R_expected.matrix(), atol=1e-12)
    np.testing.assert_allclose(X.translation(), p6[:3])
    np.testing.assert_allclose(rigid_transform_to_pose6(X), p6, atol=1e-12)


def test_pose6_rejects_bad_input():
    with pytest.raises(ValueError, match="pose6"):
        pose6_to_rigid_transform([1, 2, 3])
    with pytest.raises(ValueError, match="finite"):
        pose6_to_rigid_transform([0, 0, np.nan, 0, 0, 0])


def test_constructor_errors_name_the_field():
    arm = build_arm()
    with pytest.raises(ValueError, match="stiffness"):
        CartesianImpedanceController(arm.plant, arm.tcp, model_instance=arm.arm, stiffness=[1, 2, 3])
    with pytest.raises(ValueError, match="damping"):
        CartesianImpedanceController(arm.plant, arm.tcp, model_instance=arm.arm, damping=-1.0 * np.ones(6))
    with pytest.raises(ValueError, match="q_nominal"):
        CartesianImpedanceController(arm.plant, arm.tcp, model_instance=arm.arm, q_nominal=np.zeros(3))
    with pytest.raises(ValueError, match="torque_limits"):
        CartesianImpedanceController(arm.plant, arm.tcp, model_instance=arm.arm, torque_limits=np.ones(3))


# --- static evaluations ----------------------------------------------------------------------

def _controller_at(q, **kwargs):
    arm = build_arm()
    X_WT = arm.tcp.CalcPoseInWorld(arm.plant.CreateDefaultContext())
    ctrl = CartesianImpedanceController(arm.plant, arm.tcp, model_instance=arm.arm,
                                        q_nominal=Q_NOMINAL, X_WT=X_WT, **kwargs)
    ctx = ctrl.CreateDefaultContext()
    ctrl.get_estimated_state_input_port().FixValue(ctx, np.concatenate([q, np.zeros(7)]))
    return arm, ctrl, ctx, X_WT


def test_default_torque_limits_come_from_the_sdf_actuators():
    _, ctrl, _, _ = _controller_at(Q_NOMINAL)
    np.testing.assert_allclose(ctrl.torque_limits, IIWA_TORQUE_LIMITS)


def test_orientation_error_is_the_rotation_log_not_an_euler_difference():
    _, ctrl, ctx, _ = _controller_at(Q_NOMINAL)
    axis = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
    theta = 0.8
    # Desired orientation of C in T: the current one (identity in T) rotated by θ about
    # `axis` (expressed in T), plus an offset; the error's rotation part must be θ·axis.
    X_TCd = RigidTransform(RotationMatrix(AngleAxis(theta, axis)), [0.01, -0.02, 0.03])
    ctrl.get_desired_pose_input_port().FixValue(ctx, rigid_transform_to_pose6(X_TCd))
    e = ctrl.GetOutputPort("pose_error").Eval(ctx)
    np.testing.assert_allclose(e[:3], theta * axis, atol=1e-6)
    np.testing.assert_allclose(e[3:], [0.01, -0.02, 0.03], atol=1e-6)
    euler_difference = rigid_transform_to_pose6(X_TCd)[3:][::-1]  # (a_x, a_y, a_z)
    assert np.linalg.norm(euler_difference - theta * axis) > 0.05


def test_desired_pose_transform_overrides_the_pose6_input():
    _, ctrl, ctx, _ = _controller_at(Q_NOMINAL)
    ctrl.get_desired_pose_input_port().FixValue(ctx, np.array([0.05, 0, 0, 0, 0, 0]))
    ctrl.get_desired_pose_transform_input_port().FixValue(
        ctx, AbstractValue.Make(RigidTransform([0.0, 0.02, 0.0])))
    e = ctrl.GetOutputPort("pose_error").Eval(ctx)
    np.testing.assert_allclose(e, [0, 0, 0, 0, 0.02, 0], atol=1e-9)


def test_missing_desired_pose_is_a_clear_error():
    _, ctrl, ctx, _ = _controller_at(Q_NOMINAL)
    with pytest.raises(RuntimeError, match="desired_pose"):
        ctrl.get_joint_torques_output_port().Eval(ctx)


def test_desired_twist_enters_through_the_damping():
    D = np.array([1.0, 1.5, 2.0, 80.0, 100.0, 120.0])
    arm, ctrl, ctx, X_WT = _controller_at(Q_NOMINAL, damping=D, torque_limits=1e4)
    ctrl.get_desired_pose_input_port().FixValue(ctx, np.zeros(6))
    tau0 = ctrl.get_joint_torques_output_port().Eval(ctx).copy()
    V_d_T = np.array([0.1, -0.2, 0.05, 0.03, 0.02, -0.01])
    ctrl.get_desired_twist_input_port().FixValue(ctx, V_d_T)
    tau1 = ctrl.get_joint_torques_output_port().Eval(ctx)
    pc = arm.plant.CreateDefaultContext()
    J = arm.plant.CalcJacobianSpatialVelocity(pc, JacobianWrtVariable.kV, arm.tcp, np.zeros(3),
                                              arm.plant.world_frame(), arm.plant.world_frame())
    R = X_WT.rotation().matrix()
    F_T = D * V_d_T
    F_W = np.concatenate([R @ F_T[:3], R @ F_T[3:]])
    np.testing.assert_allclose(tau1 - tau0, J.T @ F_W, atol=1e-9)


def test_wrench_limit_saturates_the_spring_wrench_per_component():
    """With wrench_limit, a desired pose 20 mm below the tool pushes with the bound (4 N),
    not K e (40 N), while an unsaturated component (x: 2 N) passes unchanged."""
    K = np.array([60.0, 60.0, 60.0, 2000.0, 2000.0, 2000.0])
    limit = np.array([5.0, 5.0, 5.0, 40.0, 40.0, 4.0])
    arm, ctrl, ctx, X_WT = _controller_at(Q_NOMINAL, stiffness=K, damping=np.zeros(6),
                                          torque_limits=1e4, wrench_limit=limit)
    _, free, free_ctx, _ = _controller_at(Q_NOMINAL, stiffness=K, damping=np.zeros(6),
                                          torque_limits=1e4)
    pc = arm.plant.CreateDefaultContext()
    J = arm.plant.CalcJacobianSpatialVelocity(pc, JacobianWrtVariable.kV, arm.tcp, np.zeros(3),
                                              arm.plant.world_frame(), arm.plant.world_frame())
    R = X_WT.rotation().matrix()

    def spring_torque(controller, context):
        port = controller.get_desired_pose_input_port()
        port.FixValue(context, np.zeros(6))
        at_rest = controller.get_joint_torques_output_port().Eval(context).copy()
        port.FixValue(context, np.array([0.001, 0.0, -0.02, 0.0, 0.0, 0.0]))
        return controller.get_joint_torques_output_port().Eval(context) - at_rest

    F_T = np.array([0.0, 0.0, 0.0, 2.0, 0.0, -4.0])
    np.testing.assert_allclose(spring_torque(ctrl, ctx),
                               J.T @ np.concatenate([R @ F_T[:3], R @ F_T[3:]]), atol=1e-6)
    F_free = np.array([0.0, 0.0, 0.0, 2.0, 0.0, -40.0])
    np.testing.assert_allclose(spring_torque(free, free_ctx),
                               J.T @ np.concatenate([R @ F_free[:3], R @ F_free[3:]]), atol=1e-6)
    with pytest.raises(ValueError, match="wrench_limit"):
        _controller_at(Q_NOMINAL, wrench_limit=[1, 1, 1, 1, 1, 0])


def test_nullspace_torque_is_dynamically_consistent():
    """With K = D = 0 the output is -g + N^T tau_0; N^T tau_0 must not accelerate the tool
    (J M^-1 N^T tau_0 = 0) while still pulling the posture towards q_nominal."""
    q = Q_NOMINAL + np.array([0.2, -0.1, 0.3, 0.1, -0.2, 0.1, 0.3])
    arm, ctrl, ctx, _ = _controller_at(q, stiffness=np.zeros(6), damping=np.zeros(6),
                                       nullspace_stiffness=20.0, torque_limits=1e4)
    ctrl.get_desired_pose_input_port().FixValue(ctx, np.zeros(6))
    tau = ctrl.get_joint_torques_output_port().Eval(ctx)
    pc = arm.plant.CreateDefaultContext()
    arm.plant.SetPositions(pc, arm.arm, q)
    tau_ns = tau + arm.plant.CalcGravityGeneralizedForces(pc)
    J = arm.plant.CalcJacobianSpatialVelocity(pc, JacobianWrtVariable.kV, arm.tcp, np.zeros(3),
                                              arm.plant.world_frame(), arm.plant.world_frame())
    M = arm.plant.CalcMassMatrix(pc)
    np.testing.assert_allclose(J @ np.linalg.solve(M, tau_ns), np.zeros(6), atol=1e-6)
    assert np.linalg.norm(tau_ns) > 1.0
    # M^-1 N^T is M^-1 minus its task-space part (PSD): the joint acceleration the projected
    # torque causes still points along the posture torque tau_0 = K_n (q_nominal - q).
    tau0 = 20.0 * (Q_NOMINAL - q)
    assert np.linalg.solve(M, tau_ns) @ tau0 > 1e-3 * np.linalg.solve(M, tau0) @ tau0


def test_torque_limits_clamp():
    limits = np.array([30, 30, 20, 20, 10, 5, 5], dtype=float)
    _, ctrl, ctx, _ = _controller_at(Q_NOMINAL, torque_limits=limits)
    ctrl.get_desired_pose_input_port().FixValue(ctx, np.array([0.2, 0.2, -0.2, 0.5, 0.5, 0.5]))
    tau = ctrl.get_joint_torques_output_port().Eval(ctx)
    assert np.all(np.abs(tau) <= limits + 1e-12)
    assert np.sum(np.isclose(np.abs(tau), limits)) >= 3  # saturated, not merely small
    # The same command with the SDF limits gives larger torques: the clamp did the work.
    _, ctrl2, ctx2, _ = _controller_at(Q_NOMINAL)
    ctrl2.get_desired_pose_input_port().FixValue(ctx2, np.array([0.2, 0.2, -0.2, 0.5, 0.5, 0.5]))
    assert np.any(np.abs(ctrl2.get_joint_torques_output_port().Eval(ctx2)) > limits + 1.0)


def test_torque_limits_hold_in_closed_loop():
    limits = np.array([60, 60, 30, 30, 15, 8, 8], dtype=float)
    ca = build_controlled_arm(torque_limits=limits)
    ca.set_desired_pose6([0.15, 0.0, 0.0, 0.0, 0.0, 0.0])
    ca.simulator.Initialize()
    peak = np.zeros(7)
    for k in range(1, 11):
        ca.simulator.AdvanceTo(0.05 * k)
        tau = ca.controller.get_joint_torques_output_port().Eval(ca.controller_context())
        peak = np.maximum(peak, np.abs(tau))
    assert np.all(peak <= limits + 1e-9)
    assert np.any(np.isclose(peak, limits))


# --- closed loop -----------------------------------------------------------------------------

def test_gravity_hold_drift_below_1mm_over_10s():
    ca = build_controlled_arm()
    X0 = ca.tcp_pose()
    np.testing.assert_allclose(X0.translation(), [0.547, 0.0, 0.341], atol=5e-3)  # tool points down
    assert X0.rotation().matrix()[2, 2] < -0.999
    ca.simulator.AdvanceTo(10.0)
    X = ca.tcp_pose()
    assert np.linalg.norm(X.translation() - X0.translation()) < 1e-3
    assert _rot_err(X, X0) < 1e-3
    assert np.abs(ca.arm.plant.GetVelocities(ca.plant_context())).max() < 1e-3


def test_gravity_compensation_is_needed_for_the_hold():
    """Sanity check of the hold test: the same arm with zero torque sags by centimetres."""
    from pydrake.systems.analysis import Simulator

    arm = build_arm()
    X0 = arm.tcp.CalcPoseInWorld(arm.plant.CreateDefaultContext())
    sim = Simulator(arm.builder.Build())
    pc = arm.plant.GetMyContextFromRoot(sim.get_mutable_context())
    arm.plant.get_actuation_input_port(arm.arm).FixValue(pc, np.zeros(7))
    sim.AdvanceTo(0.3)
    assert np.linalg.norm(arm.tcp.CalcPoseInWorld(pc).translation() - X0.translation()) > 0.02


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_translation_step_response(axis):
    """2 cm step along each axis of T, default gains K = 1000 N/m, D = 120 N·s/m.

    Bound on the overshoot: the task-space inertia Λ at q_nominal has 10.8, 5.1 and 6.9 kg
    on the diagonal (x, y, z of T), so the controller alone gives ζ = D / (2√(K m)) ≥ 0.576,
    for which a second-order system overshoots exp(−πζ/√(1−ζ²)) ≤ 10.9%; the SDF joint
    damping only adds damping, so that is the bound (measured: 4.3%, 1.2%, 3.2%).
    Steady state: no external force, so the error must vanish (< 0.2 mm)."""
    ca = build_controlled_arm()
    step = np.zeros(6)
    step[axis] = 0.02
    ca.set_desired_pose6(step)
    e_log = []
    ca.simulator.Initialize()
    for k in range(1, 151):
        ca.simulator.AdvanceTo(0.01 * k)
        e_log.append(ca.controller.GetOutputPort("pose_error").Eval(ca.controller_context()).copy())
    e = np.array(e_log)
    progress = 0.02 - e[:, 3 + axis]
    assert progress.max() <= 0.02 * 1.109, f"overshoot {progress.max() / 0.02 - 1:.1%}"
    assert np.argmax(progress > 0.018) * 0.01 < 0.6  # 90% rise within 0.6 s
    assert abs(e[-1, 3 + axis]) < 2e-4
    assert np.abs(e[-1, 3:]).max() < 2e-4 and np.linalg.norm(e[-1, :3]) < 1e-3
    assert np.abs(ca.arm.plant.GetVelocities(ca.plant_context())).max() < 1e-2  # settled, stable


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_rotation_step_response(axis):
    """0.1 rad step about each axis of T (K_r = 50 N·m/rad, D_r = 2 N·m·s/rad)."""
    ca = build_controlled_arm()
    X_TCd = RigidTransform(RotationMatrix(AngleAxis(0.1, np.eye(3)[axis])), np.zeros(3))
    ca.set_desired_pose6(rigid_transform_to_pose6(X_TCd))
    ca.simulator.Initialize()
    peak_overshoot = 0.0
    for k in range(1, 151):
        ca.simulator.AdvanceTo(0.01 * k)
        X_TC = ca.X_WT.inverse() @ ca.tcp_pose()
        progress = rotation_log(X_TC.rotation())[axis]
        peak_overshoot = max(peak_overshoot, progress - 0.1)
    assert peak_overshoot < 0.1 * 0.10
    e = ca.controller.GetOutputPort("pose_error").Eval(ca.controller_context())
    assert np.linalg.norm(e[:3]) < 1e-3 and np.abs(e[3:]).max() < 2e-4


def test_compliance_translation_matches_inverse_stiffness():
    """A constant force F at the tool tip gives the deflection K⁻¹F (per axis of T) ±10%."""
    K = np.array([50.0, 50.0, 50.0, 500.0, 1000.0, 2000.0])
    D = np.array([2.0, 2.0, 2.0, 90.0, 120.0, 170.0])
    ca = build_controlled_arm(stiffness=K, damping=D)
    F_T = np.array([8.0, -10.0, 12.0])
    R_WT = ca.X_WT.rotation().matrix()
    ca.apply_external_wrench_at_tcp(np.zeros(3), R_WT @ F_T)
    ca.simulator.AdvanceTo(2.5)
    X_TC = ca.X_WT.inverse() @ ca.tcp_pose()
    expected = F_T / K[3:]
    np.testing.assert_allclose(X_TC.translation(), expected, rtol=0.10)
    assert np.linalg.norm(rotation_log(X_TC.rotation())) < 0.1 * np.linalg.norm(expected) / 0.05


def test_compliance_rotation_matches_inverse_stiffness():
    """A constant torque τ on the tool gives the rotation angle K_r⁻¹τ (per axis of T) ±10%."""
    K = np.array([25.0, 50.0, 100.0, 1000.0, 1000.0, 1000.0])
    ca = build_controlled_arm(stiffness=K, damping=(1.5, 2.0, 3.0, 120.0, 120.0, 120.0))
    tau_T = np.array([0.5, -0.5, 0.8])
    R_WT = ca.X_WT.rotation().matrix()
    ca.apply_external_wrench_at_tcp(R_WT @ tau_T, np.zeros(3))
    ca.simulator.AdvanceTo(2.5)
    X_TC = ca.X_WT.inverse() @ ca.tcp_pose()
    angle = rotation_log(X_TC.rotation())
    np.testing.assert_allclose(angle, tau_T / K[:3], rtol=0.10)
    assert np.linalg.norm(X_TC.translation()) < 1e-3


def test_caches_live_in_the_context_two_contexts_never_mix():
    """The controller keeps no per-evaluation state in Python attributes: two Contexts with
    different states and desired poses, evaluated alternately, each give what a fresh
    controller gives for them (the kinematics and the desired pose are cache entries)."""
    from kgrl_drake.systems.impedance import CartesianImpedanceController

    arm = build_arm()
    ctrl = CartesianImpedanceController(arm.plant, arm.tcp, model_instance=arm.arm,
                                        stiffness=[60.0] * 3 + [2000.0] * 3,
                                        damping=[2.0] * 3 + [60.0] * 3)
    fresh = CartesianImpedanceController(arm.plant, arm.tcp, model_instance=arm.arm,
                                         stiffness=[60.0] * 3 + [2000.0] * 3,
                                         damping=[2.0] * 3 + [60.0] * 3)
    rng = np.random.default_rng(0)
    setups = [(np.concatenate([Q_NOMINAL + rng.normal(0, 0.05, 7), rng.normal(0, 0.1, 7)]),
               rng.normal(0, 0.01, 6)) for _ in range(2)]
    contexts = []
    for x, pose in setups:
        c = ctrl.CreateDefaultContext()
        ctrl.GetInputPort("estimated_state").FixValue(c, x)
        ctrl.GetInputPort("desired_pose").FixValue(c, pose)
        ctrl.GetInputPort("desired_twist").FixValue(c, np.zeros(6))
        contexts.append(c)

    def reference(x, pose):
        c = fresh.CreateDefaultContext()
        fresh.GetInputPort("estimated_state").FixValue(c, x)
        fresh.GetInputPort("desired_pose").FixValue(c, pose)
        fresh.GetInputPort("desired_twist").FixValue(c, np.zeros(6))
        return fresh.GetOutputPort("joint_torques").Eval(c).copy()

    expected = [reference(x, p) for x, p in setups]
    for _ in range(3):
        for c, e in zip(contexts, expected):
            assert np.allclose(ctrl.GetOutputPort("joint_torques").Eval(c), e, atol=1e-12)
    # a changed input invalidates the cache: a new desired pose gives new torques
    x, _ = setups[0]
    new_pose = np.array([0.01, 0.0, 0.0, 0.0, 0.0, 0.0])
    ctrl.GetInputPort("desired_pose").FixValue(contexts[0], new_pose)
    assert np.allclose(ctrl.GetOutputPort("joint_torques").Eval(contexts[0]), reference(x, new_pose),
                       atol=1e-12)
