"""The callback that turns SB3's ``learn()`` into a resumable, episode-counted run.

:class:`EpisodeBoundaries` is called by ``OffPolicyAlgorithm.collect_rollouts`` after every
env step. At the end of each episode it

- appends the episode's row to ``episodes.csv`` (:mod:`kgrl_drake.rl.episodes`) and
  records it in TensorBoard as ``episode/<column>``, beside SB3's own
  ``rollout/ep_rew_mean``, ``rollout/success_rate`` and ``time/fps``, which SB3 dumps at the
  same step;
- every ``checkpoint_every`` episodes, and at the last one, saves a checkpoint like
  ``CheckpointCallback(save_replay_buffer=True)`` does, plus the RNG states;
- after the last episode, stops ``learn()`` at the next step.

Exactness. SB3 calls the callback *before* it stores the step's transition in the replay
buffer and updates its episode statistics. A checkpoint therefore also holds that step
(the observation it started from, action, reward, next observation, infos) and how many
steps of the current ``train_freq`` chunk have been collected. :func:`resume` adds the
stored step to the buffer and statistics, runs the gradient steps if the chunk ended
there, and shortens the first chunk to what is left of it, so the resumed run continues
exactly on the uninterrupted run's schedule, with the same RNG states.
"""
from __future__ import annotations

import copy
import random
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.type_aliases import TrainFreq, TrainFrequencyUnit

from kgrl_drake.rl import checkpoint as ckpt
from kgrl_drake.rl.envs import ResumableResets
from kgrl_drake.rl.episodes import EpisodeAccumulator, column_names, write_episodes


class NotResumableError(ValueError):
    """The env's reset does not repeat from its RNG state, so a run cannot be resumed."""


def capture_rngs(model, resets: ResumableResets) -> dict[str, Any]:
    import torch

    return {
        "python": random.getstate(),
        "numpy": np.random.get_state(),
        "torch": torch.get_rng_state(),
        "action_space": copy.deepcopy(model.action_space.np_random.bit_generator.state),
        "env_pre_reset": resets.pre_reset_rng_state,
    }


def restore_rngs(model, resets: ResumableResets, rngs: dict[str, Any]) -> None:
    import torch

    random.setstate(rngs["python"])
    np.random.set_state(rngs["numpy"])
    torch.set_rng_state(rngs["torch"])
    model.action_space.np_random.bit_generator.state = copy.deepcopy(rngs["action_space"])
    resets.restore_pre_reset_state(rngs["env_pre_reset"])


class EpisodeBoundaries(BaseCallback):
    """Episode rows, TensorBoard metrics, checkpoints and the episode budget (see module)."""

    def __init__(self, *, columns: dict[str, tuple[str, str]], rows: list[dict[str, Any]],
                 episodes: int | None, csv_path: Path, checkpoint_root: Path,
                 checkpoint_every: int, keep_checkpoints: int, resets: ResumableResets,
                 on_episode: Callable[[dict[str, Any]], None], wall_time: Callable[[], float],
                 resumed_step: dict[str, Any] | None = None):
        super().__init__(verbose=0)
        self.columns = columns
        self.names = column_names(columns)
        self.rows = rows
        self.episodes = episodes
        self.csv_path = csv_path
        self.checkpoint_root = checkpoint_root
        self.every = checkpoint_every
        self.keep = keep_checkpoints
        self.resets = resets
        self.on_episode = on_episode
        self.wall_time = wall_time
        self.resumed_step = resumed_step
        self.acc = EpisodeAccumulator(columns)
        self.chunk_steps = 0
        self.chunk_episodes = 0
        self.full_train_freq: TrainFreq | None = None
        self._stop = False

    # ---- SB3 hooks ------------------------------------------------------------------
    def _on_training_start(self) -> None:
        self.full_train_freq = self.resumed_step["train_freq"] if self.resumed_step else self.model.train_freq
        if self.resumed_step is not None:
            expected = self.resumed_step["new_obs"][0]
            if not np.allclose(self.resets.last_reset_obs, expected, rtol=0, atol=1e-12):
                raise NotResumableError(
                    f"cannot resume: the env's reset is not reproducible from its RNG state "
                    f"(first obs {self.resets.last_reset_obs} vs saved {expected}); the env must "
                    f"draw its randomness from env.np_random")
            # The checkpointed episode's TensorBoard dump, which the killed run may not
            # have written (its events from this step on were purged).
            self._record(self.rows[-1])
            self.model.dump_logs()
        self.chunk_steps = self.resumed_step["chunk_steps"] if self.resumed_step else 0
        self.chunk_episodes = self.resumed_step["chunk_episodes"] if self.resumed_step else 0

    def _on_rollout_start(self) -> None:
        if self.resumed_step is not None:  # the shortened first chunk continues a saved one
            self.resumed_step = None
            return
        self.chunk_steps = 0
        self.chunk_episodes = 0

    def _on_rollout_end(self) -> None:
        self.model.train_freq = self.full_train_freq

    def _on_step(self) -> bool:
        if self._stop:
            return False  # the step after the last episode: nothing of it is kept
        self.chunk_steps += 1
        info = self.locals["infos"][0]
        self.acc.add_step(float(self.locals["rewards"][0]), info)
        if not bool(self.locals["dones"][0]):
            return True
        self.chunk_episodes += 1
        row = self.acc.finish(len(self.rows), info)
        self.rows.append(row)
        write_episodes(self.csv_path, self.rows, self.names)
        self._record(row)  # dumped by SB3's dump_logs right after this step
        done = self.episodes is not None and len(self.rows) >= self.episodes
        if len(self.rows) % self.every == 0 or done:
            self._checkpoint()
        self.on_episode(row)
        self._stop = done
        return True

    # ---- helpers --------------------------------------------------------------------
    def _record(self, row: dict[str, Any]) -> None:
        for name in self.names[1:]:
            self.logger.record(f"episode/{name}", row[name])

    def _checkpoint(self) -> None:
        loc = self.locals
        step = {
            # The observation the step started from (SB3 stores it with the transition).
            "obs": np.array(self.model._last_obs, copy=True),
            "buffer_actions": np.array(loc["buffer_actions"], copy=True),
            "new_obs": np.array(loc["new_obs"], copy=True),
            "rewards": np.array(loc["rewards"], copy=True),
            "dones": np.array(loc["dones"], copy=True),
            "infos": copy.deepcopy(loc["infos"]),
            "chunk_steps": self.chunk_steps, "chunk_episodes": self.chunk_episodes,
            "train_freq": self.full_train_freq,
        }
        state = {"rows": self.rows, "step": step, "rngs": capture_rngs(self.model, self.resets),
                 "wall_time_s": self.wall_time(), "episodes": len(self.rows)}
        # The earlier episodes' TensorBoard events go to disk before the checkpoint that
        # counts them: the writer queues events for up to 2 minutes, and a run killed after
        # the checkpoint would lose them (a resume re-records only this episode's).
        for output in self.logger.output_formats:
            writer = getattr(output, "writer", None)
            if writer is not None:
                writer.flush()
        ckpt.save_checkpoint(self.checkpoint_root, len(self.rows), self.model, state, keep=self.keep)


def resume(model, step: dict[str, Any]) -> None:
    """Finish the checkpointed step as SB3 would have (see the module docstring)."""
    next_obs = np.array(step["new_obs"], copy=True)
    for i, done in enumerate(step["dones"]):
        if done and step["infos"][i].get("terminal_observation") is not None:
            next_obs[i] = step["infos"][i]["terminal_observation"]
    model.replay_buffer.add(step["obs"], next_obs, step["buffer_actions"], step["rewards"],
                            step["dones"], step["infos"])
    for info, done in zip(step["infos"], step["dones"]):
        if info.get("episode") is not None:
            model.ep_info_buffer.extend([info["episode"]])
        if done and info.get("is_success") is not None:
            model.ep_success_buffer.append(info["is_success"])
    freq: TrainFreq = step["train_freq"]
    collected = step["chunk_steps"] if freq.unit == TrainFrequencyUnit.STEP else step["chunk_episodes"]
    left = freq.frequency - collected
    if left > 0:
        model.train_freq = TrainFreq(left, freq.unit)  # EpisodeBoundaries restores it
        return
    # The chunk ended with this step: learn() would train now, before collecting more.
    if model.num_timesteps > 0 and model.num_timesteps > model.learning_starts:
        gradient_steps = model.gradient_steps if model.gradient_steps >= 0 else step["chunk_steps"]
        if gradient_steps > 0:
            model.train(batch_size=model.batch_size, gradient_steps=gradient_steps)
    step["chunk_steps"] = step["chunk_episodes"] = 0


def elapsed_clock(before: float) -> Callable[[], float]:
    """Wall time of the run: ``before`` seconds plus this process's time since now."""
    started = time.perf_counter()
    return lambda: before + time.perf_counter() - started
