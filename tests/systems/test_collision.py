"""CollisionMonitor: forbidden contacts and tool force, latched in the Context."""

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from arm_fixture import build_arm, build_controlled_arm  # noqa: E402
from pydrake.math import RigidTransform  # noqa: E402

from kgrl_drake.systems.collision import CollisionMonitor, resolve_bodies  # noqa: E402
from kgrl_drake.systems.wrench import WrenchSensor  # noqa: E402

PORTS = ["collision", "force", "collision_latched", "collision_count", "max_force"]


def _build(board_pose, board_size, monitor_kwargs, contact_model="point", with_wrench=False):
    h = {}

    def extra(arm, builder):
        kwargs = {k: (v(arm) if callable(v) else v) for k, v in monitor_kwargs.items()}
        cm = builder.AddSystem(CollisionMonitor(arm.plant, **kwargs))
        builder.Connect(arm.plant.get_contact_results_output_port(), cm.get_contact_results_input_port())
        if with_wrench:
            ws = builder.AddSystem(WrenchSensor(arm.plant, arm.tool_weld, tare_time=0.05))
            builder.Connect(arm.plant.get_reaction_forces_output_port(), ws.get_reaction_forces_input_port())
            builder.Connect(ws.get_wrench_output_port(), cm.get_wrench_input_port())
        h["cm"] = cm

    ca = build_controlled_arm(board_pose=board_pose, board_size=board_size, extra=extra,
                              contact_model=contact_model)
    return ca, h["cm"]


def _read(ca, cm):
    c = cm.GetMyContextFromRoot(ca.context)
    return {n: float(cm.GetOutputPort(n).Eval(c)[0]) for n in PORTS}


def test_arm_link_contact_latches_and_a_context_reset_clears_it():
    # A block beside the wrist; moving the tool 8 cm along +y of T (= world +y) drives
    # link 6 into it.
    ca, cm = _build(RigidTransform([0.5, 0.17, 0.42]), (0.1, 0.1, 0.1),
                    dict(forbidden_bodies=lambda arm: arm.arm, environment_bodies=["board"]))
    ca.simulator.AdvanceTo(0.3)
    assert _read(ca, cm) == dict.fromkeys(PORTS, 0.0)
    ca.set_desired_pose6([0, 0.08, 0, 0, 0, 0])
    ca.simulator.AdvanceTo(1.0)
    r = _read(ca, cm)
    assert r["collision"] == 1.0 and r["collision_latched"] == 1.0 and r["collision_count"] >= 1
    # Back off: the instant flag clears, the latch holds.
    ca.set_desired_pose6([0, -0.03, 0, 0, 0, 0])
    ca.simulator.AdvanceTo(2.0)
    r = _read(ca, cm)
    assert r["collision"] == 0.0 and r["collision_latched"] == 1.0
    # Reset the simulator's context: the latched state lives there and is cleared.
    ca.context.SetTime(0.0)
    ca.diagram.SetDefaultContext(ca.context)
    ca.set_desired_pose6(np.zeros(6))
    ca.simulator.Initialize()
    assert _read(ca, cm) == dict.fromkeys(PORTS, 0.0)
    ca.simulator.AdvanceTo(0.3)
    assert _read(ca, cm)["collision_latched"] == 0.0


@pytest.mark.parametrize("contact_model", ["point", "hydroelastic_with_fallback"])
def test_tool_force_above_threshold_is_a_collision(contact_model):
    # Board top at z = 0.30, 4.1 cm below the tool tip; commanding 6 cm down (T's z points
    # down) presses with about K·1.9 cm = 19 N at rest.
    ca, cm = _build(RigidTransform([0.55, 0.0, 0.29]), (0.3, 0.3, 0.02),
                    dict(tool_bodies=lambda arm: [arm.tool], force_threshold=15.0),
                    contact_model=contact_model)
    ca.set_desired_pose6([0, 0, 0.06, 0, 0, 0])
    ca.simulator.AdvanceTo(1.5)
    r = _read(ca, cm)
    assert r["force"] == pytest.approx(19.0, rel=0.15)
    assert r["collision"] == 1.0 and r["collision_latched"] == 1.0
    assert r["max_force"] >= r["force"]
    results = ca.arm.plant.get_contact_results_output_port().Eval(ca.plant_context())
    if contact_model == "point":
        assert results.num_point_pair_contacts() >= 1
    else:
        assert results.num_hydroelastic_contacts() >= 1


def test_tool_contact_below_threshold_is_not_a_collision():
    # The tool rests on the board with ~10 N, read through a tared WrenchSensor; the arm
    # links are forbidden but do not touch it, and 30 N is not reached.
    ca, cm = _build(RigidTransform([0.55, 0.0, 0.29]), (0.3, 0.3, 0.02),
                    dict(forbidden_bodies=lambda arm: arm.arm, environment_bodies=["board"],
                         force_threshold=30.0),
                    with_wrench=True)
    # Approach slowly (2 cm/s, in 0.1 mm steps, from 5 mm above the board): a faster
    # approach spikes above 30 N at impact (5 cm/s in 1 mm steps gave 41 N).
    ca.set_desired_pose6([0, 0, 0.036, 0, 0, 0])
    ca.simulator.AdvanceTo(0.5)
    for k, z in enumerate(np.arange(0.0361, 0.05105, 0.0001)):
        ca.set_desired_pose6([0, 0, z, 0, 0, 0])
        ca.simulator.AdvanceTo(0.5 + 0.005 * (k + 1))
    ca.simulator.AdvanceTo(2.0)
    r = _read(ca, cm)
    assert r["force"] == pytest.approx(10.0, rel=0.2)
    assert r["collision"] == 0.0 and r["collision_latched"] == 0.0 and r["collision_count"] == 0.0


def test_body_specs_are_validated_with_the_field_name():
    arm = build_arm(board_pose=RigidTransform([1.0, 0, 0]))
    assert resolve_bodies(arm.plant, arm.arm, "x") == {int(b) for b in arm.plant.GetBodyIndices(arm.arm)}
    assert resolve_bodies(arm.plant, ["board", arm.tool], "x") == {int(arm.board.index()), int(arm.tool.index())}
    with pytest.raises(ValueError, match="environment_bodies"):
        CollisionMonitor(arm.plant, forbidden_bodies=arm.arm, environment_bodies=["no_such_body"])
    with pytest.raises(ValueError, match="overlap"):
        CollisionMonitor(arm.plant, forbidden_bodies=arm.arm, environment_bodies=["iiwa_link_3"])
    with pytest.raises(ValueError, match="force_threshold"):
        CollisionMonitor(arm.plant, force_threshold=0.0)


def test_external_joint_torques_fire_when_an_arm_link_is_pushed_into_the_board():
    """The joint-torque signal alone (no forbidden bodies, no wrench): link 6 pushed into a
    block raises the arm's filtered external joint torques over the threshold; before the
    push they are zero (free space), and the tool's own F/T sensor sees nothing."""
    def monitor(arm):
        return dict(joint_torque_thresholds=np.full(7, 3.0), torque_cutoff_hz=10.0)

    h = {}

    def extra(arm, builder):
        cm = builder.AddSystem(CollisionMonitor(arm.plant, **monitor(arm)))
        builder.Connect(arm.plant.get_contact_results_output_port(), cm.get_contact_results_input_port())
        builder.Connect(arm.plant.get_generalized_contact_forces_output_port(arm.arm),
                        cm.GetInputPort("external_joint_torques"))
        ws = builder.AddSystem(WrenchSensor(arm.plant, arm.tool_weld, tare_time=0.05))
        builder.Connect(arm.plant.get_reaction_forces_output_port(), ws.get_reaction_forces_input_port())
        builder.Connect(ws.get_wrench_output_port(), cm.get_wrench_input_port())
        h.update(cm=cm, ws=ws)

    ca = build_controlled_arm(board_pose=RigidTransform([0.5, 0.17, 0.42]),
                              board_size=(0.1, 0.1, 0.1), extra=extra)
    cm = h["cm"]
    ca.simulator.AdvanceTo(0.3)
    c = cm.GetMyContextFromRoot(ca.context)
    assert np.allclose(cm.GetOutputPort("filtered_joint_torques").Eval(c), 0.0)
    assert cm.GetOutputPort("collision_latched").Eval(c)[0] == 0.0
    ca.set_desired_pose6([0, 0.08, 0, 0, 0, 0])  # drives link 6 into the block
    ca.simulator.AdvanceTo(1.0)
    c = cm.GetMyContextFromRoot(ca.context)
    tau = cm.GetOutputPort("filtered_joint_torques").Eval(c)
    assert np.max(np.abs(tau)) > 3.0
    assert cm.GetOutputPort("max_joint_torque_ratio").Eval(c)[0] > 1.0
    assert cm.GetOutputPort("collision_latched").Eval(c)[0] == 1.0
    wrench = h["ws"].get_wrench_output_port().Eval(h["ws"].GetMyContextFromRoot(ca.context))
    assert np.linalg.norm(wrench[3:]) < 1.0  # the tool itself touches nothing


def test_joint_torque_thresholds_are_validated():
    arm = build_arm()  # finalized
    with pytest.raises(ValueError, match="joint_torque_thresholds"):
        CollisionMonitor(arm.plant, joint_torque_thresholds=[1.0, -1.0])
    with pytest.raises(ValueError, match="torque_cutoff_hz"):
        CollisionMonitor(arm.plant, joint_torque_thresholds=[1.0] * 7, torque_cutoff_hz=0.0)


def _monitor_on_a_force_profile(times, forces, **monitor_kwargs):
    """A CollisionMonitor (period 2 ms) on an empty plant, its ``wrench`` input the force
    ``forces[i]`` along z from ``times[i]`` on (zero-order hold). Returns (simulator,
    monitor, its context)."""
    from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import TrajectorySource
    from pydrake.trajectories import PiecewisePolynomial

    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.002), builder)
    plant.Finalize()
    cm = builder.AddSystem(CollisionMonitor(plant, period=0.002, **monitor_kwargs))
    builder.Connect(plant.get_contact_results_output_port(), cm.get_contact_results_input_port())
    wrench = np.zeros((6, len(times)))
    wrench[5] = forces
    src = builder.AddSystem(TrajectorySource(PiecewisePolynomial.ZeroOrderHold(times, wrench)))
    builder.Connect(src.get_output_port(), cm.get_wrench_input_port())
    diagram = builder.Build()
    sim = Simulator(diagram)
    sim.Initialize()
    return sim, cm, cm.GetMyContextFromRoot(sim.get_context())


def _trip_time(sim, cm, c, t_end):
    """The first 2 ms update at which the monitor latched, or None."""
    t = 0.0
    while t < t_end - 1e-9:
        t += 0.002
        sim.AdvanceTo(t)
        if cm.GetOutputPort("collision_latched").Eval(c)[0] > 0.5:
            return t
    return None


def test_low_passed_tool_force_trips_on_a_sustained_force_not_on_a_spike():
    # 20 N against a 10 N threshold, low-passed at 2 Hz: a step crosses half its height
    # after ln(2) / (2 pi 2 Hz) = 55 ms (the discrete filter: 28 updates of 2 ms).
    expected = np.log(2.0) / (2 * np.pi * 2.0)
    sim, cm, c = _monitor_on_a_force_profile([0.0, 0.1, 5.0], [0.0, 20.0, 20.0],
                                             force_threshold=10.0, force_cutoff_hz=2.0)
    t = _trip_time(sim, cm, c, 0.5)
    assert t is not None and abs((t - 0.1) - expected) <= 0.005
    assert cm.GetOutputPort("low_pass_force").Eval(c)[0] > 10.0
    assert cm.GetOutputPort("max_force").Eval(c)[0] == pytest.approx(20.0)
    # A spike of the same height for 20 ms (a seat drop) reaches 4.4 N after the filter.
    spike = ([0.0, 0.1, 0.12, 5.0], [0.0, 20.0, 0.0, 0.0])
    sim, cm, c = _monitor_on_a_force_profile(*spike, force_threshold=10.0, force_cutoff_hz=2.0)
    assert _trip_time(sim, cm, c, 1.0) is None
    assert cm.GetOutputPort("max_low_pass_force").Eval(c)[0] == pytest.approx(
        20.0 * (1 - (1 - (1 - np.exp(-2 * np.pi * 2.0 * 0.002))) ** 10), rel=1e-6)
    assert cm.GetOutputPort("collision").Eval(c)[0] == 0.0
    # Without a cutoff the same spike is a collision at its first update.
    sim, cm, c = _monitor_on_a_force_profile(*spike, force_threshold=10.0)
    assert _trip_time(sim, cm, c, 1.0) == pytest.approx(0.1)
    assert not cm.HasOutputPort("low_pass_force")
    # A sustained force below the threshold never trips; the filter settles on it.
    sim, cm, c = _monitor_on_a_force_profile([0.0, 0.1, 5.0], [0.0, 9.5, 9.5],
                                             force_threshold=10.0, force_cutoff_hz=2.0)
    assert _trip_time(sim, cm, c, 2.0) is None
    assert cm.GetOutputPort("low_pass_force").Eval(c)[0] == pytest.approx(9.5, rel=1e-3)


def test_force_cutoff_is_validated():
    arm = build_arm()
    for bad in (0.0, -1.0, float("inf"), "2"):
        with pytest.raises(ValueError, match="force_cutoff_hz"):
            CollisionMonitor(arm.plant, force_threshold=10.0, force_cutoff_hz=bad)
