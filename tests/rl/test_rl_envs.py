"""Task resolution and resumable resets (the toy env is checked like a real one)."""
from __future__ import annotations

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from kgrl_drake.rl.envs import ResumableResets, make_task_env, register_task
from rl_helpers import TOY_TASK
from toy_env import ToyPassageEnv


def test_toy_env_passes_gymnasium_checks_and_keeps_the_info_contract():
    env = make_task_env(TOY_TASK, "residual", env_kwargs={"max_steps": 7})
    check_env(env.unwrapped)
    env.reset(seed=0)
    for _ in range(7):
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
        assert {"is_success", "collisions", "constraint_violations", "r_a", "r_o", "r_T"} <= set(info)
        if terminated or truncated:
            break
    assert truncated or terminated


def test_resumable_resets_replay_the_next_episode_from_the_saved_state():
    env = ResumableResets(ToyPassageEnv("kgrl", start_noise=0.5))
    env.reset(seed=3)
    first, _ = env.reset()
    state = env.pre_reset_rng_state
    second, _ = env.reset()
    assert not np.allclose(first, second)
    other = ResumableResets(ToyPassageEnv("kgrl", start_noise=0.5))
    other.reset(seed=99)
    other.restore_pre_reset_state(state)
    again, _ = other.reset()
    np.testing.assert_array_equal(again, first)


def test_task_resolution_errors_and_registration():
    with pytest.raises(ValueError, match="cannot import module 'no_such_module_xyz'"):
        make_task_env("no_such_module_xyz:make", "kgrl")
    with pytest.raises(ValueError, match="has no callable 'nope'"):
        make_task_env("toy_env:nope", "kgrl")
    register_task("toy-registered", lambda method, seed=None, **kw: ToyPassageEnv(method, **kw))
    env = make_task_env("toy-registered", "safe-residual", env_kwargs={"max_steps": 3})
    assert env.method == "safe-residual" and env.max_steps == 3
    with pytest.raises(TypeError, match="not a gymnasium.Env"):
        register_task("not-an-env", lambda method, seed=None: object())
        make_task_env("not-an-env", "kgrl")
