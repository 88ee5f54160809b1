"""Views of the BNC world: the meshcat camera and camera images from Drake's VTK renderer."""
from __future__ import annotations

import base64
import math
import re

import numpy as np
import pytest

from kgrl_drake.tasks.bnc.render import (FOV_Y, X_WC_looking_at, camera_view, render_rgb,
                                         render_view, set_meshcat_camera)


@pytest.fixture(scope="module")
def world():
    from kgrl_drake.tasks.bnc import build_bnc_diagram, load_scenario

    bnc = build_bnc_diagram(load_scenario())
    context = bnc.diagram.CreateDefaultContext()
    bnc.set_initial_pose(context, bnc.start_pose())
    return bnc, context


def _body_origins(bnc, context) -> dict[str, np.ndarray]:
    from pydrake.multibody.tree import BodyIndex

    plant = bnc.plant
    plant_context = plant.GetMyContextFromRoot(context)
    return {plant.get_body(BodyIndex(i)).name():
            plant.EvalBodyPoseInWorld(plant_context, plant.get_body(BodyIndex(i))).translation()
            for i in range(1, plant.num_bodies())}


def _in_view(eye, target, point, aspect=4 / 3) -> bool:
    p_C = X_WC_looking_at(eye, target).inverse() @ np.asarray(point)
    if p_C[2] <= 0:
        return False
    half = math.tan(0.5 * FOV_Y)
    return abs(p_C[1] / p_C[2]) <= half and abs(p_C[0] / p_C[2]) <= half * aspect


def test_arm_view_holds_every_body_and_close_view_does_not(world):
    bnc, context = world
    origins = _body_origins(bnc, context)
    assert any("iiwa_link_0" in name for name in origins)  # the arm is in the world
    eye, target = camera_view(bnc, context, "arm")
    outside = [name for name, p in origins.items() if not _in_view(eye, target, p)]
    assert outside == []
    eye, target = camera_view(bnc, context, "close")
    assert not all(_in_view(eye, target, p) for p in origins.values())
    assert _in_view(eye, target, bnc.X_WT_nominal.translation())  # the jack is in view


def test_unknown_view_is_named(world):
    with pytest.raises(ValueError, match="camera: expected one of"):
        camera_view(*world, "top")


def test_camera_looks_at_its_target():
    X_WC = X_WC_looking_at([1.0, 0.0, 0.5], [0.0, 0.0, 0.5])
    np.testing.assert_allclose(X_WC.rotation().matrix()[:, 2], [-1, 0, 0], atol=1e-12)  # +Z fwd
    np.testing.assert_allclose(X_WC.rotation().matrix()[:, 1], [0, 0, -1], atol=1e-12)  # +Y down


def test_meshcat_camera_is_in_the_recording():
    import msgpack
    from pydrake.geometry import Meshcat, MeshcatParams

    meshcat = Meshcat(MeshcatParams(host="localhost"))
    set_meshcat_camera(meshcat, [1.0, 2.0, 3.0], [0.1, 0.2, 0.3])
    commands = [msgpack.unpackb(base64.b64decode(b)) for b in re.findall(
        r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", meshcat.StaticHtml())]
    # meshcat's camera lives in a y-up frame: (x, y, z) -> (x, z, -y).
    assert {"type": "set_property", "path": "/Cameras/default/rotated/<object>",
            "property": "position", "value": [1.0, 3.0, -2.0]} in commands
    assert {"type": "set_target", "value": [0.1, 0.3, -0.2]} in commands


def test_vtk_renders_the_arm_and_the_jack(world):
    bnc, context = world
    arm = render_rgb(bnc, context, *camera_view(bnc, context, "arm"), width=320, height=240)
    assert arm.shape == (240, 320, 3) and arm.dtype == np.uint8
    r, g, b = (arm[..., k].astype(int) for k in range(3))
    orange = (r > 180) & (g > 60) & (g < 150) & (b < 60)   # the iiwa's orange links
    assert np.count_nonzero(orange) > 500
    close = render_rgb(bnc, context, *camera_view(bnc, context, "close"), width=320, height=240)
    r, g, b = (close[..., k].astype(int) for k in range(3))
    brass = (r > 120) & (g > 90) & (b < 80) & (r - b > 60)   # the jack's brass body
    assert np.count_nonzero(brass) > 50
    assert not np.array_equal(arm, close)


def test_render_view_is_the_named_views_image_and_survives_a_context_reset(world):
    bnc, context = world
    frame = render_view(bnc, context, "close", width=160, height=120)
    np.testing.assert_array_equal(
        frame, render_rgb(bnc, context, *camera_view(bnc, context, "close"), width=160, height=120))
    # An env reset restores the default Context's parameters, which drops the renderer.
    fresh = bnc.diagram.CreateDefaultContext()
    bnc.set_initial_pose(fresh, bnc.start_pose())
    np.testing.assert_array_equal(render_view(bnc, fresh, "close", width=160, height=120), frame)


def test_render_view_draws_the_bnc_env_mid_episode():
    """What the BNC env's rgb_array render returns: its world's view in its own Context."""
    from kgrl_drake.envs import make_env

    env = make_env("bnc", "kgrl", seed=0).unwrapped
    env.reset(seed=0)
    first = render_view(env.bnc, env.context, "close", width=160, height=120)
    for _ in range(10):
        env.step(np.zeros(env.action_space.shape))
    later = render_view(env.bnc, env.context, "close", width=160, height=120)
    assert first.shape == later.shape == (120, 160, 3)
    assert not np.array_equal(first, later)  # the plug moved towards the jack
