"""Bayonet lock / success detection for the BNC task.

The connector counts as *locked* when, all at once,

* the plug is seated: its compliance frame P is within ``depth_tol`` of the locked pose
  along the jack axis (the lugs are at the level of the circumferential slot's end),
* it is centred (lateral offset ≤ ``lateral_tol``) and upright (tilt ≤ ``tilt_tol``), and
* it has turned through the lock angle: its twist about the jack axis is within
  ``angle_tol`` of the locked pose, modulo the lugs' symmetry (two lugs: π).

An axial push without the quarter turn leaves the twist 90° away from the lock and does
not fire. Once locked the flag latches (discrete state in the Context, reset with the
Context), and the time of locking is kept.

Frames: J is the jack frame, T = X_JT the target (locked) frame of P; the paper's target
frame "given by the end-effector pose when the connector is locked" (§IV-B).
"""
from __future__ import annotations

import math

import numpy as np
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, LeafSystem

STATUS_NAMES = ("depth_error", "lateral_offset", "tilt", "angle_to_lock")


def lock_status(X_TP: RigidTransform, symmetry: float = math.pi) -> np.ndarray:
    """[depth_error, lateral_offset, tilt, angle_to_lock] of P relative to T.

    depth_error: −z of P in T (T's z points into the jack: > 0 means not yet seated);
    tilt: angle between the z axes; angle_to_lock: twist about z, wrapped to
    (−symmetry/2, symmetry/2].
    """
    p = X_TP.translation()
    R = X_TP.rotation().matrix()
    tilt = math.acos(max(-1.0, min(1.0, R[2, 2])))
    # Twist about T's z: the swing-twist decomposition's twist angle.
    twist = math.atan2(R[1, 0] - R[0, 1], R[0, 0] + R[1, 1])
    half = symmetry / 2.0
    twist = (twist + half) % symmetry - half
    return np.array([-p[2], math.hypot(p[0], p[1]), tilt, twist])


class LockMonitor(LeafSystem):
    """Latched lock detector.

    Input ports:
      - ``body_poses``: the plant's body poses (``plant.get_body_poses_output_port()``).
    Output ports:
      - ``locked`` (1): 1.0 once the lock condition has held at an update, else 0.0.
      - ``lock_time`` (1): simulated time of locking (NaN before).
      - ``lock_status`` (4): [depth_error, lateral_offset, tilt, angle_to_lock] now.
    State: discrete [locked, lock_time], updated every ``period`` seconds.
    """

    def __init__(self, plant, plug_frame, jack_frame, X_JT: RigidTransform, *,
                 depth_tol: float = 0.0005, lateral_tol: float = 0.001,
                 tilt_tol: float = math.radians(5.0), angle_tol: float = math.radians(8.0),
                 symmetry: float = math.pi, period: float = 0.001):
        super().__init__()
        for name, v in (("depth_tol", depth_tol), ("lateral_tol", lateral_tol),
                        ("tilt_tol", tilt_tol), ("angle_tol", angle_tol),
                        ("symmetry", symmetry), ("period", period)):
            if not (v > 0 and math.isfinite(v)):
                raise ValueError(f"LockMonitor: {name} must be a positive number, got {v!r}")
        self._plug_body = plug_frame.body().index()
        self._X_BP = plug_frame.GetFixedPoseInBodyFrame()
        self._jack_body = jack_frame.body().index()
        self._X_BJ_T = jack_frame.GetFixedPoseInBodyFrame() @ X_JT
        self._tol = np.array([depth_tol, lateral_tol, tilt_tol, angle_tol])
        self._symmetry = symmetry
        self._body_poses = self.DeclareAbstractInputPort(
            "body_poses", plant.get_body_poses_output_port().Allocate())
        self._state = self.DeclareDiscreteState(np.array([0.0, np.nan]))
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareVectorOutputPort("locked", 1, self._calc_locked,
                                     prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("lock_time", 1, self._calc_lock_time,
                                     prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("lock_status", 4, self._calc_status)

    # -- helpers ---------------------------------------------------------------------------
    def _status(self, context) -> np.ndarray:
        poses = self._body_poses.Eval(context)
        X_WP = poses[int(self._plug_body)] @ self._X_BP
        X_WT = poses[int(self._jack_body)] @ self._X_BJ_T
        return lock_status(X_WT.inverse() @ X_WP, self._symmetry)

    def condition_holds(self, status: np.ndarray) -> bool:
        """The instantaneous lock condition (without latching)."""
        depth, lateral, tilt, angle = status
        return bool(abs(depth) <= self._tol[0] and lateral <= self._tol[1]
                    and tilt <= self._tol[2] and abs(angle) <= self._tol[3])

    # -- events / outputs ------------------------------------------------------------------
    def _update(self, context, discrete_state) -> None:
        x = context.get_discrete_state(self._state).get_value()
        if x[0] >= 0.5:
            return  # latched
        if self.condition_holds(self._status(context)):
            discrete_state.get_mutable_vector(self._state).set_value(
                np.array([1.0, context.get_time()]))

    def _calc_locked(self, context, output: BasicVector) -> None:
        output.SetAtIndex(0, context.get_discrete_state(self._state).GetAtIndex(0))

    def _calc_lock_time(self, context, output: BasicVector) -> None:
        output.SetAtIndex(0, context.get_discrete_state(self._state).GetAtIndex(1))

    def _calc_status(self, context, output: BasicVector) -> None:
        output.SetFromVector(self._status(context))
