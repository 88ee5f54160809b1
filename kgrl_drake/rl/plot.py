"""Fig. 5- and Fig. 6-style plots of training runs, mean ± std over seeds, per method.

Each run folder's ``config.yaml`` says its method; runs of the same method are the seeds
of one curve. Per episode index the curve is the mean over those seeds and the band ±
one standard deviation (population std; with one seed the band is empty):

- Fig. 5 (``fig5_performance.png``): success rate, obstacle cost (Σ r_o, Eq. 19),
  action cost (Σ r_a, Eq. 18), return;
- Fig. 6 (``fig6_safety.png``): wall collisions and constraint violations per episode.

Runs of different lengths are aligned by episode index; an episode shows the seeds that
reached it.
"""
from __future__ import annotations

from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from kgrl_drake.rl.config import METHODS, load_config
from kgrl_drake.rl.episodes import read_episodes

LABELS = {"kgrl": "KGRL", "residual": "Residual RL", "safe-residual": "Safe residual RL"}
COLORS = {"kgrl": "tab:green", "residual": "tab:red", "safe-residual": "tab:blue"}
# Distinct line styles keep curves that coincide (e.g. all at 0 violations) visible.
STYLES = {"kgrl": dict(ls="-", lw=2.4), "residual": dict(ls="--", lw=1.6),
          "safe-residual": dict(ls=":", lw=1.8)}
FIG5 = (("success", "success rate"), ("obstacle_cost", "obstacle cost Σ r_o"),
        ("action_cost", "action cost Σ r_a"), ("return", "return"))
FIG6 = (("wall_collisions", "wall collisions"), ("constraint_violations", "constraint violations"))


def load_runs(dirs: Iterable[str | Path]) -> dict[str, list[dict[str, np.ndarray]]]:
    """``{method: [ {column: array over episodes}, ... one per run ] }``."""
    runs: dict[str, list[dict[str, np.ndarray]]] = {}
    for d in dirs:
        d = Path(d)
        config = load_config(d / "config.yaml")
        rows = read_episodes(d / "episodes.csv")
        if not rows:
            raise ValueError(f"{d / 'episodes.csv'} has no episodes to plot")
        columns = {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}
        columns["seed"] = np.array(float(config["seed"]))
        runs.setdefault(str(config["method"]), []).append(columns)
    if not runs:
        raise ValueError("plot_runs: no run folders given")
    return runs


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
    known = [m for m in METHODS if m in methods]
    return known + sorted(m for m in methods if m not in METHODS)


def _draw(runs, panels, ncols: int, title: str, path: Path, window: int) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    nrows = int(np.ceil(len(panels) / ncols))
    fig, axes = plt.subplots(nrows, ncols, figsize=(5.2 * ncols, 3.4 * nrows), squeeze=False)
    for ax, (column, ylabel) in zip(axes.flat, panels):
        for method in _method_order(runs):
            seeds = [run[column] for run in runs[method]]
            mean, std, _ = mean_std(seeds, window)
            x = np.arange(len(mean))
            color = COLORS.get(method)
            ax.plot(x, mean, color=color, **STYLES.get(method, dict(ls="-.", lw=1.6)),
                    label=f"{LABELS.get(method, method)} ({len(seeds)} seed{'s' if len(seeds) != 1 else ''})")
            low, high = mean - std, mean + std
            # Keep the band inside each quantity's range: a rate in [0, 1], counts >= 0,
            # costs (negative rewards) <= 0.
            if column == "success":
                low, high = np.clip(low, 0, 1), np.clip(high, 0, 1)
            elif column in ("wall_collisions", "constraint_violations"):
                low = np.maximum(low, 0)
            elif column in ("obstacle_cost", "action_cost"):
                high = np.minimum(high, 0)
            ax.fill_between(x, low, high, color=color, alpha=0.2, lw=0)
        ax.set_xlabel("episode")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        if column == "success":
            ax.set_ylim(-0.05, 1.05)
    for ax in list(axes.flat)[len(panels):]:
        ax.set_visible(False)
    axes.flat[0].legend(loc="best", fontsize=8)
    smooth = f", trailing mean over {window} episodes" if window > 1 else ""
    fig.suptitle(f"{title} (mean ± std over seeds{smooth})")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_runs(dirs: Iterable[str | Path], out: str | Path, smooth: int = 1) -> list[Path]:
    """Draw Fig. 5 and Fig. 6 style PNGs for the run folders ``dirs``.

    ``out`` is a folder (``fig5_performance.png`` and ``fig6_safety.png`` go inside) or a
    ``.png`` path whose stem becomes a prefix (``x.png`` → ``x_fig5.png``, ``x_fig6.png``).
    ``smooth`` > 1 applies a trailing mean over that many episodes to each seed first.
    Returns the written paths.
    """
    if smooth < 1:
        raise ValueError(f"smooth must be >= 1, got {smooth}")
    runs = load_runs(dirs)
    out = Path(out)
    if out.suffix.lower() == ".png":
        fig5, fig6 = (out.with_name(f"{out.stem}_fig5.png"), out.with_name(f"{out.stem}_fig6.png"))
    else:
        fig5, fig6 = out / "fig5_performance.png", out / "fig6_safety.png"
    return [
        _draw(runs, FIG5, 2, "Fig. 5: performance", fig5, smooth),
        _draw(runs, FIG6, 2, "Fig. 6: wall collisions and constraint violations per episode",
              fig6, smooth),
    ]
