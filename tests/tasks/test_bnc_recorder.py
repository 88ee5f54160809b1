"""The interactive recorder without a browser: sliders → desired pose → recorded samples."""
import math

import numpy as np
import pytest
from pydrake.geometry import Meshcat, MeshcatParams

from kgrl_drake.tasks.bnc.recorder import PoseSliderRecorder, SliderPoseSource


@pytest.fixture(scope="module")
def shared_meshcat():
    return Meshcat(MeshcatParams(host="localhost"))


@pytest.fixture
def meshcat(shared_meshcat):
    yield shared_meshcat
    shared_meshcat.DeleteAddedControls()


def test_sliders_give_the_pose_in_si_units(meshcat):
    rec = PoseSliderRecorder(meshcat, [0.0, 0.0, -0.030, -math.pi / 2, 0.0, 0.0])
    np.testing.assert_allclose(rec.desired_pose(), [0, 0, -0.030, -math.pi / 2, 0, 0], atol=1e-9)
    target = np.array([0.0012, -0.0021, -0.0105, -0.5, 0.01, -0.02])
    rec.set_desired_pose(target)
    # Slider steps: 0.05 mm and 0.5 / 0.1 deg.
    np.testing.assert_allclose(rec.desired_pose()[:3], target[:3], atol=0.03e-3)
    np.testing.assert_allclose(rec.desired_pose()[3:], target[3:], atol=math.radians(0.3))


def test_recording_the_driven_plug(meshcat):
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    from kgrl_drake.tasks.bnc import build_bnc_diagram, load_scenario

    bnc = build_bnc_diagram(load_scenario(overrides={"driver": "gantry"}))
    start = bnc.start_pose()
    rec = PoseSliderRecorder(meshcat, start)
    builder = DiagramBuilder()
    world = builder.AddSystem(bnc.diagram)
    src = builder.AddSystem(SliderPoseSource(rec, period=0.01))
    builder.Connect(src.GetOutputPort("desired_pose"), world.GetInputPort("desired_pose"))
    builder.Connect(src.GetOutputPort("desired_pose_rate"), world.GetInputPort("desired_pose_rate"))
    builder.Connect(world.GetOutputPort("plug_pose"), src.GetInputPort("plug_pose"))
    builder.Connect(world.GetOutputPort("locked"), src.GetInputPort("locked"))
    sim = Simulator(builder.Build())
    bnc.set_initial_pose(sim.get_mutable_context(), start)
    sim.Initialize()
    sim.AdvanceTo(0.1)
    assert rec.demos == [] and not rec.recording
    rec.start()
    sim.AdvanceTo(0.125)  # two samples at rest before the sliders move
    goal = start + np.array([0.004, -0.003, 0.010, 0.3, 0.0, 0.0])
    rec.set_desired_pose(goal)
    sim.AdvanceTo(0.8)
    assert rec.stop(locked=True)
    demos = rec.demonstrations(n_samples=400)
    assert (demos.n_demos, demos.n_samples, demos.n_outputs) == (1, 400, 6)
    assert demos.s[0, 0] == 0.0 and demos.s[0, -1] == pytest.approx(0.69, abs=0.02)
    np.testing.assert_allclose(demos.eta[0, 0], start, atol=2e-4)        # where it started
    np.testing.assert_allclose(demos.eta[0, -1], rec.desired_pose(), atol=5e-4)  # followed
    # An unlocked demonstration is dropped.
    rec.start()
    sim.AdvanceTo(0.9)
    assert not rec.stop(locked=False)
    assert len(rec.demos) == 1


def test_no_demonstrations_is_an_error(meshcat):
    rec = PoseSliderRecorder(meshcat)
    with pytest.raises(ValueError, match="none recorded"):
        rec.demonstrations()
