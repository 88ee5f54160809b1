"""The per-episode table of a training run, ``episodes.csv``, and atomic file writes.

One row per episode, in these columns:

====================== ===============================================================
``episode``            0-based episode index
``success``            1 if ``info["is_success"]`` at the episode's last step, else 0
``return``             sum of rewards r_t = r_a + r_o + r_T (Eq. 18)
``length``             number of steps
``wall_collisions``    ``info["collisions"]`` at the last step (the env counts wall
                       contact events cumulatively within the episode)
``constraint_violations`` ``info["constraint_violations"]`` at the last step (steps with
                       x ≥ 0.6, cumulative within the episode)
``obstacle_cost``      sum of ``info["r_o"]`` over the episode (Eq. 19; ≤ 0, 0 is best)
``action_cost``        sum of ``info["r_a"]`` over the episode (Eq. 18; ≤ 0, 0 is best)
====================== ===============================================================

The costs are kept as the env reports them (negative rewards), so "falls towards 0" in
the paper's Fig. 5 reads directly off the column.
"""
from __future__ import annotations

import csv
import io
import math
import os
import tempfile
from pathlib import Path
from typing import Any, Iterable, Mapping

COLUMNS = ("episode", "success", "return", "length", "wall_collisions",
           "constraint_violations", "obstacle_cost", "action_cost")
INT_COLUMNS = frozenset({"episode", "success", "length", "wall_collisions", "constraint_violations"})
#: Keys every step's ``info`` must carry (the contract between the envs and training).
INFO_KEYS = ("is_success", "collisions", "constraint_violations", "r_a", "r_o")


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write to a temporary file in the same folder, then rename over ``path``.

    A kill mid-write leaves the previous file intact (``os.replace`` is atomic on POSIX).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write_bytes(path, text.encode())


class EpisodeAccumulator:
    """Sums one episode's step data into a row of :data:`COLUMNS`."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.ret = 0.0
        self.length = 0
        self.obstacle_cost = 0.0
        self.action_cost = 0.0

    def add_step(self, reward: float, info: Mapping[str, Any]) -> None:
        missing = [k for k in INFO_KEYS if k not in info]
        if missing:
            raise KeyError(f"env info is missing {', '.join(missing)}; every step's info must "
                           f"carry {', '.join(INFO_KEYS)}")
        self.ret += float(reward)
        self.length += 1
        self.obstacle_cost += float(info["r_o"])
        self.action_cost += float(info["r_a"])

    def finish(self, episode: int, last_info: Mapping[str, Any]) -> dict[str, Any]:
        row = {
            "episode": int(episode),
            "success": int(bool(last_info["is_success"])),
            "return": self.ret,
            "length": self.length,
            "wall_collisions": int(last_info["collisions"]),
            "constraint_violations": int(last_info["constraint_violations"]),
            "obstacle_cost": self.obstacle_cost,
            "action_cost": self.action_cost,
        }
        self.reset()
        return row


def rows_to_csv(rows: Iterable[Mapping[str, Any]]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        # repr() round-trips floats exactly, so a re-read table equals the written one.
        writer.writerow({k: (repr(float(row[k])) if k not in INT_COLUMNS else int(row[k]))
                         for k in COLUMNS})
    return buf.getvalue()


def write_episodes(path: Path, rows: Iterable[Mapping[str, Any]]) -> None:
    """Rewrite ``episodes.csv`` atomically with ``rows``."""
    atomic_write_text(path, rows_to_csv(rows))


def read_episodes(path: Path) -> list[dict[str, Any]]:
    """Rows of an ``episodes.csv``, typed; raises naming a missing column."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist")
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        missing = [c for c in COLUMNS if c not in (reader.fieldnames or [])]
        if missing:
            raise ValueError(f"{path}: missing column(s) {', '.join(missing)}")
        rows = []
        for line, raw in enumerate(reader, start=2):
            try:
                rows.append({k: (int(raw[k]) if k in INT_COLUMNS else float(raw[k]))
                             for k in COLUMNS})
            except (TypeError, ValueError) as err:
                raise ValueError(f"{path}:{line}: bad value ({err})") from err
    return rows


def summarize(rows: list[Mapping[str, Any]]) -> dict[str, float]:
    """Success rate, means of return/length/costs and totals of collisions/violations."""
    n = len(rows)
    if n == 0:
        return {"episodes": 0}

    def mean(key: str) -> float:
        return sum(float(r[key]) for r in rows) / n

    def std(key: str) -> float:
        m = mean(key)
        return math.sqrt(sum((float(r[key]) - m) ** 2 for r in rows) / n)

    return {
        "episodes": n,
        "success_rate": mean("success"),
        "return_mean": mean("return"),
        "return_std": std("return"),
        "length_mean": mean("length"),
        "wall_collisions_total": int(sum(r["wall_collisions"] for r in rows)),
        "constraint_violations_total": int(sum(r["constraint_violations"] for r in rows)),
        "obstacle_cost_mean": mean("obstacle_cost"),
        "action_cost_mean": mean("action_cost"),
    }
