"""`render_mode="rgb_array"` on the narrow passage: the world and the path so far."""
from __future__ import annotations

import numpy as np
import pytest

from kgrl_drake.envs.narrow_passage import NarrowPassageEnv

PATH_RGB = np.array([31, 119, 180])  # matplotlib's tab:blue, the path's colour


def _path_pixels(frame) -> int:
    return int(np.count_nonzero(np.abs(frame.astype(int) - PATH_RGB).sum(axis=2) < 40))


@pytest.fixture(scope="module")
def env():
    return NarrowPassageEnv("kgrl", render_mode="rgb_array")


def test_frame_shows_the_path_so_far(env):
    env.reset(seed=0)
    first = env.render()
    assert first.shape == (400, 400, 3) and first.dtype == np.uint8
    assert first.std() > 10  # walls, obstacle, zone drawn on white
    for _ in range(60):
        env.step(np.zeros(2))
    later = env.render()
    assert _path_pixels(later) > _path_pixels(first) + 30  # the line grew as the robot moved
    env.reset(seed=0)
    np.testing.assert_array_equal(env.render(), first)   # a reset starts a new path


def test_no_render_mode_renders_nothing_and_bad_modes_are_named():
    assert NarrowPassageEnv("residual").render() is None
    with pytest.raises(ValueError, match="render_mode: expected None or one of"):
        NarrowPassageEnv("residual", render_mode="human")
