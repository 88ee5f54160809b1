"""WrenchSensor: the tool wrench at the weld, from the plant's reaction forces."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from arm_fixture import TCP_OFFSET, TOOL_COM, TOOL_MASS, build_arm, build_controlled_arm  # noqa: E402
from pydrake.common.value import AbstractValue  # noqa: E402
from pydrake.multibody.math import SpatialForce  # noqa: E402
from pydrake.systems.analysis import Simulator  # noqa: E402

from kgrl_drake.systems.wrench import WrenchSensor  # noqa: E402

G = 9.81


def _with_sensor(**sensor_kwargs):
    holder = {}

    def extra(arm, builder):
        frame = sensor_kwargs.pop("sensor_frame_name", None)
        if frame == "tcp":
            sensor_kwargs["sensor_frame"] = arm.tcp
        ws = builder.AddSystem(WrenchSensor(arm.plant, arm.tool_weld, **sensor_kwargs))
        builder.Connect(arm.plant.get_reaction_forces_output_port(), ws.get_reaction_forces_input_port())
        holder["ws"] = ws

    ca = build_controlled_arm(extra=extra)
    return ca, holder["ws"]


def _read(ca, ws, port="wrench"):
    return np.array(ws.GetOutputPort(port).Eval(ws.GetMyContextFromRoot(ca.context)))


def _weight_in_tool_frame(ca, p_SoCm_S):
    X_WS = ca.arm.tool.body_frame().CalcPoseInWorld(ca.plant_context())
    f_S = X_WS.rotation().inverse().matrix() @ np.array([0.0, 0.0, -TOOL_MASS * G])
    return np.concatenate([np.cross(p_SoCm_S, f_S), f_S])


def test_wrench_at_rest_is_the_tool_weight_in_the_tool_frame():
    ca, ws = _with_sensor()
    ca.simulator.AdvanceTo(0.5)
    expected = _weight_in_tool_frame(ca, TOOL_COM)  # weld frame = tool frame (flange)
    np.testing.assert_allclose(_read(ca, ws), expected, atol=2e-3)
    np.testing.assert_allclose(_read(ca, ws, "wrench_raw"), expected, atol=2e-3)
    # The tool points down: its weight is along +z of the tool frame, |f| = m g.
    assert _read(ca, ws)[5] == pytest.approx(TOOL_MASS * G, rel=1e-3)


def test_sensor_frame_shifts_the_torque_to_its_origin():
    ca, ws = _with_sensor(sensor_frame_name="tcp")
    ca.simulator.AdvanceTo(0.3)
    expected = _weight_in_tool_frame(ca, TOOL_COM - TCP_OFFSET)
    np.testing.assert_allclose(_read(ca, ws), expected, atol=2e-3)


def test_tare_removes_the_weight_and_a_tool_force_then_reads_as_applied():
    ca, ws = _with_sensor(tare_time=0.1)
    ca.simulator.AdvanceTo(0.3)
    np.testing.assert_allclose(_read(ca, ws), np.zeros(6), atol=2e-3)
    assert abs(_read(ca, ws, "wrench_raw")[5]) == pytest.approx(TOOL_MASS * G, rel=1e-3)
    # A 10 N push on the tool tip (world): once the arm is back at rest the tared sensor
    # reads that external wrench, shifted to the weld and expressed in the tool frame.
    F_W = np.array([4.0, -3.0, 10.0])
    ca.apply_external_wrench_at_tcp(np.zeros(3), F_W)
    ca.simulator.AdvanceTo(2.5)
    X_WS = ca.arm.tool.body_frame().CalcPoseInWorld(ca.plant_context())
    f_S = X_WS.rotation().inverse().matrix() @ F_W
    # The weight term changes a little as the tool tilts under the load; tolerance covers it.
    np.testing.assert_allclose(_read(ca, ws)[3:], f_S, atol=0.05)
    np.testing.assert_allclose(_read(ca, ws)[:3], np.cross(TCP_OFFSET, f_S), atol=5e-3)


def test_filter_is_a_first_order_low_pass_with_state_in_the_context():
    arm = build_arm()
    period, fc = 1e-3, 20.0
    ws = WrenchSensor(arm.plant, arm.tool_weld, period=period, cutoff_hz=fc)
    ctx = ws.CreateDefaultContext()
    n_joints = arm.plant.num_joints()
    k = int(arm.tool_weld.index())

    def fix(f):
        forces = [SpatialForce(np.zeros(3), np.zeros(3)) for _ in range(n_joints)]
        forces[k] = SpatialForce(np.zeros(3), np.asarray(f, float))
        ws.get_reaction_forces_input_port().FixValue(ctx, AbstractValue.Make(forces))

    sim = Simulator(ws, ctx)
    fix([0.0, 0.0, -1.0])           # reaction on the tool F_CJc; the reading is its negative
    sim.AdvanceTo(0.0105)            # updates at t = 0 (no sample yet), 1 ms, ..., 10 ms
    np.testing.assert_allclose(ws.get_wrench_output_port().Eval(ctx), [0, 0, 0, 0, 0, 1.0], atol=1e-12)
    fix([0.0, 0.0, -3.0])            # step 1 N -> 3 N
    n = 25
    sim.AdvanceTo(0.0105 + n * period)
    alpha = 1.0 - math.exp(-2 * math.pi * fc * period)
    expected = 3.0 + (1.0 - 3.0) * (1.0 - alpha) ** n
    assert ws.get_wrench_output_port().Eval(ctx)[5] == pytest.approx(expected, rel=1e-9)
    assert ws.GetOutputPort("wrench_raw").Eval(ctx)[5] == pytest.approx(3.0)
    # Resetting the context clears the filter state.
    ctx.SetTime(0.0)
    ws.SetDefaultContext(ctx)
    np.testing.assert_allclose(ws.get_wrench_output_port().Eval(ctx), np.zeros(6))


def test_constructor_errors_name_the_field():
    arm = build_arm()
    with pytest.raises(ValueError, match="sensor_frame"):
        WrenchSensor(arm.plant, arm.tool_weld, sensor_frame=arm.plant.GetFrameByName("iiwa_link_3"))
    with pytest.raises(ValueError, match="tare_time"):
        WrenchSensor(arm.plant, arm.tool_weld, tare_time=0.1, bias=np.zeros(6))
    with pytest.raises(ValueError, match="bias"):
        WrenchSensor(arm.plant, arm.tool_weld, bias=np.zeros(3))
    with pytest.raises(ValueError, match="cutoff_hz"):
        WrenchSensor(arm.plant, arm.tool_weld, cutoff_hz=-1.0)
