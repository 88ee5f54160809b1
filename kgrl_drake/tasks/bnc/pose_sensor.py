"""``PlugPoseSensor``: the plug's measured pose p = [x y z a_z a_y a_x] in a fixed frame."""
from __future__ import annotations

from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import BasicVector, LeafSystem

from kgrl_drake.systems.impedance import rigid_transform_to_pose6


class PlugPoseSensor(LeafSystem):
    """Output ``plug_pose`` (6): [x y z a_z a_y a_x] of P in a fixed frame T (Eq. in
    §IV-B: the pose in the target frame), from the plant's ``body_poses`` input."""

    def __init__(self, plant: MultibodyPlant, plug_frame, X_WT: RigidTransform):
        super().__init__()
        self._body = int(plug_frame.body().index())
        self._X_BP = plug_frame.GetFixedPoseInBodyFrame()
        self._X_TW = X_WT.inverse()
        self._poses = self.DeclareAbstractInputPort(
            "body_poses", plant.get_body_poses_output_port().Allocate())
        self.DeclareVectorOutputPort("plug_pose", 6, self._calc)

    def _calc(self, context, output: BasicVector) -> None:
        X_WP = self._poses.Eval(context)[self._body] @ self._X_BP
        output.SetFromVector(rigid_transform_to_pose6(self._X_TW @ X_WP))
