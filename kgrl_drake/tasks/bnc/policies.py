"""Desired-pose sources for the BNC task and the 6D pose convention.

Pose p = [x y z a_z a_y a_x] of the plug's compliance frame P in a target frame T
(paper §IV-B), with R_TP = Rz(a_z) Ry(a_y) Rx(a_x) (intrinsic ZYX Euler angles). This is
Drake's RollPitchYaw(roll=a_x, pitch=a_y, yaw=a_z).

Policies here are open-loop, time-indexed sources (``scripted``, ``replay``, ``hold``).
A learner drives the builder's exported ``desired_pose`` input instead.
"""
from __future__ import annotations


import numpy as np
from pydrake.math import RigidTransform
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import Demultiplexer, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from kgrl_drake.systems.impedance import pose6_to_rigid_transform, rigid_transform_to_pose6

POSE_NAMES = ("x", "y", "z", "a_z", "a_y", "a_x")


def change_frame(poses: np.ndarray, X_AB: RigidTransform) -> np.ndarray:
    """Re-express poses of P in frame B as poses in frame A: X_AP = X_AB X_BP.
    Keeps a_z continuous (no ±π jumps) along the trajectory."""
    out = np.array([rigid_transform_to_pose6(X_AB @ pose6_to_rigid_transform(p)) for p in np.atleast_2d(poses)])
    out[:, 3:] = np.unwrap(out[:, 3:], axis=0)
    return out


class PoseTrajectorySource(Diagram):
    """Plays a pose trajectory p(t) (first-order hold between samples, held after the end).

    Output ports:
      - ``desired_pose`` (6): p(t) = [x y z a_z a_y a_x] in the target frame.
      - ``desired_pose_rate`` (6): dp/dt (the same coordinates per second), zero from
        the end on. (The builder turns it into a twist [ω; v] for the arm's controller.)

    Built from Drake's C++ ``TrajectorySource`` (value and first derivative) and a
    ``Demultiplexer``, so the two outputs cost no Python call per plant step. The hold is a
    constant segment appended at the end (``_HOLD`` seconds long; the trajectory clamps
    beyond it), which also makes the rate exactly zero from the last sample's time on.
    """

    _HOLD = 1e6  # [s] length of the appended constant segment

    def __init__(self, times, poses):
        super().__init__()
        times = np.asarray(times, dtype=float)
        poses = np.asarray(poses, dtype=float)
        if times.ndim != 1 or times.size < 2 or np.any(np.diff(times) <= 0):
            raise ValueError("times: expected a strictly increasing 1-D array of >= 2 samples")
        if poses.shape != (times.size, 6) or not np.all(np.isfinite(poses)):
            raise ValueError(f"poses: expected finite shape ({times.size}, 6), got {poses.shape}")
        self.times, self.poses = times, poses
        held_times = np.append(times, times[-1] + self._HOLD)
        held_poses = np.vstack([poses, poses[-1]])
        self._traj = PiecewisePolynomial.FirstOrderHold(held_times, held_poses.T)
        builder = DiagramBuilder()
        source = builder.AddNamedSystem("trajectory", TrajectorySource(
            self._traj, output_derivative_order=1, zero_derivatives_beyond_limits=False))
        demux = builder.AddNamedSystem("split", Demultiplexer([6, 6]))
        builder.Connect(source.get_output_port(0), demux.get_input_port(0))
        builder.ExportOutput(demux.get_output_port(0), "desired_pose")
        builder.ExportOutput(demux.get_output_port(1), "desired_pose_rate")
        builder.BuildInto(self)

    @property
    def end_time(self) -> float:
        return float(self.times[-1])


def hold_policy(pose, duration: float = 1.0) -> PoseTrajectorySource:
    """Hold one pose (the ``hold`` baseline: it never inserts, so it must never lock)."""
    pose = np.asarray(pose, dtype=float)
    return PoseTrajectorySource([0.0, max(duration, 1e-3)], np.stack([pose, pose]))
