"""Drake LeafSystems of kgrl_drake.

- :class:`LcNsKmpSystem`: the receding-horizon LC-NS-KMP policy (Algorithm 1, Eq. 17) as a
  periodic discrete system: input ``xi``, outputs ``command`` and ``status``.
- :class:`CartesianImpedanceController`: τ = Jᵀ(K e − D v) − g(q) + null-space posture.
- :class:`WrenchSensor`: the tool wrench at a weld (the compliance centre), filtered.
- :class:`CollisionMonitor`: forbidden contacts or tool force above a threshold, latched.
- :class:`PoseRateToTwist`: a pose-rate ([x y z a_z a_y a_x] per second) to a twist [ω; v].
"""
from kgrl_drake.systems.collision import CollisionMonitor
from kgrl_drake.systems.impedance import (CartesianImpedanceController, PoseRateToTwist,
                                          pose6_to_rigid_transform, pose_rate_to_twist,
                                          rigid_transform_to_pose6, rotation_log)
from kgrl_drake.systems.lcnskmp_system import LcNsKmpSystem
from kgrl_drake.systems.wrench import WrenchSensor

__all__ = ["LcNsKmpSystem", "CartesianImpedanceController", "WrenchSensor", "CollisionMonitor",
           "PoseRateToTwist", "pose_rate_to_twist", "pose6_to_rigid_transform", "rigid_transform_to_pose6",
           "rotation_log"]
