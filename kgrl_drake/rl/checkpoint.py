"""Checkpoints at episode boundaries: model, replay buffer, RNG states, episode rows.

Layout, under ``<run>/checkpoints/``::

    ep_000010/model.zip           SB3 model (policy, critics, targets, optimizers, ent coef)
    ep_000010/replay_buffer.pkl   SB3 replay buffer
    ep_000010/state.pkl           episode rows, RNG states, the episode's last transition
                                  (see kgrl_drake.rl.callbacks), accumulated wall time
    ep_000010/meta.json           episode, num_timesteps, size and SHA-256 of each file;
                                  written last

A checkpoint is built in a hidden temporary folder and renamed into place, so a kill
while saving leaves only complete checkpoints behind; :func:`verify` catches one that was
damaged afterwards (a truncated file), and :func:`newest_intact` falls back past it. The
newest ``keep`` are kept.
"""
from __future__ import annotations

import hashlib
import json
import os
import pickle
import re
import shutil
from pathlib import Path
from typing import Any, Callable

CHECKPOINT_RE = re.compile(r"^ep_(\d{6,})$")
FILES = ("model.zip", "replay_buffer.pkl", "state.pkl")


def checkpoint_name(episode: int) -> str:
    return f"ep_{episode:06d}"


def list_checkpoints(root: Path) -> list[tuple[int, Path]]:
    """Checkpoint folders under ``root`` (complete or not), oldest first, as ``(episode, path)``."""
    root = Path(root)
    if not root.is_dir():
        return []
    found = []
    for path in root.iterdir():
        match = CHECKPOINT_RE.match(path.name)
        if match and path.is_dir():
            found.append((int(match.group(1)), path))
    return sorted(found)


def remove_stale_temporaries(root: Path) -> None:
    """Delete half-written checkpoints left by a killed run."""
    root = Path(root)
    if root.is_dir():
        for path in root.iterdir():
            if path.name.startswith(".tmp_"):
                shutil.rmtree(path, ignore_errors=True)


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def save_checkpoint(root: Path, episode: int, model: Any, state: dict[str, Any],
                    keep: int = 2) -> Path:
    """Write checkpoint ``ep_<episode>`` atomically and prune to the newest ``keep``."""
    if keep < 1:
        raise ValueError(f"keep: must be >= 1, got {keep}")
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    final = root / checkpoint_name(episode)
    tmp = root / f".tmp_{checkpoint_name(episode)}_{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        tmp.mkdir()
        model.save(tmp / "model.zip")
        model.save_replay_buffer(tmp / "replay_buffer.pkl")
        with (tmp / "state.pkl").open("wb") as f:
            pickle.dump(state, f, protocol=pickle.HIGHEST_PROTOCOL)
        files = {name: {"bytes": (tmp / name).stat().st_size, "sha256": _digest(tmp / name)}
                 for name in FILES}
        meta = {"episode": int(episode), "num_timesteps": int(model.num_timesteps), "files": files}
        (tmp / "meta.json").write_text(json.dumps(meta, indent=1))
        if final.exists():
            # The same boundary saved again after a resume: the old copy is superseded.
            shutil.rmtree(final)
        os.replace(tmp, final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    for _, old in list_checkpoints(root)[:-keep]:
        shutil.rmtree(old, ignore_errors=True)
    return final


def load_meta(checkpoint: Path) -> dict[str, Any]:
    return json.loads((Path(checkpoint) / "meta.json").read_text())


def verify(checkpoint: Path) -> str | None:
    """Why ``checkpoint`` is not intact (a missing, truncated or altered file), or None."""
    checkpoint = Path(checkpoint)
    try:
        meta = load_meta(checkpoint)
        files = meta["files"]
        int(meta["episode"]), int(meta["num_timesteps"])
    except FileNotFoundError:
        return "meta.json is missing"
    except (OSError, ValueError, KeyError, TypeError) as err:
        return f"meta.json is unreadable ({type(err).__name__})"
    for name in FILES:
        path = checkpoint / name
        if not path.is_file():
            return f"{name} is missing"
        expected = files.get(name) or {}
        size = path.stat().st_size
        if size != expected.get("bytes"):
            return f"{name} has {size} bytes, {expected.get('bytes')} were written"
        try:
            digest = _digest(path)
        except OSError as err:  # unreadable: as unusable as a damaged one (was a stop, exit 1)
            return f"{name} is unreadable ({err.strerror})"
        if digest != expected.get("sha256"):
            return f"{name} does not match its SHA-256"
    return None


def load_state(checkpoint: Path) -> dict[str, Any]:
    with (Path(checkpoint) / "state.pkl").open("rb") as f:
        return pickle.load(f)


def newest_intact(root: Path, load: Callable[[Path], Any],
                  log: Callable[[str], None]) -> tuple[Path, Any] | None:
    """The newest checkpoint that verifies and that ``load`` can read, with what it read.

    Damaged checkpoints on the way are reported through ``log`` and moved aside to
    ``damaged_ep_...`` (kept for inspection, no longer a checkpoint; the resumed run
    redoes their episodes). None if no checkpoint is intact.
    """
    for _, path in reversed(list_checkpoints(root)):
        problem = verify(path)
        if problem is None:
            try:
                return path, load(path)
            except Exception as err:  # noqa: BLE001 - any unreadable part disqualifies it
                problem = f"it cannot be loaded ({type(err).__name__}: {err})"
        aside = path.with_name(f"damaged_{path.name}")
        shutil.rmtree(aside, ignore_errors=True)
        os.replace(path, aside)
        log(f"checkpoint {path.name} is damaged: {problem}; moved aside to {aside.name}, "
            "falling back to an older one")
    return None
