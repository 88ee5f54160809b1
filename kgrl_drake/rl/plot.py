"""Fig. 5- and Fig. 6-style plots of training runs, mean ± std over seeds, per method.

Each run folder's ``config.yaml`` says its method and seed; runs of the same method are
the seeds of one curve (a folder given twice, or two folders of the same method and seed,
is refused: one run must not count as two seeds). Per episode index the curve is the mean
over those seeds and the band ± one standard deviation (population std; with one seed
the band is empty). Short runs are drawn with markers, so a 1-episode run shows points.

The panels come from the runs' declared episode columns (``config.yaml``'s
``episode_columns``):

- Fig. 5 (``fig5_performance.png``): success rate, the summed or averaged columns (the
  narrow passage's obstacle cost Σ r_o, Eq. 19, and action cost Σ r_a, Eq. 18), return;
- Fig. 6 (``fig6_safety.png``): the counted columns (reduction ``last``/``max``: wall
  collisions and constraint violations per episode);
- Fig. 7 (``fig7_learning.png``, when the runs declare a ``mean_force`` column, as the BNC
  task does): success rate, episode length and mean interaction force per episode.

Runs of different lengths are aligned by episode index; an episode shows the seeds that
reached it.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from kgrl_drake.envs import ENV_IDS
from kgrl_drake.fileio import atomic_path
from kgrl_drake.rl.algos import is_integer
from kgrl_drake.rl.config import load_config
from kgrl_drake.rl.episodes import BASE_COLUMNS, read_episodes

LABELS = {"kgrl": "KGRL", "residual": "Residual RL", "safe-residual": "Safe residual RL"}
COLORS = {"kgrl": "tab:green", "residual": "tab:red", "safe-residual": "tab:blue"}
# Distinct line styles keep curves that coincide (e.g. all at 0 violations) visible.
STYLES = {"kgrl": dict(ls="-", lw=2.4), "residual": dict(ls="--", lw=1.6),
          "safe-residual": dict(ls=":", lw=1.8)}
#: Paper Fig. 7 (BNC): drawn when the runs declare these columns.
FIG7_COLUMNS = ("success", "length", "mean_force")
COLUMN_LABELS = {"success": "success rate", "return": "return", "length": "episode length (steps)",
                 "mean_force": "mean force |f| (N)", "peak_force": "peak force |f| (N)",
                 "force_cost": "force cost Σ r_f", "max_xy_excursion_mm": "max XY excursion (mm)",
                 "obstacle_cost": "obstacle cost Σ r_o", "action_cost": "action cost Σ r_a",
                 "wall_collisions": "wall collisions", "constraint_violations": "constraint violations"}
#: Runs up to this many episodes are drawn with markers.
MARKER_EPISODES = 30
METHOD_ORDER = tuple(dict.fromkeys(method for _, method in ENV_IDS))


class PlotError(ValueError):
    """The run folders cannot be plotted together; the message names the folder."""


def load_runs(dirs: Iterable[str | Path]) -> tuple[dict[str, list[dict[str, np.ndarray]]],
                                                    dict[str, str]]:
    """``({method: [{column: array over episodes}, ... one per run]}, {column: reduction})``."""
    runs: dict[str, list[dict[str, np.ndarray]]] = {}
    reductions: dict[str, str] = {}
    seen: dict[Any, Path] = {}
    first: tuple[str, Path] | None = None   # (task, folder) of the first run
    for d in dirs:
        d = Path(d)
        config = load_config(d / "config.yaml")
        # One figure is one task: the tasks' episode columns differ (a KeyError before).
        first = first or (str(config["task"]), d)
        if str(config["task"]) != first[0]:
            raise PlotError(f"run_dirs: {d} is a {config['task']} run and {first[1]} a {first[0]} "
                            f"run; plot one task at a time")
        # The env's settings are part of the run: two runs of one seed on two different
        # fixed jack errors (bench bnc-kgrl) are two runs, the same folder twice is not.
        env_kwargs = repr(sorted((config.get("hyperparams") or {}).get("env_kwargs", {}).items()))
        key = (config.get("env_id") or config["task"], config["method"], config["seed"], env_kwargs)
        resolved = d.resolve()
        if key in seen:
            same = seen[key] == resolved
            raise PlotError(f"run_dirs: {d} {'is given twice' if same else f'repeats {seen[key]}'}"
                            f" ({key[1]}, seed {key[2]}); each seed must count once")
        seen[key] = resolved
        rows = read_episodes(d / "episodes.csv")
        if not rows:
            raise PlotError(f"{d / 'episodes.csv'} has no episodes to plot")
        columns = {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}
        for name, entry in (config.get("episode_columns") or {}).items():
            reductions.setdefault(name, entry[1])
        for name in rows[0]:  # a run without declarations: integers are counts
            if name not in BASE_COLUMNS and name not in reductions:
                reductions[name] = "last" if all(isinstance(r[name], int) for r in rows) else "sum"
        runs.setdefault(str(config["method"]), []).append(columns)
    if not runs:
        raise PlotError("run_dirs: no run folders given")
    return runs, reductions


def _rolling(x: np.ndarray, window: int) -> np.ndarray:
    if window <= 1:
        return x
    out = np.empty_like(x)
    for i in range(len(x)):  # trailing window: episode i uses episodes i-w+1..i
        out[i] = x[max(0, i - window + 1): i + 1].mean()
    return out


def mean_std(seeds: Sequence[np.ndarray], window: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-episode mean, std and seed count over ragged per-seed arrays."""
    n = max(len(s) for s in seeds)
    stack = np.full((len(seeds), n), np.nan)
    for i, s in enumerate(seeds):
        stack[i, :len(s)] = _rolling(np.asarray(s, dtype=float), window)
    count = np.sum(~np.isnan(stack), axis=0)
    mean = np.nanmean(stack, axis=0)
    std = np.nanstd(stack, axis=0)
    return mean, std, count


def _method_order(methods: Iterable[str]) -> list[str]:
    known = [m for m in METHOD_ORDER if m in methods]
    return known + sorted(m for m in methods if m not in METHOD_ORDER)


def panels(reductions: dict[str, str]) -> tuple[list[str], list[str]]:
    """The columns of Fig. 5 (performance) and Fig. 6 (safety counts)."""
    summed = [c for c, r in reductions.items() if r in ("sum", "mean")]
    counted = [c for c, r in reductions.items() if r in ("last", "max")]
    return ["success", *summed, "return"], counted


def figure(runs, columns: Sequence[str], title: str, window: int = 1):
    """A matplotlib Figure with one panel per column, a curve per method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    ncols = 2
    nrows = max(1, int(np.ceil(len(columns) / ncols)))
    fig, axes = plt.subplots(nrows, ncols, figsize=(5.2 * ncols, 3.4 * nrows), squeeze=False)
    for ax, column in zip(axes.flat, columns):
        for method in _method_order(runs):
            seeds = [run[column] for run in runs[method]]
            mean, std, _ = mean_std(seeds, window)
            x = np.arange(len(mean))
            color = COLORS.get(method)
            marker = dict(marker="o", ms=4) if len(x) <= MARKER_EPISODES else {}
            ax.plot(x, mean, color=color, **STYLES.get(method, dict(ls="-.", lw=1.6)), **marker,
                    label=f"{LABELS.get(method, method)} ({len(seeds)} seed{'s' if len(seeds) != 1 else ''})")
            low, high = mean - std, mean + std
            # Keep the band inside the quantity's range: a rate in [0, 1], counts >= 0,
            # costs (negative rewards) <= 0.
            values = np.concatenate(seeds)
            if column == "success":
                low, high = np.clip(low, 0, 1), np.clip(high, 0, 1)
            elif np.all(values >= 0):
                low = np.maximum(low, 0)
            elif np.all(values <= 0):
                high = np.minimum(high, 0)
            ax.fill_between(x, low, high, color=color, alpha=0.2, lw=0)
        ax.set_xlabel("episode")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_ylabel(COLUMN_LABELS.get(column, column.replace("_", " ")))
        ax.grid(alpha=0.3)
        if column == "success":
            ax.set_ylim(-0.05, 1.05)
    for ax in list(axes.flat)[len(columns):]:
        ax.set_visible(False)
    axes.flat[0].legend(loc="best", fontsize=8)
    smooth = f", trailing mean over {window} episodes" if window > 1 else ""
    fig.suptitle(f"{title} (mean ± std over seeds{smooth})")
    fig.tight_layout()
    return fig


def save_png(fig, path: Path, dpi: int = 120) -> Path:
    """Save ``fig`` as a PNG atomically (a temporary file renamed over ``path``), then
    close it."""
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=dpi, format="png")
    finally:
        plt.close(fig)
    return path


def plot_runs(dirs: Iterable[str | Path], out: str | Path, smooth: int = 1) -> list[Path]:
    """Draw Fig. 5 and Fig. 6 style PNGs for the run folders ``dirs``.

    ``out`` is a folder (``fig5_performance.png`` and ``fig6_safety.png`` go inside) or a
    ``.png`` path whose stem becomes a prefix (``x.png`` → ``x_fig5.png``, ``x_fig6.png``).
    ``smooth`` > 1 applies a trailing mean over that many episodes to each seed first.
    Returns the written paths (Fig. 6 only if the runs have counted columns, Fig. 7 only
    if they declare ``mean_force``).
    """
    if isinstance(dirs, (str, os.PathLike)):  # a string would be read letter by letter
        raise PlotError(f"run_dirs: expected a list of run folders, got the single path {dirs!r}")
    if not is_integer(smooth, 1):
        raise PlotError(f"smooth: must be an integer >= 1, got {smooth!r}")
    out = Path(out)
    png = out.suffix.lower() == ".png"
    if not png and out.exists() and not out.is_dir():
        raise PlotError(f"out: {out} is a file; give a folder or a .png path")
    runs, reductions = load_runs(dirs)
    fig5_cols, fig6_cols = panels(reductions)
    if png:
        fig5, fig6 = out.with_name(f"{out.stem}_fig5.png"), out.with_name(f"{out.stem}_fig6.png")
    else:
        fig5, fig6 = out / "fig5_performance.png", out / "fig6_safety.png"
    paths = [save_png(figure(runs, fig5_cols, "Fig. 5: performance", smooth), fig5)]
    if fig6_cols:
        paths.append(save_png(figure(runs, fig6_cols, "Fig. 6: safety per episode", smooth), fig6))
    if all(c in reductions or c in BASE_COLUMNS for c in FIG7_COLUMNS):
        fig7 = out.with_name(f"{out.stem}_fig7.png") if png else out / "fig7_learning.png"
        paths.append(save_png(figure(runs, FIG7_COLUMNS, "Fig. 7: learning the BNC insertion",
                                  smooth), fig7))
    return paths
