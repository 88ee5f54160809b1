"""The per-episode table of a training run, ``episodes.csv``, from the env's declared columns.

Every table starts with

=========== ==========================================================================
``episode`` 0-based episode index
``success`` 1 if ``info["is_success"]`` at the episode's last step, else 0
``return``  sum of the rewards
``length``  number of steps
=========== ==========================================================================

followed by the env's own columns, in order. An env declares them on its unwrapped
instance as ``episode_columns: dict[str, tuple[str, str]]``: column name → (info key,
reduction over the episode's steps), the reduction one of ``last``, ``sum``, ``max``,
``mean``. The narrow passage, for instance, declares ``wall_collisions`` (last of
``collisions``), ``constraint_violations`` (last), ``obstacle_cost`` (sum of ``r_o``,
Eq. 19) and ``action_cost`` (sum of ``r_a``, Eq. 18).

Integers are written as integers and floats with ``repr`` (which round-trips exactly), so
a re-read table equals the written one and equal runs give byte-identical files.
"""
from __future__ import annotations

import csv
import io
import math
from pathlib import Path
from typing import Any, Iterable, Mapping

from kgrl_drake.fileio import atomic_write_text

BASE_COLUMNS = ("episode", "success", "return", "length")
REDUCTIONS = ("last", "sum", "max", "mean")
ColumnSpec = Mapping[str, tuple[str, str]]


class EpisodeColumnsError(ValueError):
    """An env's ``episode_columns`` declaration, or a step's info, does not fit it."""


def episode_columns(env: Any) -> dict[str, tuple[str, str]]:
    """The validated ``episode_columns`` of ``env.unwrapped`` (empty if it declares none)."""
    return check_columns(getattr(getattr(env, "unwrapped", env), "episode_columns", None) or {})


def check_columns(declared: Any, where: str = "episode_columns") -> dict[str, tuple[str, str]]:
    """A declaration {column: (info key, reduction)}, checked; ``where`` names it in the
    error (an env's attribute, or a run's saved ``run.episode_columns``)."""
    if not isinstance(declared, Mapping):
        raise EpisodeColumnsError(f"{where}: must map column names to (info key, "
                                  f"reduction), got {type(declared).__name__}")
    columns: dict[str, tuple[str, str]] = {}
    for name, entry in declared.items():
        if not isinstance(name, str) or not name or name in BASE_COLUMNS:
            raise EpisodeColumnsError(f"{where}: bad column name {name!r} (a non-empty "
                                      f"string other than {', '.join(BASE_COLUMNS)})")
        if not (isinstance(entry, (tuple, list)) and len(entry) == 2 and isinstance(entry[0], str)
                and entry[1] in REDUCTIONS):
            raise EpisodeColumnsError(f"{where}[{name!r}]: must be (info key, one of "
                                      f"{', '.join(REDUCTIONS)}), got {entry!r}")
        columns[name] = (entry[0], entry[1])
    return columns


def column_names(columns: ColumnSpec) -> tuple[str, ...]:
    return BASE_COLUMNS + tuple(columns)


def _number(value: Any) -> int | float:
    """Booleans and integers stay integers; everything else becomes a float."""
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, int):
        return value
    if hasattr(value, "dtype") and getattr(value.dtype, "kind", "") in "biu":
        return int(value)
    return float(value)


class EpisodeAccumulator:
    """Reduces one episode's steps into a row of :func:`column_names`."""

    def __init__(self, columns: ColumnSpec) -> None:
        self.columns = dict(columns)
        self.reset()

    def reset(self) -> None:
        self.ret = 0.0
        self.length = 0
        self._values: dict[str, list[int | float]] = {name: [] for name in self.columns}

    def add_step(self, reward: float, info: Mapping[str, Any]) -> None:
        """One step's reward and info. A NaN or inf is refused here, naming its key: a row
        holding one could not be read back (:func:`read_episodes`)."""
        for name, (key, _) in self.columns.items():
            if key not in info:
                raise EpisodeColumnsError(f"info: missing key {key!r}, which the env's "
                                          f"episode_columns[{name!r}] reduces")
            value = _number(info[key])
            if not math.isfinite(value):
                raise EpisodeColumnsError(f"info[{key!r}]: not finite ({value}) at step "
                                          f"{self.length} of the episode")
            self._values[name].append(value)
        if not math.isfinite(float(reward)):
            raise EpisodeColumnsError(f"reward: not finite ({float(reward)}) at step "
                                      f"{self.length} of the episode")
        self.ret += float(reward)
        self.length += 1

    def finish(self, episode: int, last_info: Mapping[str, Any]) -> dict[str, Any]:
        row: dict[str, Any] = {"episode": int(episode),
                               "success": int(bool(last_info.get("is_success", False))),
                               "return": self.ret, "length": self.length}
        for name, (_, reduction) in self.columns.items():
            values = self._values[name]
            if reduction == "last":
                row[name] = values[-1]
            elif reduction == "sum":
                row[name] = sum(values)
            elif reduction == "max":
                row[name] = max(values)
            else:
                row[name] = sum(values) / len(values)
        self.reset()
        return row


def _cell(value: Any) -> str:
    value = _number(value)
    return str(value) if isinstance(value, int) else repr(value)


def rows_to_csv(rows: Iterable[Mapping[str, Any]], names: Iterable[str]) -> str:
    names = tuple(names)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(names)
    for row in rows:
        writer.writerow([_cell(row[k]) for k in names])
    return buf.getvalue()


def write_episodes(path: Path, rows: Iterable[Mapping[str, Any]], names: Iterable[str]) -> None:
    """Rewrite ``episodes.csv`` atomically with ``rows`` in the columns ``names``."""
    atomic_write_text(path, rows_to_csv(rows, names))


def _parse(cell: str) -> int | float:
    """A cell as int or float; NaN and inf are refused: kgrl train writes finite cells only
    (:meth:`EpisodeAccumulator.add_step`), and one such cell would turn a summary's means
    and the plots' bands into NaN without a word."""
    try:
        return int(cell)
    except ValueError:
        value = float(cell)
    if not math.isfinite(value):
        raise ValueError(cell)
    return value


def read_episodes(path: Path) -> list[dict[str, Any]]:
    """Rows of an ``episodes.csv``, typed; a bad cell is named by line and column."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{path} is a folder, expected a file")
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist")
    try:
        return _read_rows(path)
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a text CSV file") from None


def _read_rows(path: Path) -> list[dict[str, Any]]:
    with path.open(newline="") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        missing = [c for c in BASE_COLUMNS if c not in (header or [])]
        if missing:
            raise ValueError(f"{path}: missing column(s) {', '.join(missing)}")
        rows = []
        for line, raw in enumerate(reader, start=2):
            if len(raw) != len(header):
                raise ValueError(f"{path}:{line}: {len(raw)} cells for {len(header)} columns")
            row = {}
            for name, cell in zip(header, raw):
                try:
                    row[name] = _parse(cell)
                except ValueError:
                    raise ValueError(f"{path}:{line}: column {name}: not a finite number: "
                                     f"{cell!r}") from None
            # Each episode once, in order: a duplicated or shuffled row would be plotted
            # and summed as if it were another episode.
            if row.get("episode") != len(rows):
                raise ValueError(f"{path}:{line}: episode {row.get('episode')!r}, expected "
                                 f"{len(rows)} (the rows count the episodes from 0)")
            rows.append(row)
    return rows


def summarize(rows: list[Mapping[str, Any]], columns: ColumnSpec | None = None) -> dict[str, Any]:
    """Success rate, return and length, and each declared column: the total of counts
    (integer columns reduced by ``last``/``max``, e.g. collisions), the mean of the others
    (e.g. costs). Without ``columns``, integer columns are totalled, others averaged."""
    n = len(rows)
    if n == 0:
        return {"episodes": 0}

    def mean(key: str) -> float:
        return sum(float(r[key]) for r in rows) / n

    out: dict[str, Any] = {
        "episodes": n, "success_rate": mean("success"), "return_mean": mean("return"),
        "return_std": math.sqrt(sum((float(r["return"]) - mean("return")) ** 2 for r in rows) / n),
        "length_mean": mean("length")}
    names = list(columns) if columns is not None else [k for k in rows[0] if k not in BASE_COLUMNS]
    for name in names:
        counted = (all(isinstance(r[name], int) for r in rows)
                   and (columns is None or columns[name][1] in ("last", "max")))
        if counted:
            out[f"{name}_total"] = sum(r[name] for r in rows)
        else:
            out[f"{name}_mean"] = mean(name)
    return out


def summary_table(summary: Mapping[str, Any]) -> str:
    """A :func:`summarize` result as aligned ``name  value`` lines, for people."""
    if not summary.get("episodes"):
        return "  episodes               0"
    lines = [("episodes", f"{summary['episodes']}"),
             ("success rate", f"{summary['success_rate']:.3f}"),
             ("return", f"{summary['return_mean']:.2f} ± {summary['return_std']:.2f}"),
             ("length (mean)", f"{summary['length_mean']:.1f}")]
    for key, value in summary.items():
        if key.endswith("_total"):
            shown = f"{value}" if isinstance(value, int) else f"{value:.3f}"
            lines.append((f"{key[:-6].replace('_', ' ')} (total)", shown))
        elif key.endswith("_mean") and key not in ("return_mean", "length_mean"):
            lines.append((f"{key[:-5].replace('_', ' ')} (mean)", f"{value:.3f}"))
    if "wall_time_s" in summary:
        lines.append(("wall time", f"{summary['wall_time_s']:.1f} s"))
    width = max(len(name) for name, _ in lines) + 2
    return "\n".join(f"  {name:<{width}}{value}" for name, value in lines)
