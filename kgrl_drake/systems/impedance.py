"""Cartesian impedance control of a torque-controlled arm (paper §IV-B, the controller that
tracks the KMP pose command p = [x y z a_z a_y a_x] in the target frame).

Control law (all spatial vectors ordered [rotation; translation], Drake's convention)::

    e   = [log(R_d R^T); p_d - p]                       pose error in T (rotation log, not Euler)
    F_T = K e + D (V_d - V)                             task-space wrench in T
    tau = J_W^T R_WT F_T - g(q) + N^T tau_0             N^T: dynamically consistent null space
    tau_0 = K_n (q_nominal - q) - D_n qdot             posture term
    tau <- clip(tau, -tau_max, tau_max)

where ``g(q) = plant.CalcGravityGeneralizedForces`` is the generalized force that gravity
*applies* (hence the minus), ``J_W`` the spatial-velocity Jacobian of the controlled frame C
(rows [ω; v], about C's origin, in world), and ``N^T = I - J^T Λ J M^{-1}`` with
``Λ = (J M^{-1} J^T)^{-1}`` (Khatib's dynamically consistent projector).

Symbol map (paper → code): p (Eq. of the BNC experiment, the 6D pose in the target frame)
→ ``desired_pose``; the compliance centre → ``controlled_frame``; K, D → ``stiffness``,
``damping`` (diagonal, expressed in the target frame T).

Damping computed here is explicit (it uses the sampled state). At 1 ms with the iiwa's
wrist inertias (~1e-3 kg·m²) a rotational D of ~10 N·m·s/rad is unstable; keep D small and
rely on the joint damping in the SDF, which SAP integrates implicitly
(``docs/drake-facts.md``). Measured on ``models/iiwa14`` + 0.3 kg tool at
q_nominal, 1 ms: the task inertia about the tool axis is only 0.001 kg·m² (explicit
stability needs D·dt/I < 2, helped by the implicit joint damping); D_r = 3 is stable,
D_r = 8 oscillates. Translational inertias are 5-11 kg, so D_t up to ~2000 N·s/m is safe;
near-critical damping is D_t ≈ 2√(K_t·7 kg) (≈ 170 at K_t = 1000).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg.lapack import dposv
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.tree import JacobianWrtVariable, JointActuatorIndex
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

__all__ = [
    "CartesianImpedanceController",
    "pose6_to_rigid_transform",
    "rigid_transform_to_pose6",
    "rotation_log",
]


def pose6_to_rigid_transform(p6) -> RigidTransform:
    """[x y z a_z a_y a_x] (ZYX Euler angles, R = Rz(a_z) Ry(a_y) Rx(a_x)) → RigidTransform."""
    p6 = np.asarray(p6, dtype=float).reshape(-1)
    if p6.shape != (6,):
        raise ValueError(f"pose6 must have 6 numbers [x y z a_z a_y a_x], got shape {p6.shape}")
    if not np.all(np.isfinite(p6)):
        raise ValueError(f"pose6 must be finite, got {p6}")
    # RollPitchYaw(r, p, y) is R = Rz(y) Ry(p) Rx(r).
    return RigidTransform(RollPitchYaw(p6[5], p6[4], p6[3]), p6[:3])


def rigid_transform_to_pose6(X: RigidTransform) -> np.ndarray:
    """RigidTransform → [x y z a_z a_y a_x] (ZYX Euler angles; a_y in [-π/2, π/2])."""
    rpy = RollPitchYaw(X.rotation())
    return np.concatenate([X.translation(), [rpy.yaw_angle(), rpy.pitch_angle(), rpy.roll_angle()]])


def rotation_log(R: RotationMatrix) -> np.ndarray:
    """The rotation vector θ·k (so(3) logarithm) of R, with θ in [0, π]."""
    aa = R.ToAngleAxis()
    return aa.angle() * aa.axis()


def _as_gain6(value, name: str, allow_zero: bool = True) -> np.ndarray:
    """A scalar, or a 6-vector ordered (rot_x, rot_y, rot_z, trans_x, trans_y, trans_z)."""
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.size == 2:  # (rotational, translational)
        arr = np.repeat(arr, 3)
    if arr.size != 6:
        raise ValueError(
            f"{name} must be a 6-vector (rot_x, rot_y, rot_z, trans_x, trans_y, trans_z) "
            f"or a pair (rotational, translational); got {arr.size} numbers"
        )
    if not np.all(np.isfinite(arr)) or np.any(arr < 0) or (not allow_zero and np.any(arr == 0)):
        raise ValueError(f"{name} must be finite and {'>= 0' if allow_zero else '> 0'}, got {arr}")
    return arr


class CartesianImpedanceController(LeafSystem):
    """Cartesian impedance controller with gravity compensation, a null-space posture term
    and torque clamping (see the module docstring for the law).

    Args:
        plant: a finalized MultibodyPlant used as the controller's model (the simulation
            plant itself, or a control plant with the arm and its welded tool). The
            controller evaluates kinematics, M(q) and g(q) in its own scratch context.
        controlled_frame: the frame C whose pose is controlled (e.g. the tool's compliance
            centre).
        model_instance: the arm's model instance; the state input and the torque output
            refer to this instance only (its q, v and actuators). Default: the whole plant
            (then every DoF must be actuated).
        X_WT: the pose of the target frame T in world; desired poses, twists and the
            gains are expressed in T.
        stiffness: K, 6-vector (Kr_x, Kr_y, Kr_z [N·m/rad], Kt_x, Kt_y, Kt_z [N/m]) in T, or
            a pair (Kr, Kt).
        damping: D, same layout [N·m·s/rad, N·s/m].
        nullspace_stiffness, nullspace_damping: K_n [N·m/rad], D_n [N·m·s/rad] of the
            posture term (scalar or per-joint).
        q_nominal: the posture the null-space term pulls towards (default: the plant's
            default positions of the instance).
        torque_limits: |tau_i| bound per joint (default: the actuators' effort limits).
        wrench_limit: |(K e)_j| bound per component of the spring wrench in T, same layout
            as the stiffness [N·m, N] (default: none). A saturated impedance: pressed against
            an obstacle, the tool pushes with at most this force however far the desired
            pose lies behind it, which also bounds the friction that drags it sideways.

    Ports:
        estimated_state (input, nq + nv): [q; v] of the instance.
        desired_pose (input, 6): [x y z a_z a_y a_x] of C in T, ZYX Euler angles.
        desired_pose_transform (input, abstract RigidTransform, optional): X_TC desired;
            used instead of ``desired_pose`` when connected.
        desired_twist (input, 6, optional): [ω; v] of C in T, expressed in T (zero if
            unconnected).
        joint_torques (output, nu): the clamped actuation of the instance, in actuator
            order (equal to joint order for ``models/iiwa14``).
        pose_error (output, 6): [log(R_d R^T); p_d − p] expressed in T (for logging).
    """

    def __init__(
        self,
        plant,
        controlled_frame,
        *,
        model_instance=None,
        X_WT: RigidTransform = RigidTransform(),
        stiffness=(50.0, 50.0, 50.0, 1000.0, 1000.0, 1000.0),
        damping=(2.0, 2.0, 2.0, 120.0, 120.0, 120.0),
        nullspace_stiffness=10.0,
        nullspace_damping=1.0,
        q_nominal=None,
        torque_limits=None,
        wrench_limit=None,
    ):
        super().__init__()
        if not plant.is_finalized():
            raise ValueError("plant must be finalized before building the controller")
        self._plant = plant
        self._frame = controlled_frame
        self._instance = model_instance
        self._X_WT = RigidTransform(X_WT)
        self._R_WT = self._X_WT.rotation().matrix()
        self._K = _as_gain6(stiffness, "stiffness")
        self._D = _as_gain6(damping, "damping")
        self._F_max = None if wrench_limit is None else _as_gain6(wrench_limit, "wrench_limit",
                                                                  allow_zero=False)

        if model_instance is None:
            nq, nv = plant.num_positions(), plant.num_velocities()
            self._v_sel = np.arange(nv)
        else:
            nq, nv = plant.num_positions(model_instance), plant.num_velocities(model_instance)
            self._v_sel = plant.GetVelocitiesFromArray(model_instance, np.arange(plant.num_velocities()))
            self._v_sel = np.asarray(self._v_sel, dtype=int)
        if nq != nv:
            raise ValueError(f"model_instance must have nq == nv (revolute/prismatic joints); got nq={nq}, nv={nv}")
        self._nq, self._nv = nq, nv

        # Map joint-space torques (the instance's velocities) to actuator order: u = S tau.
        B = plant.MakeActuationMatrix()  # (nv_plant, nu_plant), entries 0/1 (gear folded in effort)
        if model_instance is None:
            act = np.arange(plant.num_actuators())
        else:
            act = np.array([int(i) for i in plant.GetJointActuatorIndices(model_instance)], dtype=int)
        S = B[np.ix_(self._v_sel, act)].T  # (nu, nv)
        if S.shape[0] != nv or not np.allclose(np.abs(S).sum(axis=1), 1.0) or not np.allclose(np.abs(S).sum(axis=0), 1.0):
            raise ValueError(
                f"model_instance: every one of its {nv} DoFs must have exactly one actuator "
                f"(found {S.shape[0]} actuators)"
            )
        self._S = S

        if torque_limits is None:
            efforts = np.array([plant.get_joint_actuator(JointActuatorIndex(int(i))).effort_limit()
                                for i in act], dtype=float)
            self._tau_max = np.abs(S.T) @ efforts  # actuator order -> joint order
        else:
            self._tau_max = np.asarray(torque_limits, dtype=float).reshape(-1)
            if self._tau_max.size == 1:
                self._tau_max = np.full(nv, float(self._tau_max[0]))
        if self._tau_max.shape != (nv,) or np.any(~(self._tau_max > 0)):
            raise ValueError(f"torque_limits must be {nv} positive numbers (or inf), got {self._tau_max}")

        self._Kn = np.broadcast_to(np.asarray(nullspace_stiffness, dtype=float), (nv,)).copy()
        self._Dn = np.broadcast_to(np.asarray(nullspace_damping, dtype=float), (nv,)).copy()
        if np.any(self._Kn < 0) or np.any(self._Dn < 0):
            raise ValueError("nullspace_stiffness and nullspace_damping must be >= 0")

        default_ctx = plant.CreateDefaultContext()
        if q_nominal is None:
            q_all = plant.GetPositions(default_ctx)
            q_nominal = q_all if model_instance is None else plant.GetPositions(default_ctx, model_instance)
        self._q_nominal = np.asarray(q_nominal, dtype=float).reshape(-1)
        if self._q_nominal.shape != (nq,):
            raise ValueError(f"q_nominal must have {nq} entries, got {self._q_nominal.shape}")

        # Precomputed constants of the hot path.
        self._X_TW = self._X_WT.inverse()
        self._R6_TW = np.kron(np.eye(2), self._R_WT.T)
        self._zero3, self._zero6, self._eps6 = np.zeros(3), np.zeros(6), 1e-8 * np.eye(6)
        full = model_instance is None or np.array_equal(self._v_sel, np.arange(plant.num_velocities()))
        self._v_sel_all = True if full else None
        self._vv = np.ix_(self._v_sel, self._v_sel)
        self._R_TW_T = np.ascontiguousarray(self._R_WT.T)      # R_TW
        self._p_TW = self._X_TW.translation().copy()
        self._world_frame = plant.world_frame()
        self._neg_tau_max = -self._tau_max
        self._S_is_identity = bool(np.array_equal(self._S, np.eye(nv)))
        self._Kn_qn = self._Kn * self._q_nominal
        self._G0 = np.hstack([-np.diag(self._Kn), -np.diag(self._Dn)])  # tau0 = Kn qn + G0 [q; v]

        self._state_port = self.DeclareVectorInputPort("estimated_state", nq + nv)
        self._pose_port = self.DeclareVectorInputPort("desired_pose", 6)
        self._pose_X_port = self.DeclareAbstractInputPort(
            "desired_pose_transform", AbstractValue.Make(RigidTransform()))
        self._twist_port = self.DeclareVectorInputPort("desired_twist", 6)
        # Cache entries in the Context, not Python attributes: the plant's kinematics at the
        # measured state (a plant Context per controller Context), and the desired pose as
        # (R_TCd | p_TCd), recomputed only when its input changes (often constant for many
        # plant steps). A Simulator reset or a second Context can never see stale values.
        self._kinematics = self.DeclareCacheEntry(
            "plant context at the estimated state",
            ValueProducer(allocate=lambda: AbstractValue.Make(plant.CreateDefaultContext()),
                          calc=self._calc_kinematics),
            {self.input_port_ticket(self._state_port.get_index())})
        self._desired = self.DeclareCacheEntry(
            "desired pose (R_TCd | p_TCd) in T",
            ValueProducer(allocate=lambda: AbstractValue.Make(np.zeros((3, 4))),
                          calc=self._calc_desired),
            {self.input_port_ticket(self._pose_port.get_index()),
             self.input_port_ticket(self._pose_X_port.get_index())})
        self.DeclareVectorOutputPort("joint_torques", nv, self._calc_torques)
        self.DeclareVectorOutputPort("pose_error", 6, self._calc_pose_error)

    # -- accessors ------------------------------------------------------------------------
    def get_estimated_state_input_port(self):
        return self._state_port

    def get_desired_pose_input_port(self):
        return self._pose_port

    def get_desired_pose_transform_input_port(self):
        return self._pose_X_port

    def get_desired_twist_input_port(self):
        return self._twist_port

    def get_joint_torques_output_port(self):
        return self.GetOutputPort("joint_torques")

    @property
    def X_WT(self) -> RigidTransform:
        return RigidTransform(self._X_WT)

    @property
    def torque_limits(self) -> np.ndarray:
        return self._tau_max.copy()

    # -- internals ------------------------------------------------------------------------
    # The hot path runs once per plant step (500 Hz in the BNC world), so it works on plain
    # 3x3 / 6x7 numpy arrays: Drake's RigidTransform / RotationMatrix operators and
    # ToAngleAxis cost a pybind round trip (and an allocation) each.
    def _calc_kinematics(self, context, value) -> None:
        x = self._state_port.Eval(context)
        ctx = value.get_mutable_value()
        if self._instance is None:
            self._plant.SetPositionsAndVelocities(ctx, x)
        else:
            self._plant.SetPositionsAndVelocities(ctx, self._instance, x)

    def _calc_desired(self, context, value) -> None:
        """(R_TCd 3x3 | p_TCd 3) of the desired pose."""
        out = value.get_mutable_value()
        if self._pose_X_port.HasValue(context):
            out[:] = self._pose_X_port.Eval(context).GetAsMatrix34()
        elif self._pose_port.HasValue(context):
            R, p = _pose6_to_R_p(self._pose_port.Eval(context))
            out[:, :3], out[:, 3] = R, p
        else:
            raise RuntimeError(
                "CartesianImpedanceController: connect the 'desired_pose' or the "
                "'desired_pose_transform' input port (or FixValue one of them)")

    def _pose_error_T(self, context):
        """Returns (e in T, the plant context at the measured state, x)."""
        x = self._state_port.Eval(context)
        ctx = self._kinematics.Eval(context)
        # [R_TC | R_TW p_WC] in one product with X_WC's 3x4 matrix; p_TC = R_TW p_WC + p_TW.
        X_TC = self._R_TW_T.dot(self._frame.CalcPoseInWorld(ctx).GetAsMatrix34())
        X_TCd = self._desired.Eval(context)
        R_TCd, p_TCd = X_TCd[:, :3], X_TCd[:, 3]
        # Rotation log of R_d R^T, expressed in T (R_TW log(R_WCd R_WC^T) = log(R_TCd R_TC^T)).
        e_T = np.empty(6)  # a local: the calc keeps nothing between calls (Drake: state in the Context)
        e_T[:3] = _rotation_log_matrix(R_TCd.dot(X_TC[:, :3].T))
        e_T[3:] = p_TCd - self._p_TW - X_TC[:, 3]
        return e_T, ctx, x

    def _calc_pose_error(self, context, output: BasicVector):
        output.SetFromVector(self._pose_error_T(context)[0])

    def _calc_torques(self, context, output: BasicVector):
        plant = self._plant
        e_T, ctx, x = self._pose_error_T(context)
        J_W = plant.CalcJacobianSpatialVelocity(
            ctx, JacobianWrtVariable.kV, self._frame, self._zero3,
            self._world_frame, self._world_frame)
        g = plant.CalcGravityGeneralizedForces(ctx)
        M = plant.CalcMassMatrix(ctx)
        if self._v_sel_all is None:
            J_W = J_W[:, self._v_sel]
            g = g[self._v_sel]
            M = M[self._vv]
        J = self._R6_TW.dot(J_W)                              # Jacobian with rows expressed in T
        # Task wrench in T, [torque; force]: F_T = K e + D (V_d - J v).
        F_spring = self._K * e_T
        if self._F_max is not None:
            np.clip(F_spring, -self._F_max, self._F_max, out=F_spring)
        F_T = F_spring - self._D * J.dot(x[self._nq:])
        if self._twist_port.HasValue(context):
            F_T += self._D * self._twist_port.Eval(context)

        # Dynamically consistent null-space projection of the posture torque:
        # tau_ns = (I - J^T Λ J M^-1) tau0,  Λ = (J M^-1 J^T)^-1 (invariant to the row frame).
        # M and J M^-1 J^T (+ε I near singularities) are SPD: LAPACK dposv (Cholesky) solves,
        # one for both right-hand sides [J^T, tau0] (M^-1 tau0 gives J M^-1 tau0 = b).
        tau0 = self._Kn_qn + self._G0.dot(x)                  # K_n (q_nominal - q) - D_n v
        rhs = np.empty((J.shape[1], 7), order="F")
        rhs[:, :6] = J.T
        rhs[:, 6] = tau0
        _, Minv_rhs, info_m = dposv(M, rhs)                 # M^-1 [J^T, tau0]   (nv, 7)
        A = J.dot(Minv_rhs)                                   # [J M^-1 J^T, J M^-1 tau0]
        lam = A[:, :6] + self._eps6
        _, lam_y, info_l = dposv(lam, A[:, 6])              # Λ J M^-1 tau0
        if info_m != 0 or info_l != 0:
            raise RuntimeError(f"CartesianImpedanceController: mass matrix or task inertia not "
                               f"positive definite at q = {x[:self._nq]} (dposv info {info_m}, {info_l})")
        # tau = J^T F_T - g + tau_ns = J^T (F_T - Λ J M^-1 tau0) + tau0 - g, clamped.
        tau = J.T.dot(F_T - lam_y)
        tau += tau0
        tau -= g
        np.minimum(tau, self._tau_max, out=tau)
        np.maximum(tau, self._neg_tau_max, out=tau)
        output.SetFromVector(tau if self._S_is_identity else self._S @ tau)


def pose_rate_to_twist(p, p_dot) -> np.ndarray:
    """dp/dt of p = [x y z a_z a_y a_x] → the twist [ω; v] in T.

    With R = Rz(a_z) Ry(a_y) Rx(a_x):  ω = ȧ_z e_z + ȧ_y Rz e_y + ȧ_x Rz Ry e_x.
    """
    az, ay = float(p[3]), float(p[4])
    cz, sz, cy, sy = math.cos(az), math.sin(az), math.cos(ay), math.sin(ay)
    dz, dy, dx = float(p_dot[3]), float(p_dot[4]), float(p_dot[5])
    # E = [[0, -sz, cz cy], [0, cz, sz cy], [1, 0, -sy]] applied to (ȧ_z, ȧ_y, ȧ_x).
    return np.array([-sz * dy + cz * cy * dx, cz * dy + sz * cy * dx, dz - sy * dx,
                     p_dot[0], p_dot[1], p_dot[2]], dtype=float)


class PoseRateToTwist(LeafSystem):
    """Inputs ``desired_pose`` (6), ``desired_pose_rate`` (6); output ``desired_twist``
    (6) = [ω; v] in T (the convention of CartesianImpedanceController)."""

    def __init__(self):
        super().__init__()
        self._p = self.DeclareVectorInputPort("desired_pose", 6)
        self._pd = self.DeclareVectorInputPort("desired_pose_rate", 6)
        self.DeclareVectorOutputPort("desired_twist", 6, self._calc)

    def _calc(self, context, output: BasicVector) -> None:
        output.SetFromVector(pose_rate_to_twist(self._p.Eval(context), self._pd.Eval(context)))


def _pose6_to_R_p(p6: np.ndarray):
    """``pose6_to_rigid_transform`` as (R 3x3, p 3) numpy arrays: R = Rz(a_z) Ry(a_y) Rx(a_x)."""
    total = float(p6[0] + p6[1] + p6[2] + p6[3] + p6[4] + p6[5])
    if total - total != 0.0:  # NaN or ±inf somewhere
        return pose6_to_rigid_transform(p6)  # raises the field-naming ValueError
    cz, sz = math.cos(p6[3]), math.sin(p6[3])
    cy, sy = math.cos(p6[4]), math.sin(p6[4])
    cx, sx = math.cos(p6[5]), math.sin(p6[5])
    R = np.array([[cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx],
                  [sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx],
                  [-sy, cy * sx, cy * cx]])
    return R, np.array(p6[:3], dtype=float)


def _rotation_log_matrix(R: np.ndarray) -> np.ndarray:
    """The rotation vector θ·k of a 3x3 rotation matrix (θ in [0, π]); ``rotation_log`` on
    plain numpy. Near θ = π the skew part vanishes and the axis is ill-conditioned there:
    fall back to Drake's AngleAxis (its symmetric-part formula)."""
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])  # 2 sin θ k
    s2 = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])                  # 2 sin θ
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)                            # cos θ
    if c < 0.0 and s2 < 1e-4:
        return rotation_log(RotationMatrix(R))
    theta = math.atan2(0.5 * s2, c)
    if s2 < 1e-12:
        return 0.5 * w                      # θ → 0: θ / (2 sin θ) → 1/2
    return (theta / s2) * w
