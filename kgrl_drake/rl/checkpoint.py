"""Checkpoints at episode boundaries: model, replay buffer, RNG states, episode counter.

Layout, under ``<run>/checkpoints/``::

    ep_000010/model.zip           SB3 model (policy, critics, targets, optimizers, ent coef)
    ep_000010/replay_buffer.pkl   SB3 replay buffer
    ep_000010/state.pkl           episode counter, RNG states, steps since the last update,
                                  the episode rows so far, accumulated wall time
    ep_000010/meta.json           {"episode": 10, "num_timesteps": ...}; written last

A checkpoint is built in a hidden temporary folder and renamed into place, so a kill
while saving leaves only complete checkpoints behind. The newest ``keep`` are kept.
"""
from __future__ import annotations

import json
import os
import pickle
import re
import shutil
from pathlib import Path
from typing import Any

CHECKPOINT_RE = re.compile(r"^ep_(\d{6,})$")


def checkpoint_name(episode: int) -> str:
    return f"ep_{episode:06d}"


def list_checkpoints(root: Path) -> list[tuple[int, Path]]:
    """Complete checkpoints under ``root``, oldest first, as ``(episode, path)``."""
    root = Path(root)
    if not root.is_dir():
        return []
    found = []
    for path in root.iterdir():
        match = CHECKPOINT_RE.match(path.name)
        if match and (path / "meta.json").is_file():
            found.append((int(match.group(1)), path))
    return sorted(found)


def latest_checkpoint(root: Path) -> Path | None:
    found = list_checkpoints(root)
    return found[-1][1] if found else None


def remove_stale_temporaries(root: Path) -> None:
    """Delete half-written checkpoints left by a killed run."""
    root = Path(root)
    if root.is_dir():
        for path in root.iterdir():
            if path.name.startswith(".tmp_"):
                shutil.rmtree(path, ignore_errors=True)


def save_checkpoint(root: Path, episode: int, model: Any, state: dict[str, Any],
                    keep: int = 2) -> Path:
    """Write checkpoint ``ep_<episode>`` atomically and prune to the newest ``keep``."""
    if keep < 1:
        raise ValueError(f"keep must be >= 1, got {keep}")
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    final = root / checkpoint_name(episode)
    tmp = root / f".tmp_{checkpoint_name(episode)}_{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    model.save(tmp / "model.zip")
    model.save_replay_buffer(tmp / "replay_buffer.pkl")
    with (tmp / "state.pkl").open("wb") as f:
        pickle.dump(state, f, protocol=pickle.HIGHEST_PROTOCOL)
    meta = {"episode": int(episode), "num_timesteps": int(model.num_timesteps)}
    (tmp / "meta.json").write_text(json.dumps(meta))
    if final.exists():
        # The same boundary saved again after a resume: the old copy is superseded.
        shutil.rmtree(final)
    os.replace(tmp, final)
    for _, old in list_checkpoints(root)[:-keep]:
        shutil.rmtree(old, ignore_errors=True)
    return final


def load_state(checkpoint: Path) -> dict[str, Any]:
    with (Path(checkpoint) / "state.pkl").open("rb") as f:
        return pickle.load(f)


def load_meta(checkpoint: Path) -> dict[str, Any]:
    return json.loads((Path(checkpoint) / "meta.json").read_text())
