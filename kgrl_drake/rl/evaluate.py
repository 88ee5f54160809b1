"""Evaluate a trained run's latest policy on fresh episodes of its own env.

The env is rebuilt from the run's ``config.yaml`` (task, method, ``env_kwargs``) and
seeded with ``seed`` (default: the training seed + 100000, so the evaluation episodes are
not the training ones). Results go to ``<run>/eval.json`` and ``<run>/eval_episodes.csv``
in the columns of ``episodes.csv`` (the env's declared episode columns).
"""
from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from kgrl_drake.fileio import atomic_write_text
from kgrl_drake.kmp._checks import check_seed
from kgrl_drake.rl import checkpoint as ckpt
from kgrl_drake.rl.algos import algo_class, is_integer
from kgrl_drake.rl.config import load_config
from kgrl_drake.rl.envs import make_task_env
from kgrl_drake.rl.episodes import (EpisodeAccumulator, column_names, episode_columns, summarize,
                                    write_episodes)

EVAL_SEED_OFFSET = 100_000


def latest_model(run_dir: str | Path) -> Path:
    """``<run>/model.zip`` when training finished, else the newest intact checkpoint's model."""
    run_dir = Path(run_dir)
    final = run_dir / "model.zip"
    if final.is_file():
        return final
    for _, path in reversed(ckpt.list_checkpoints(run_dir / "checkpoints")):
        if ckpt.verify(path) is None:
            return path / "model.zip"
    raise FileNotFoundError(f"{run_dir} has no model.zip and no intact checkpoint to evaluate")


def evaluate(run_dir: str | Path, episodes: int = 10, deterministic: bool = False,
             seed: int | None = None, write: bool = True) -> dict[str, Any]:
    """Roll out the latest policy of ``run_dir`` for ``episodes`` episodes.

    Returns ``{"model", "episodes", "deterministic", "seed", "summary", "rows", ...}``; the
    summary has the success rate, return and the env's declared columns.
    """
    import torch

    if not is_integer(episodes, 1):
        raise ValueError(f"episodes: must be an integer >= 1, got {episodes!r}")
    if not isinstance(deterministic, bool):  # "no" would be taken as true
        raise ValueError(f"deterministic: must be true or false, got {deterministic!r}")
    check_seed("seed", seed, allow_none=True)
    run_dir = Path(run_dir)
    config_path = run_dir / "config.yaml"
    config = load_config(config_path)
    model_path = latest_model(run_dir)
    torch.set_num_threads(1)
    model = algo_class(config["algo"]).load(model_path, device="cpu")
    eval_seed = int(config["seed"]) + EVAL_SEED_OFFSET if seed is None else int(seed)
    env = make_task_env(config["task"], config["method"], seed=eval_seed,
                        env_kwargs=config["hyperparams"].get("env_kwargs") or {},
                        source=str(config_path))
    columns = episode_columns(env)
    acc = EpisodeAccumulator(columns)
    rows = []
    # One explicit seed per episode, drawn from the eval seed: episode i's start is fixed
    # by (seed, i) whatever the env does with its RNG in between.
    episode_seeds = np.random.default_rng(eval_seed).integers(0, 2**31 - 1, size=episodes)
    started = time.perf_counter()
    try:
        for episode in range(episodes):
            obs, _ = env.reset(seed=int(episode_seeds[episode]))
            while True:
                action, _ = model.predict(obs, deterministic=deterministic)
                obs, reward, terminated, truncated, info = env.step(action)
                acc.add_step(float(reward), info)
                if terminated or truncated:
                    rows.append(acc.finish(episode, info))
                    break
    finally:
        env.close()
    result = {
        "run": str(run_dir), "model": str(model_path), "task": config["task"],
        "env_id": config.get("env_id"), "method": config["method"], "episodes": episodes,
        "deterministic": deterministic, "seed": eval_seed,
        "wall_time_s": time.perf_counter() - started,
        "summary": summarize(rows, columns), "rows": rows,
    }
    if write:
        write_episodes(run_dir / "eval_episodes.csv", rows, column_names(columns))
        atomic_write_text(run_dir / "eval.json",
                          json.dumps({k: v for k, v in result.items() if k != "rows"}, indent=1))
    return result
