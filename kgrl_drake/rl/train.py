"""Resumable training on SB3's own loop, counted in episodes (paper §IV, Algorithm 1's outer loop).

:func:`train` builds the run's env and algorithm (TQC with the paper's settings by
default) and calls ``model.learn(..., reset_num_timesteps=False)`` with
:class:`~kgrl_drake.rl.callbacks.EpisodeBoundaries`, which writes the per-episode table,
takes checkpoints at episode boundaries and stops after the last episode. The three
methods of a task get the same settings; only the env's action wiring differs.

A rerun on the same folder resumes from the newest intact checkpoint (a damaged one is
reported and skipped) and continues exactly where the uninterrupted run would be: its
``episodes.csv`` is byte-identical (the tests kill a run with SIGKILL to check it).

Outputs in the run folder: ``config.yaml`` (zoo-format hyperparameters + the run's
settings, scenario and versions; written once the run has started), ``episodes.csv``
(:mod:`kgrl_drake.rl.episodes`), ``monitor.csv`` (SB3's Monitor, with the task's info
keys), ``tb/`` (TensorBoard: SB3's ``rollout/``, ``time/``, ``train/`` tags and the
episode columns as ``episode/<column>``), ``checkpoints/``, ``progress.json`` and, when
done, ``model.zip``.
"""
from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Mapping

from kgrl_drake.fileio import atomic_path, atomic_write_text
from kgrl_drake.rl import checkpoint as ckpt
from kgrl_drake.rl.algos import DEFAULT_ALGO, AlgoError, algo_class, build_model, check_kwargs
from kgrl_drake.rl.config import (algo_kwargs, check_resume_config, collect_versions,
                                  config_source, load_config, resolve_config, save_config,
                                  scenario_record)
from kgrl_drake.rl.envs import ResumableResets, make_task_env
from kgrl_drake.rl.episodes import (column_names, episode_columns, read_episodes, summarize,
                                    write_episodes)

DEFAULT_CHECKPOINT_EVERY = 5
#: ``learn()``'s step budget when the run is counted in episodes: the callback stops it.
EPISODE_RUN_BUDGET = 2**40


class RunDirError(ValueError):
    """``--out`` cannot hold this run (a file, an unwritable folder, a foreign folder, a run
    whose checkpoints are all damaged)."""


class RunDirInUseError(RuntimeError):
    """Another process is training into the same run folder."""


def _stderr(message: str) -> None:
    print(f"kgrl train: {message}", file=sys.stderr, flush=True)


def train(task: str, method: str | None, episodes: int | None, seed: int, out_dir: str | Path,
          hyperparams: str | Path | Mapping[str, Any] | None = None,
          overrides: list[str] | Mapping[str, Any] | None = None, progress: bool = True,
          checkpoint_every: int | None = None, keep_checkpoints: int = 2,
          algo: str = DEFAULT_ALGO, log: Callable[[str], None] | None = None) -> Path:
    """Train for ``episodes`` episodes into ``out_dir``; resume if it holds the same run.

    Args:
        task: a gymnasium id (``kgrl/NarrowPassage-KGRL-v0``; ``method`` None), a task
            (``narrow-passage``, ``bnc``), a :func:`~kgrl_drake.rl.envs.register_task`
            name, or ``"module:factory"``.
        method: ``kgrl``, ``residual`` or ``safe-residual`` (those the task registers).
        episodes: total episodes of the run (a resumed run trains the missing ones, a
            larger number extends it, a smaller one is a no-op); None trains the
            section's ``n_timesteps`` env steps, as the zoo does.
        seed: seeds Python, NumPy, torch, the action space and the env's first reset.
        out_dir: the run folder.
        hyperparams: zoo-format YAML path (a run's ``config.yaml`` too), a mapping (the
            section itself), or None for the task's file in ``hyperparams/``.
        overrides: ``["key.sub=value", ...]`` or a mapping.
        progress: show a tqdm bar over episodes.
        checkpoint_every: episodes between checkpoints (default 5); the last episode is
            always checkpointed.
        algo: a name in :data:`kgrl_drake.rl.algos.ALGOS`.
        log: where notes go (resumed from which checkpoint, a damaged one skipped);
            default stderr.

    Raises:
        ConfigMismatchError: ``out_dir`` holds a run with other settings (names the
            differing fields).
        RunDirError, RunDirInUseError: ``out_dir`` cannot be used.
    """
    log = log or _stderr
    if not isinstance(out_dir, (str, os.PathLike)) or not str(out_dir):
        raise RunDirError(f"out: expected a folder path, got {out_dir!r}")
    out_dir = Path(out_dir)
    every = DEFAULT_CHECKPOINT_EVERY if checkpoint_every is None else checkpoint_every
    if isinstance(keep_checkpoints, bool) or not isinstance(keep_checkpoints, int) or keep_checkpoints < 1:
        # Checked here, not when the first checkpoint is written after episodes of work.
        raise ValueError(f"keep_checkpoints: must be an integer >= 1, got {keep_checkpoints!r}")
    config = resolve_config(task, method, seed, episodes=episodes, hyperparams=hyperparams,
                            overrides=overrides, checkpoint_every=every, algo=algo)
    if out_dir.exists() and not out_dir.is_dir():
        raise RunDirError(f"out: {out_dir} is a file, not a run folder")
    _check_run_layout(out_dir)
    config_path = out_dir / "config.yaml"
    saved = load_config(config_path) if config_path.exists() else None
    if saved is not None and saved.get("legacy"):
        raise RunDirError(f"out: {out_dir} was written by an earlier kgrl train (flat "
                          "config.yaml): it can be plotted and evaluated, not resumed; "
                          "use a new --out")
    if saved is not None:
        # The settings known before the env is built; the scenario is compared later.
        later = ("scenario", "scenario_sha256", "episode_columns")
        check_resume_config({k: v for k, v in saved.items() if k not in later}, config, out_dir)
        done = _episodes_done(out_dir)
        if episodes is not None and done >= episodes:
            _finish_from_checkpoint(out_dir, done)
            read_episodes(out_dir / "episodes.csv")  # a broken file is the one message
            log(f"{out_dir} already has {done} episodes (asked for {episodes}): nothing to "
                "train, nothing changed")
            return out_dir
    elif out_dir.is_dir() and any(p.name != ".lock" for p in out_dir.iterdir()):
        # Not a run of ours (no config.yaml): training would overwrite or delete its files.
        raise RunDirError(f"out: {out_dir} is not empty and holds no kgrl train run "
                          "(no config.yaml); use a new or empty --out")
    created = not out_dir.exists()
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise RunDirError(f"out: cannot create {out_dir} ({err.strerror})") from None
    lock = _lock_run_dir(out_dir)
    try:
        return _train_locked(config, saved, out_dir, progress, every, keep_checkpoints, log)
    except BaseException:
        # A first run that was refused or failed before its first checkpoint leaves no
        # config.yaml behind, so the corrected command is not refused as a mismatch.
        if saved is None and not ckpt.list_checkpoints(out_dir / "checkpoints"):
            if created:
                shutil.rmtree(out_dir, ignore_errors=True)
            else:  # the folder was empty before this run: empty it again
                for child in out_dir.iterdir():
                    if child.name != ".lock":
                        shutil.rmtree(child) if child.is_dir() else child.unlink()
        raise
    finally:
        lock.close()


#: What a run folder holds, folders and files: a damaged layout is refused before training.
_RUN_FOLDERS = ("checkpoints", "tb")
_RUN_FILES = ("config.yaml", "episodes.csv", "model.zip", "monitor.csv", "progress.json")


def _check_run_layout(out_dir: Path) -> None:
    for name in _RUN_FOLDERS:
        if (out_dir / name).exists() and not (out_dir / name).is_dir():
            raise RunDirError(f"out: {out_dir / name} is a file, expected a folder")
    for name in _RUN_FILES:
        if (out_dir / name).is_dir():
            raise RunDirError(f"out: {out_dir / name} is a folder, expected a file")
    # A resumed run writes in each of these (its files are replaced atomically, inside
    # their folder). Tried with a real file, not os.access: root passes os.access on a
    # read-only mount or an immutable folder, and the run then failed after an episode.
    for folder in (out_dir, *(out_dir / name for name in _RUN_FOLDERS)):
        if folder.is_dir():
            try:
                tempfile.TemporaryFile(dir=folder).close()
            except OSError as err:
                raise RunDirError(f"out: cannot write in {folder} ({err.strerror})") from None


def _lock_run_dir(out_dir: Path):
    """An exclusive lock on the run folder (released by the OS if the process is killed)."""
    import fcntl

    try:
        handle = (out_dir / ".lock").open("w")
    except OSError as err:
        raise RunDirError(f"out: cannot write {out_dir / '.lock'} ({err.strerror})") from None
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        handle.close()
        raise RunDirInUseError(f"{out_dir} is in use by another `kgrl train` process") from None
    return handle


def _episodes_done(out_dir: Path) -> int:
    """Episodes in the newest checkpoint that verifies (0 if none)."""
    for episode, path in reversed(ckpt.list_checkpoints(out_dir / "checkpoints")):
        if ckpt.verify(path) is None:
            return episode
    return 0


def _finish_from_checkpoint(out_dir: Path, done: int) -> None:
    """A run killed after its last checkpoint but before ``model.zip``: copy it out."""
    final = out_dir / "model.zip"
    if not final.is_file():
        with atomic_path(final) as tmp:
            shutil.copyfile(out_dir / "checkpoints" / ckpt.checkpoint_name(done) / "model.zip", tmp)


def _wait_past_newest_event_file(folder: Path) -> None:
    """Sleep (under a second) until a new event file's name sorts after every old one.

    TensorBoard reads a folder's event files in name order, and a purge only hides
    events read before it. The name starts with the creation second, then host and
    pid, so a rerun in the same second as the killed run could sort first (a smaller
    pid) and the killed run's events after the checkpoint would show again.
    """
    fields = (p.name.split(".") for p in folder.glob("events.out.tfevents.*"))
    newest = max((int(f[3]) for f in fields if f[3].isdigit()), default=None)
    if newest is not None:
        time.sleep(max(0.0, newest + 1 - time.time()))


def _tensorboard_logger(folder: Path, purge_step: int | None):
    """SB3's Logger with a TensorBoard writer that hides events from ``purge_step`` on.

    A resumed run redoes the steps after its checkpoint; ``SummaryWriter(purge_step=)``
    makes TensorBoard drop the killed run's events for them, so no episode shows twice.
    """
    from stable_baselines3.common.logger import Logger, TensorBoardOutputFormat
    from torch.utils.tensorboard import SummaryWriter

    if purge_step is not None:
        _wait_past_newest_event_file(folder)

    class ResumedTensorBoard(TensorBoardOutputFormat):
        def __init__(self) -> None:  # SB3's __init__ opens a writer without purge_step
            self.writer = SummaryWriter(log_dir=str(folder), purge_step=purge_step)
            self._is_closed = False

    return Logger(str(folder), [ResumedTensorBoard()])


def _monitor_keys(columns: Mapping[str, tuple[str, str]]) -> tuple[str, ...]:
    """Monitor records the last step's info: ``is_success`` and the counted columns."""
    keys = ["is_success"] + [key for key, reduction in columns.values() if reduction == "last"]
    return tuple(dict.fromkeys(keys))


def _resume_monitor(path: Path, episodes: int, keys: tuple[str, ...], log: Callable[[str], None]) -> bool:
    """Cut ``monitor.csv`` back to Monitor's two header lines and the first ``episodes``
    rows, and say whether Monitor may append to it. A file that is not Monitor's (another
    header, a row that does not parse) is set aside as ``monitor.damaged-N.csv`` rather than
    appended to, and a missing one is started afresh: SB3's Monitor writes its header only
    when it starts a file."""
    if not path.is_file():
        return False
    lines = path.read_text(errors="replace").splitlines(keepends=True)
    kept = lines[:2 + episodes]
    if _is_monitor_log(kept, ("r", "l", "t", *keys), episodes):
        atomic_write_text(path, "".join(kept))
        return True
    n = 1
    while (aside := path.with_name(f"monitor.damaged-{n}.csv")).exists():
        n += 1
    path.rename(aside)
    log(f"{path} is not the log SB3's Monitor wrote for these {episodes} episodes: "
        f"set aside as {aside.name}, and a new one is started")
    return False


def _is_monitor_log(lines: list[str], fields: tuple[str, ...], episodes: int) -> bool:
    """Monitor's JSON comment line, its CSV header ``fields``, then ``episodes`` rows
    whose return, length and time parse."""
    if len(lines) != 2 + episodes or not lines[0].startswith("#"):
        return False
    try:
        json.loads(lines[0][1:])
        header, *rows = csv.reader(lines[1:])
        return tuple(header) == fields and all(
            len(row) == len(fields) and all(math.isfinite(float(v)) for v in row[:3]) for row in rows)
    except ValueError:  # the JSON, or a number that does not parse (csv.Error is one too)
        return False


def _train_locked(config: dict[str, Any], saved: dict[str, Any] | None, out_dir: Path,
                  progress: bool, every: int, keep: int, log: Callable[[str], None]) -> Path:
    import torch
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv
    from tqdm.auto import tqdm

    from kgrl_drake.rl.callbacks import EpisodeBoundaries, elapsed_clock, restore_rngs, resume

    # Reproducible reductions, and trials share the cores: one thread per trial by default; a sweep sets OMP_NUM_THREADS to its --cpus-per-trial.
    torch.set_num_threads(max(1, int(os.environ.get("OMP_NUM_THREADS", "1") or 1)))
    hp, seed, episodes = config["hyperparams"], config["seed"], config["episodes"]
    cls = algo_class(config["algo"])
    kwargs = algo_kwargs(hp)
    source = config_source(config)
    check_kwargs(cls, kwargs, source)
    env = make_task_env(config["task"], config["method"], seed=seed, env_kwargs=hp["env_kwargs"],
                        source=source)
    columns = episode_columns(env)
    scenario, digest = scenario_record(env)
    config = {**config, "episode_columns": {k: list(v) for k, v in columns.items()},
              "scenario": scenario, "scenario_sha256": digest, "versions": collect_versions()}
    if saved is not None:
        check_resume_config(saved, config, out_dir, log=log)
    resets = ResumableResets(env)

    ckpt_root = out_dir / "checkpoints"
    ckpt.remove_stale_temporaries(ckpt_root)
    device = kwargs["device"]

    def load(path: Path):
        model = cls.load(path / "model.zip", device=device)
        model.load_replay_buffer(path / "replay_buffer.pkl")
        return model, ckpt.load_state(path)

    had_checkpoints = bool(ckpt.list_checkpoints(ckpt_root)) or any(ckpt_root.glob("damaged_*"))
    found = ckpt.newest_intact(ckpt_root, load, log) if saved is not None else None
    if saved is not None and found is None:
        # Starting over would overwrite the episodes, model and logs of a run that got as
        # far as a checkpoint or its end (a run killed before both is replayed from its
        # seed); that is the user's call, not ours.
        finished = (out_dir / "model.zip").is_file()
        if had_checkpoints or finished:
            why = ("the damaged ones are set aside as checkpoints/damaged_*" if had_checkpoints
                   else "the run finished, and its checkpoints/ are gone")
            raise RunDirError(f"out: {out_dir} has no intact checkpoint to resume from ({why}), "
                              "and a new run would overwrite its episodes.csv, model.zip and "
                              "tb/; use a new --out, or delete the folder to start over")
        log(f"{out_dir} has no intact checkpoint: starting the run over")
    rows: list[dict[str, Any]] = list(found[1][1]["rows"]) if found else []
    # The run has started: config.yaml comes before any other output, so a run killed from
    # here on leaves a folder that reads as a run (a failure is cleaned up by train()).
    save_config(config, out_dir / "config.yaml")
    monitor_path = out_dir / "monitor.csv"
    tb_dir = out_dir / "tb"
    monitor_keys = _monitor_keys(columns)
    if found is None:
        shutil.rmtree(tb_dir, ignore_errors=True)
        append = False
    else:
        append = _resume_monitor(monitor_path, len(rows), monitor_keys, log)
    venv = DummyVecEnv([lambda: Monitor(resets, filename=str(monitor_path),
                                        info_keywords=monitor_keys, override_existing=not append)])
    step = None
    if found is None:
        model = build_model(cls, hp["policy"], venv, seed, kwargs, source)
        model.set_logger(_tensorboard_logger(tb_dir, None))
        wall_before = 0.0
    else:
        path, (model, state) = found
        model.set_logger(_tensorboard_logger(tb_dir, model.num_timesteps))
        restore_rngs(model, resets, state["rngs"])
        model.set_env(venv, force_reset=True)
        step = state["step"]
        resume(model, step)
        wall_before = float(state["wall_time_s"])
        log(f"resuming {out_dir} from checkpoints/{path.name} (episode {len(rows)}, "
            f"{model.num_timesteps} steps)")

    csv_path = out_dir / "episodes.csv"
    names = column_names(columns)
    write_episodes(csv_path, rows, names)  # drops rows a killed run wrote after its checkpoint
    wall_time = elapsed_clock(wall_before)
    bar = tqdm(total=episodes, initial=len(rows), unit="ep", dynamic_ncols=True,
               desc=f"{config['method']} seed {seed}", disable=not progress)

    def write_progress(finished: bool) -> None:
        atomic_write_text(out_dir / "progress.json", json.dumps({
            "episodes_done": len(rows), "episodes": episodes, "num_timesteps": model.num_timesteps,
            "wall_time_s": wall_time(), "finished": finished}, indent=1))

    def on_episode(row: dict[str, Any]) -> None:
        bar.update(1)
        recent = rows[-10:]
        bar.set_postfix(success10=f"{sum(r['success'] for r in recent) / len(recent):.2f}",
                        ret=f"{row['return']:.1f}")
        if len(rows) % every == 0:
            write_progress(finished=False)

    callback = EpisodeBoundaries(columns=columns, rows=rows, episodes=episodes, csv_path=csv_path,
                                 checkpoint_root=ckpt_root, checkpoint_every=every,
                                 keep_checkpoints=keep, resets=resets, on_episode=on_episode,
                                 wall_time=wall_time, resumed_step=step)
    budget = EPISODE_RUN_BUDGET if episodes is not None else hp["n_timesteps"] - model.num_timesteps
    try:
        if budget > 0:
            model.learn(total_timesteps=budget, callback=callback, log_interval=1,
                        reset_num_timesteps=False)
    except MemoryError as err:  # SB3 draws each batch whole at the first gradient step
        raise AlgoError(f"{source}: batch_size: {model.batch_size!r} transitions do not fit "
                        f"in memory ({err})") from None
    except KeyError as err:
        # SB3's Monitor reads these from the info of an episode's last step; a custom
        # task's env that leaves one out failed there with a bare KeyError.
        if err.args and err.args[0] in monitor_keys:
            raise ValueError(f"task {config['task']!r}: the env's info at the end of an episode "
                             f"has no {err.args[0]!r} (SB3's success flag and the env's "
                             f"declared episode columns go there)") from None
        raise
    finally:
        bar.close()
        with contextlib.suppress(Exception):
            model.logger.close()
        venv.close()
    with atomic_path(out_dir / "model.zip") as tmp:
        model.save(tmp)
    write_progress(finished=True)
    return out_dir


def run_summary(out_dir: str | Path) -> dict[str, Any]:
    """Summary of a run folder's ``episodes.csv`` (by its declared columns) and progress."""
    out_dir = Path(out_dir)
    config = load_config(out_dir / "config.yaml")
    columns = {k: tuple(v) for k, v in (config.get("episode_columns") or {}).items()}
    summary = summarize(read_episodes(out_dir / "episodes.csv"), columns)
    progress_path = out_dir / "progress.json"
    if progress_path.is_file():
        with contextlib.suppress(ValueError, KeyError):
            summary["wall_time_s"] = json.loads(progress_path.read_text())["wall_time_s"]
    return summary
