"""Resumable TQC training, counted in episodes (paper §IV-A, Algorithm 1's outer loop).

:func:`train` runs SB3-contrib's TQC with the run's hyperparameters on the task's env
for one method. The three methods (``kgrl``, ``residual``, ``safe-residual``) get the
same TQC settings; only the env's action wiring differs.

The loop is SB3's off-policy ``learn()`` unrolled one env step at a time: collect a step
(stored in the replay buffer), and after every ``train_freq`` steps, once
``num_timesteps > learning_starts``, run ``gradient_steps`` updates. It is the same
schedule as ``TQC.learn``, but it lets a checkpoint land exactly at an episode boundary,
after the terminal transition is stored and before the next action is chosen. A
checkpoint holds the model and optimizers, the replay buffer, the Python/NumPy/torch and
action-space RNG states, the env's RNG state from before the next episode's reset, the
number of steps since the last update, and the episode rows so far. Resuming restores all
of it, so a killed and resumed run continues the uninterrupted one (the tests check that
its ``episodes.csv`` is identical).

Outputs in the run folder: ``config.yaml`` (resolved config + versions),
``episodes.csv`` (:mod:`kgrl_drake.rl.episodes`), ``tb/`` (TensorBoard),
``checkpoints/``, ``progress.json`` and, when done, ``model.zip``.
"""
from __future__ import annotations

import json
import random
import time
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from kgrl_drake.rl import checkpoint as ckpt
from kgrl_drake.rl.config import (TQC_KEYS, check_resume_config, collect_versions, load_config,
                                  resolve_config, save_config)
from kgrl_drake.rl.episodes import EpisodeAccumulator, atomic_write_text, summarize, write_episodes
from kgrl_drake.rl.envs import ResumableResets, make_task_env

DEFAULT_CHECKPOINT_EVERY = 5
TB_LOG_NAME = "TQC"


def tqc_kwargs(hyperparams: Mapping[str, Any]) -> dict[str, Any]:
    """TQC constructor keyword arguments from a resolved hyperparameter section."""
    kwargs = {k: v for k, v in hyperparams.items() if k in TQC_KEYS and k != "policy"}
    if isinstance(kwargs.get("train_freq"), list):
        kwargs["train_freq"] = tuple(kwargs["train_freq"])
    kwargs.setdefault("device", "cpu")
    return kwargs


def _make_callback():
    from stable_baselines3.common.callbacks import BaseCallback

    class EpisodeRecorder(BaseCallback):
        """Sums each episode's rewards and cost terms from the step infos."""

        def __init__(self) -> None:
            super().__init__(verbose=0)
            self.acc = EpisodeAccumulator()
            self.finished: list[dict[str, Any]] = []

        def _on_step(self) -> bool:
            info = self.locals["infos"][0]
            self.acc.add_step(float(self.locals["rewards"][0]), info)
            if bool(self.locals["dones"][0]):
                self.finished.append(self.acc.finish(-1, info))  # numbered by train()
            return True

    return EpisodeRecorder()


def _capture_rngs(model, resets: ResumableResets) -> dict[str, Any]:
    import torch

    return {
        "python": random.getstate(),
        "numpy": np.random.get_state(),
        "torch": torch.get_rng_state(),
        "action_space": model.action_space.np_random.bit_generator.state,
        "env_pre_reset": resets.pre_reset_rng_state,
    }


def _restore_rngs(model, resets: ResumableResets, rngs: Mapping[str, Any]) -> None:
    import torch

    random.setstate(rngs["python"])
    np.random.set_state(rngs["numpy"])
    torch.set_rng_state(rngs["torch"])
    model.action_space.np_random.bit_generator.state = rngs["action_space"]
    resets.restore_pre_reset_state(rngs["env_pre_reset"])


def train(task: str, method: str, episodes: int, seed: int, out_dir: str | Path,
          hyperparams: str | Path | Mapping[str, Any] | None = None,
          overrides: list[str] | Mapping[str, Any] | None = None, progress: bool = True,
          checkpoint_every: int | None = None, keep_checkpoints: int = 2) -> Path:
    """Train TQC for ``episodes`` episodes into ``out_dir``; resume if it holds a run.

    Args:
        task: ``"narrow-passage"``, ``"bnc"``, a :func:`~kgrl_drake.rl.envs.register_task`
            name, or ``"module:factory"``.
        method: ``"kgrl"``, ``"residual"`` or ``"safe-residual"``.
        episodes: total episodes of the run (a resumed run trains the missing ones; a
            larger number than before extends it).
        seed: seeds Python, NumPy, torch, the action space and the env's first reset.
        out_dir: the run folder.
        hyperparams: YAML path, a mapping (the section itself), or None for
            ``hyperparams/<task>.yml``.
        overrides: ``["key=value", ...]`` or a mapping, dotted keys for nesting.
        progress: show a tqdm bar over episodes.
        checkpoint_every: episodes between checkpoints (default 5); the last episode is
            always checkpointed.

    Returns:
        ``out_dir`` as a Path.

    Raises:
        ConfigMismatchError: ``out_dir`` holds a run with other settings (names the
            differing fields).
    """
    out_dir = Path(out_dir)
    every = DEFAULT_CHECKPOINT_EVERY if checkpoint_every is None else checkpoint_every
    config = resolve_config(task, method, seed, episodes=episodes, hyperparams=hyperparams,
                            overrides=overrides, checkpoint_every=every)
    config["versions"] = collect_versions()
    config_path = out_dir / "config.yaml"
    if config_path.exists():
        check_resume_config(load_config(config_path), config, out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    lock = _lock_run_dir(out_dir)
    try:
        save_config(config, config_path)
        return _train_locked(config, out_dir, progress, every, keep_checkpoints)
    finally:
        lock.close()


class RunDirInUseError(RuntimeError):
    """Another process is training into the same run folder."""


def _lock_run_dir(out_dir: Path):
    """An exclusive lock on the run folder (released by the OS if the process is killed)."""
    import fcntl

    handle = (out_dir / ".lock").open("w")
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        handle.close()
        raise RunDirInUseError(f"{out_dir} is in use by another `kgrl train` process") from None
    return handle


def _train_locked(config: dict[str, Any], out_dir: Path, progress: bool, every: int,
                  keep_checkpoints: int) -> Path:
    import torch
    from sb3_contrib import TQC
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.type_aliases import TrainFreq, TrainFrequencyUnit
    from stable_baselines3.common.vec_env import DummyVecEnv
    from tqdm.auto import tqdm

    task, method, seed, episodes = config["task"], config["method"], config["seed"], config["episodes"]

    # One thread: reproducible reductions, and two runs can share two cores.
    torch.set_num_threads(1)
    hp = config["hyperparams"]
    resets_box: list[ResumableResets] = []

    def make() -> Any:
        env = ResumableResets(make_task_env(task, method, seed=seed, env_kwargs=hp["env_kwargs"]))
        resets_box.append(env)
        return Monitor(env)

    venv = DummyVecEnv([make])
    resets = resets_box[0]
    ckpt_root = out_dir / "checkpoints"
    ckpt.remove_stale_temporaries(ckpt_root)
    latest = ckpt.latest_checkpoint(ckpt_root)
    callback = _make_callback()
    csv_path = out_dir / "episodes.csv"
    max_steps = getattr(venv.envs[0].spec, "max_episode_steps", None) or 1000
    budget = episodes * max_steps

    if latest is None:
        model = TQC(hp["policy"], venv, seed=seed, tensorboard_log=str(out_dir / "tb"),
                    verbose=0, **tqc_kwargs(hp))
        rows: list[dict[str, Any]] = []
        steps_in_chunk = 0
        wall_before = 0.0
        model._setup_learn(budget, callback, reset_num_timesteps=True, tb_log_name=TB_LOG_NAME)
    else:
        state = ckpt.load_state(latest)
        model = TQC.load(latest / "model.zip", env=venv, device=tqc_kwargs(hp)["device"],
                         tensorboard_log=str(out_dir / "tb"))
        model.load_replay_buffer(latest / "replay_buffer.pkl")
        venv._reset_seeds()  # load() re-seeded the env; the resumed episode must not be.
        _restore_rngs(model, resets, state["rngs"])
        model._last_obs = venv.reset()
        model._last_episode_starts = np.ones((1,), dtype=bool)
        if not np.allclose(model._last_obs, state["last_obs"], rtol=0, atol=1e-12):
            raise RuntimeError(
                f"cannot resume {out_dir}: the env's reset is not reproducible from its RNG "
                f"state (first obs {model._last_obs[0]} vs saved {state['last_obs'][0]}); the "
                f"env must draw its randomness from env.np_random or implement "
                f"get_rng_state()/set_rng_state()")
        rows = list(state["rows"])
        steps_in_chunk = int(state["steps_in_chunk"])
        wall_before = float(state["wall_time_s"])
        model._setup_learn(budget, callback, reset_num_timesteps=False, tb_log_name=TB_LOG_NAME)
    write_episodes(csv_path, rows)  # drops rows a killed run wrote after its checkpoint

    one_step = TrainFreq(1, TrainFrequencyUnit.STEP)
    freq = model.train_freq.frequency
    started = time.perf_counter()

    def wall_time() -> float:
        return wall_before + time.perf_counter() - started

    def write_progress(finished: bool) -> None:
        atomic_write_text(out_dir / "progress.json", json.dumps({
            "episodes_done": len(rows), "episodes": episodes, "num_timesteps": model.num_timesteps,
            "wall_time_s": wall_time(), "finished": finished}, indent=1))

    bar = tqdm(total=episodes, initial=min(len(rows), episodes), unit="ep",
               desc=f"{method} seed {seed}", disable=not progress, dynamic_ncols=True)
    try:
        while len(rows) < episodes:
            model.collect_rollouts(venv, callback=callback, train_freq=one_step,
                                   replay_buffer=model.replay_buffer,
                                   action_noise=model.action_noise,
                                   learning_starts=model.learning_starts, log_interval=None)
            steps_in_chunk += 1
            if steps_in_chunk == freq:
                steps_in_chunk = 0
                if model.num_timesteps > model.learning_starts:
                    gradient_steps = model.gradient_steps if model.gradient_steps >= 0 else freq
                    if gradient_steps > 0:
                        model.train(batch_size=model.batch_size, gradient_steps=gradient_steps)
            for row in callback.finished:
                row["episode"] = len(rows)
                rows.append(row)
                for key in ("success", "return", "length", "wall_collisions",
                            "constraint_violations", "obstacle_cost", "action_cost"):
                    model.logger.record(f"episode/{key}", row[key])
                model.logger.dump(step=model.num_timesteps)
                write_episodes(csv_path, rows)
                bar.update(1)
                recent = rows[-10:]
                bar.set_postfix(success10=f"{sum(r['success'] for r in recent) / len(recent):.2f}",
                                ret=f"{row['return']:.1f}")
                if len(rows) % every == 0 or len(rows) == episodes:
                    state = {"rows": rows, "steps_in_chunk": steps_in_chunk,
                             "rngs": _capture_rngs(model, resets),
                             "last_obs": np.array(model._last_obs, copy=True),
                             "wall_time_s": wall_time(), "episodes": len(rows)}
                    ckpt.save_checkpoint(ckpt_root, len(rows), model, state, keep=keep_checkpoints)
                    write_progress(finished=False)
            callback.finished.clear()
    finally:
        bar.close()
        model.logger.close()
        venv.close()

    tmp_model = out_dir / ".model.tmp.zip"
    model.save(tmp_model)
    tmp_model.replace(out_dir / "model.zip")
    write_progress(finished=True)
    return out_dir


def run_summary(out_dir: str | Path) -> dict[str, Any]:
    """Summary of a run folder's ``episodes.csv`` plus its progress record."""
    from kgrl_drake.rl.episodes import read_episodes

    out_dir = Path(out_dir)
    summary = summarize(read_episodes(out_dir / "episodes.csv"))
    progress_path = out_dir / "progress.json"
    if progress_path.is_file():
        summary["wall_time_s"] = json.loads(progress_path.read_text())["wall_time_s"]
    return summary
