"""Shared test fixture: the iiwa14 SDF with a small cylindrical tool welded to its flange,
SAP at 1 ms, and (optionally) a box "board" in front of it.

Used by test_impedance.py, test_wrench.py and test_collision.py. Not a product API: the BNC
world in ``kgrl_drake.tasks.bnc`` builds its own diagram from the scenario YAML.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.geometry import (AddCompliantHydroelasticProperties, AddContactMaterial, Box, Cylinder,
                              ProximityProperties)
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlant, CoulombFriction, MultibodyPlantConfig
from pydrake.multibody.tree import FixedOffsetFrame, SpatialInertia
from pydrake.systems.framework import DiagramBuilder

from kgrl_drake import resources

IIWA_URL = "package://kgrl_drake_models/iiwa14/iiwa14.sdf"

# Tool points straight down near (0.55, 0, 0.34) (docs/drake-facts.md).
Q_NOMINAL = np.array([0.0, 0.5, 0.0, -1.6, 0.0, 1.04, 0.0])

TOOL_MASS = 0.3          # kg
TOOL_LENGTH = 0.06       # m, along the flange z axis
TOOL_RADIUS = 0.0075     # m (about a BNC plug's 14.5 mm OD)
TOOL_COM = np.array([0.0, 0.0, 0.03])   # in the tool frame (= flange frame)
TCP_OFFSET = np.array([0.0, 0.0, 0.06])  # the controlled frame (tool tip), in the tool frame


@dataclass
class Arm:
    builder: DiagramBuilder
    plant: object
    scene_graph: object
    arm: object            # ModelInstanceIndex of iiwa14
    tool: object           # RigidBody of the tool
    tool_weld: object      # the WeldJoint flange -> tool
    tcp: object            # Frame at the tool tip (the controlled frame)
    board: object | None   # RigidBody of the board, if any


def _proximity(hydroelastic: bool, resolution_hint: float) -> ProximityProperties:
    props = ProximityProperties()
    AddContactMaterial(friction=CoulombFriction(0.5, 0.4), properties=props)
    if hydroelastic:
        AddCompliantHydroelasticProperties(resolution_hint, 5e7, props)
        props.AddProperty("hydroelastic", "margin", 1e-4)
    return props


def build_arm(*, time_step: float = 1e-3, tool_mass: float = TOOL_MASS,
              board_pose: RigidTransform | None = None,
              board_size=(0.3, 0.3, 0.02), contact_model: str = "point") -> Arm:
    """Builder with plant + scene graph (not yet built into a diagram), plant finalized.

    With a hydroelastic ``contact_model`` the tool and the board get compliant
    hydroelastic properties (the arm links fall back to point contact)."""
    builder = DiagramBuilder()
    config = MultibodyPlantConfig(time_step=time_step, discrete_contact_approximation="sap",
                                  contact_model=contact_model)
    hydro = contact_model != "point"
    plant, scene_graph = AddMultibodyPlant(config, builder)
    parser = Parser(plant)
    parser.package_map().AddPackageXml(str(resources.models_package_xml()))
    (arm,) = parser.AddModels(url=IIWA_URL)
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("iiwa_link_0", arm))

    tool_instance = plant.AddModelInstance("tool")
    # About the centre of mass, then shifted to the tool frame origin (the flange).
    M_TcmTcm = SpatialInertia.SolidCylinderWithMass(tool_mass, TOOL_RADIUS, TOOL_LENGTH, [0, 0, 1])
    M_TToolcm = M_TcmTcm.Shift(-TOOL_COM)
    tool = plant.AddRigidBody("tool", tool_instance, M_TToolcm)
    X_TG = RigidTransform(TOOL_COM)
    shape = Cylinder(TOOL_RADIUS, TOOL_LENGTH)
    plant.RegisterCollisionGeometry(tool, X_TG, shape, "tool_collision", _proximity(hydro, 0.004))
    plant.RegisterVisualGeometry(tool, X_TG, shape, "tool_visual", [0.2, 0.2, 0.8, 1.0])
    weld = plant.WeldFrames(plant.GetFrameByName("iiwa_flange", arm), tool.body_frame())
    tcp = plant.AddFrame(FixedOffsetFrame("tool_tcp", tool.body_frame(), RigidTransform(TCP_OFFSET)))

    board = None
    if board_pose is not None:
        board_instance = plant.AddModelInstance("board")
        board = plant.AddRigidBody("board", board_instance,
                                   SpatialInertia.SolidBoxWithMass(2.0, *board_size))
        box = Box(*board_size)
        plant.RegisterCollisionGeometry(board, RigidTransform(), box, "board_collision",
                                        _proximity(hydro, 0.02))
        plant.RegisterVisualGeometry(board, RigidTransform(), box, "board_visual", [0.6, 0.5, 0.3, 1.0])
        plant.WeldFrames(plant.world_frame(), board.body_frame(), board_pose)

    plant.Finalize()
    plant.SetDefaultPositions(arm, Q_NOMINAL)
    return Arm(builder, plant, scene_graph, arm, tool, weld, tcp, board)


@dataclass
class ControlledArm:
    arm: Arm
    diagram: object
    simulator: object
    controller: object
    X_WT: RigidTransform   # the target frame: the tool-tip pose at Q_NOMINAL

    @property
    def context(self):
        return self.simulator.get_mutable_context()

    def plant_context(self):
        return self.arm.plant.GetMyContextFromRoot(self.context)

    def controller_context(self):
        return self.controller.GetMyContextFromRoot(self.context)

    def tcp_pose(self) -> RigidTransform:
        return self.arm.tcp.CalcPoseInWorld(self.plant_context())

    def set_desired_pose6(self, p6):
        self.controller.get_desired_pose_input_port().FixValue(self.controller_context(), np.asarray(p6, float))

    def apply_external_wrench_at_tcp(self, torque_W, force_W):
        """Constant spatial force on the tool, applied at the tool tip, expressed in world."""
        from pydrake.multibody.math import SpatialForce
        from pydrake.multibody.plant import ExternallyAppliedSpatialForce

        f = ExternallyAppliedSpatialForce()
        f.body_index = self.arm.tool.index()
        f.p_BoBq_B = TCP_OFFSET
        f.F_Bq_W = SpatialForce(np.asarray(torque_W, float), np.asarray(force_W, float))
        self.arm.plant.get_applied_spatial_force_input_port().FixValue(self.plant_context(), [f])


def build_controlled_arm(*, board_pose=None, board_size=(0.3, 0.3, 0.02), extra=None,
                         contact_model: str = "point", **controller_kwargs) -> ControlledArm:
    """The arm + tool with a CartesianImpedanceController on the tool tip, target frame T at
    the initial tool-tip pose, desired pose fixed to 0 (hold) in the context.

    ``extra(arm, builder)`` may add and wire more systems before the diagram is built."""
    from pydrake.systems.analysis import Simulator

    from kgrl_drake.systems.impedance import CartesianImpedanceController

    arm = build_arm(board_pose=board_pose, board_size=board_size, contact_model=contact_model)
    plant, builder = arm.plant, arm.builder
    X_WT = arm.tcp.CalcPoseInWorld(plant.CreateDefaultContext())
    kwargs = dict(model_instance=arm.arm, q_nominal=Q_NOMINAL, X_WT=X_WT)
    kwargs.update(controller_kwargs)
    ctrl = builder.AddSystem(CartesianImpedanceController(plant, arm.tcp, **kwargs))
    builder.Connect(plant.get_state_output_port(arm.arm), ctrl.get_estimated_state_input_port())
    builder.Connect(ctrl.get_joint_torques_output_port(), plant.get_actuation_input_port(arm.arm))
    if extra is not None:
        extra(arm, builder)
    diagram = builder.Build()
    sim = Simulator(diagram)
    out = ControlledArm(arm, diagram, sim, ctrl, X_WT)
    out.set_desired_pose6(np.zeros(6))
    return out
