"""Env resolution (registry ids, tasks, custom tasks), episode columns, resumable resets."""
from __future__ import annotations

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from kgrl_drake.envs import UnknownTaskError
from kgrl_drake.rl.envs import EnvRef, ResumableResets, make_task_env, register_task, resolve_env
from kgrl_drake.rl.episodes import (EpisodeAccumulator, EpisodeColumnsError, column_names,
                                    episode_columns, read_episodes, rows_to_csv, summarize)
from rl_helpers import TOY_TASK
from toy_env import ToyPassageEnv


def test_toy_env_passes_gymnasium_checks_and_declares_its_columns():
    env = make_task_env(TOY_TASK, "residual", env_kwargs={"max_steps": 7})
    check_env(env.unwrapped)
    assert list(episode_columns(env)) == ["wall_collisions", "constraint_violations",
                                          "obstacle_cost", "action_cost"]


def test_resolve_env_from_ids_tasks_and_custom_tasks():
    assert resolve_env("kgrl/NarrowPassage-Residual-v0") == EnvRef(
        "narrow-passage", "residual", "kgrl/NarrowPassage-Residual-v0")
    assert resolve_env("Narrow_Passage", "Safe_Residual").env_id == "kgrl/NarrowPassage-SafeResidual-v0"
    assert resolve_env(TOY_TASK, "kgrl") == EnvRef(TOY_TASK, "kgrl", None)
    assert resolve_env(TOY_TASK, "kgrl").hyperparams_key == TOY_TASK
    with pytest.raises(UnknownTaskError, match="task: unknown task 'foo'"):
        resolve_env("foo", "kgrl")
    with pytest.raises(UnknownTaskError, match="method: task 'narrow-passage' needs one of"):
        resolve_env("narrow-passage")


def test_episode_columns_reduce_as_declared_and_round_trip_exactly():
    columns = {"hits": ("collisions", "last"), "peak": ("force", "max"),
               "mean_force": ("force", "mean"), "cost": ("r_o", "sum")}
    acc = EpisodeAccumulator(columns)
    steps = [(1.0, {"collisions": 0, "force": 2.0, "r_o": -0.1}),
             (2.5, {"collisions": 1, "force": 5.0, "r_o": 0.0}),
             (0.5, {"collisions": 1, "force": 1.0, "r_o": -0.2, "is_success": True})]
    for reward, info in steps:
        acc.add_step(reward, info)
    row = acc.finish(0, steps[-1][1])
    assert row == {"episode": 0, "success": 1, "return": 4.0, "length": 3, "hits": 1,
                   "peak": 5.0, "mean_force": pytest.approx(8 / 3), "cost": pytest.approx(-0.3)}
    text = rows_to_csv([row], column_names(columns))
    assert text.splitlines()[0] == "episode,success,return,length,hits,peak,mean_force,cost"
    assert text.splitlines()[1].startswith("0,1,4.0,3,1,5.0,")
    summary = summarize([row], columns)
    assert summary["hits_total"] == 1 and summary["peak_mean"] == 5.0
    assert summary["cost_mean"] == pytest.approx(-0.3)
    with pytest.raises(EpisodeColumnsError, match="info: missing key 'force'"):
        acc.add_step(0.0, {"collisions": 0, "r_o": 0.0})


@pytest.mark.parametrize("cell", ["oops", "nan", "inf", "-Infinity"])
def test_read_episodes_names_the_bad_cell(tmp_path, cell):
    path = tmp_path / "episodes.csv"
    path.write_text(f"episode,success,return,length,force\n0,1,2.0,3,0.5\n1,1,{cell},3,0.5\n")
    with pytest.raises(ValueError, match=rf"episodes.csv:3: column return: not a finite number: '{cell}'"):
        read_episodes(path)
    path.write_text(f"episode,success,return,length,force\n0,1,2.0,3,{cell}\n")
    with pytest.raises(ValueError, match=rf"episodes.csv:2: column force: not a finite number"):
        read_episodes(path)


@pytest.mark.parametrize("declared, match", [
    ({"return": ("r", "sum")}, "bad column name 'return'"),
    ({"x": ("r", "median")}, r"episode_columns\['x'\]: must be \(info key, one of"),
    ([("x", "r")], "must map column names"),
])
def test_bad_episode_column_declarations_are_named(declared, match):
    class Env(ToyPassageEnv):
        episode_columns = declared

    with pytest.raises(EpisodeColumnsError, match=match):
        episode_columns(Env())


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
    np.testing.assert_array_equal(other.last_reset_obs, first)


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
    for task in (":", "toy_env:", ":make"):
        with pytest.raises(ValueError, match=rf"^task '{task}': expected module:factory"):
            make_task_env(task, "kgrl")
    # A callable that is not an env factory (json.loads takes no `seed`).
    with pytest.raises(ValueError, match=r"^task 'json:loads': the factory failed on \(method, "
                                         r"seed=\.\.\., \*\*env_kwargs\): .*'seed'; an env "
                                         r"factory takes \(method, \*, seed=None, \*\*env_kwargs\)$"):
        make_task_env("json:loads", "kgrl", seed=0)


@pytest.mark.parametrize("key", ["seed", "method"])
def test_the_runs_own_settings_are_not_env_keywords(key):
    from kgrl_drake.rl.envs import make_task_env

    with pytest.raises(ValueError, match=rf"^env_kwargs.{key}: set by the run \(--{key}\)"):
        make_task_env("narrow-passage", "kgrl", seed=0, env_kwargs={key: 3})
