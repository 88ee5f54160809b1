"""LockMonitor: the lock needs depth AND the quarter turn; it latches in the Context."""
import math

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

from kgrl_drake.tasks.bnc.lock_monitor import LockMonitor, lock_status

DEG = math.pi / 180


def X(z=0.0, twist=0.0, tilt=0.0, x=0.0):
    return RigidTransform(RollPitchYaw(tilt, 0.0, twist), [x, 0.0, z])


def test_status_of_the_locked_pose_is_zero():
    np.testing.assert_allclose(lock_status(X()), np.zeros(4), atol=1e-12)


def test_status_components():
    depth, lateral, tilt, angle = lock_status(X(z=-0.004, twist=-90 * DEG, tilt=2 * DEG, x=3e-4))
    assert depth == pytest.approx(0.004)
    assert lateral == pytest.approx(3e-4)
    assert tilt == pytest.approx(2 * DEG, rel=1e-6)
    assert abs(angle) == pytest.approx(90 * DEG, abs=0.05 * DEG)


def test_two_lug_symmetry():
    # Turned by 180 deg the two lugs swap slots: still locked.
    assert lock_status(X(twist=179.5 * DEG))[3] == pytest.approx(-0.5 * DEG, abs=1e-9)


@pytest.fixture
def gantry_world():
    """A BNC world on the fast gantry driver, inputs exported (no policy)."""
    from kgrl_drake.tasks.bnc import build_bnc_diagram, load_scenario

    return build_bnc_diagram(load_scenario(overrides={"driver": "gantry"}))


def _simulate(bnc, times, poses):
    """Drive the exported desired_pose/desired_pose_rate inputs along (times, poses); return
    the latched lock flag and the status at every waypoint."""
    from pydrake.systems.analysis import Simulator

    from kgrl_drake.tasks.bnc import PoseTrajectorySource

    from pydrake.systems.framework import DiagramBuilder

    builder = DiagramBuilder()
    world = builder.AddSystem(bnc.diagram)
    src = builder.AddSystem(PoseTrajectorySource(times, poses))
    builder.Connect(src.GetOutputPort("desired_pose"), world.GetInputPort("desired_pose"))
    builder.Connect(src.GetOutputPort("desired_pose_rate"), world.GetInputPort("desired_pose_rate"))
    diagram = builder.Build()
    sim = Simulator(diagram)
    root = sim.get_mutable_context()
    bnc.set_initial_pose(root, poses[0])
    sim.Initialize()
    ctx = world.GetMyContextFromRoot(root)
    out = []
    for t in times[1:]:
        sim.AdvanceTo(t)
        out.append((world.GetOutputPort("locked").Eval(ctx)[0],
                    np.array(world.GetOutputPort("lock_status").Eval(ctx))))
    return out


def test_axial_push_without_rotation_does_not_lock(gantry_world):
    entry = -90 * DEG
    times = [0.0, 0.6, 1.2, 1.6]
    poses = np.array([[0, 0, -0.010, entry, 0, 0], [0, 0, 0.0008, entry, 0, 0],
                      [0, 0, 0.0008, entry, 0, 0], [0, 0, 0.0008, entry, 0, 0]])
    out = _simulate(gantry_world, times, poses)
    locked, status = out[-1]
    assert status[0] < 0.3e-3, "the push must seat the plug (depth reached)"
    assert abs(status[3]) > 80 * DEG
    assert all(flag == 0.0 for flag, _ in out)


def test_push_at_lock_twist_is_blocked_by_the_sleeve(gantry_world):
    # Without the axial slots lined up, the lugs stop on the sleeve's mouth.
    times = [0.0, 0.8, 1.2]
    poses = np.array([[0, 0, -0.010, 0, 0, 0], [0, 0, 0.0008, 0, 0, 0], [0, 0, 0.0008, 0, 0, 0]])
    locked, status = _simulate(gantry_world, times, poses)[-1]
    assert locked == 0.0
    assert status[0] > 3e-3, f"plug went {status[0] * 1e3:.2f} mm short of the seat: expected blocked"


def test_lock_latches_after_turning_back(gantry_world):
    entry = -90 * DEG
    times = [0.0, 0.6, 0.8, 1.8, 2.0, 3.0]
    poses = np.array([[0, 0, -0.010, entry, 0, 0], [0, 0, 0.0008, entry, 0, 0],
                      [0, 0, 0.0008, entry, 0, 0], [0, 0, 0.0008, 0.5 * DEG, 0, 0],
                      [0, 0, 0.0008, 0.5 * DEG, 0, 0], [0, 0, 0.0008, entry, 0, 0]])
    out = _simulate(gantry_world, times, poses)
    assert out[3][0] == 1.0, f"not locked after the turn: status {out[3][1]}"
    flag, status = out[-1]
    assert abs(status[3]) > 60 * DEG, "the plug should have turned back"
    assert flag == 1.0, "the lock flag must latch"


def test_rejects_bad_tolerance():
    from kgrl_drake.tasks.bnc import X_JT
    from pydrake.multibody.plant import MultibodyPlant

    plant = MultibodyPlant(0.001)
    plant.Finalize()
    with pytest.raises(ValueError, match="angle_tol"):
        LockMonitor(plant, plant.world_frame(), plant.world_frame(), X_JT, angle_tol=-1.0)
