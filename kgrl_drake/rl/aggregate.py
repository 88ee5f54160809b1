"""Aggregate statistics over runs, in the style of ``rliable`` (Agarwal et al., NeurIPS 2021).

A study's per-run scores (one number per training seed, e.g. the success rate over its
episodes) are summarised by the mean ± standard deviation and by the **interquartile
mean** (IQM: the mean of the middle 50% of the runs, ``scipy.stats.trim_mean(x, 0.25)``,
as ``rliable.metrics.aggregate_iqm``) with a **percentile bootstrap confidence interval**
over runs. With one task per table cell, rliable's stratified bootstrap (resample runs
within each task) is the ordinary bootstrap over runs.

The ``rliable`` package itself is not used: its release pins ``arch < 8``, which with
``seaborn`` brings ``pandas`` and ``statsmodels`` into the environment for what is here
a trimmed mean and a few lines of resampling.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

#: rliable's defaults: 95% intervals; fewer resamples than its 50 000, which the small
#: number of runs per cell (5 seeds, 8 BNC runs) does not need.
CONFIDENCE = 0.95
RESAMPLES = 10_000


class ScoresError(ValueError):
    """Bad scores or settings for an aggregate; ``field`` names the offending argument."""

    def __init__(self, field: str, message: str):
        super().__init__(f"{field}: {message}")
        self.field = field


def _scores(scores: Sequence[float]) -> np.ndarray:
    x = np.asarray(scores, dtype=float)
    if x.ndim != 1 or x.size == 0:
        raise ScoresError("scores", f"must be a non-empty list of numbers (one per run), got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ScoresError("scores", "must be finite (a run without episodes has no score)")
    return x


def _iqm(x: np.ndarray, axis: int = -1) -> np.ndarray:
    from scipy.stats import trim_mean

    return trim_mean(x, 0.25, axis=axis)


def iqm(scores: Sequence[float]) -> float:
    """Interquartile mean of per-run scores: the mean after dropping the lowest and the
    highest 25% of the runs (``int(0.25 n)`` each side)."""
    return float(_iqm(_scores(scores)))


def iqm_interval(scores: Sequence[float], confidence: float = CONFIDENCE,
                 resamples: int = RESAMPLES, seed: int = 0) -> tuple[float, float] | None:
    """Percentile bootstrap interval of the IQM over runs (None with fewer than 2 runs).

    Runs are resampled with replacement ``resamples`` times; the interval is the
    ``(1 - confidence) / 2`` and ``(1 + confidence) / 2`` quantiles of the resampled IQMs.
    ``seed`` makes it reproducible.
    """
    x = _scores(scores)
    if not 0.0 < confidence < 1.0:
        raise ScoresError("confidence", f"must be in (0, 1), got {confidence!r}")
    if not (isinstance(resamples, int) and resamples >= 1):
        raise ScoresError("resamples", f"must be an integer >= 1, got {resamples!r}")
    if x.size < 2:
        return None
    picks = np.random.default_rng(seed).integers(0, x.size, size=(resamples, x.size))
    low, high = np.quantile(_iqm(x[picks], axis=1), [(1 - confidence) / 2, (1 + confidence) / 2])
    return float(low), float(high)


def aggregate(scores: Sequence[float], confidence: float = CONFIDENCE, resamples: int = RESAMPLES,
              seed: int = 0) -> dict:
    """``{"runs", "mean", "std", "iqm", "iqm_ci"}`` of per-run scores (``iqm_ci`` None for
    one run; ``std`` is the population standard deviation, as the tables' mean ± std)."""
    x = _scores(scores)
    return {"runs": int(x.size), "mean": float(x.mean()), "std": float(x.std()), "iqm": iqm(x),
            "iqm_ci": iqm_interval(x, confidence, resamples, seed)}


def format_iqm(agg: dict | None, digits: int = 2) -> str:
    """``"0.93 [0.80, 1.00]"``: the IQM and its interval, as a table cell."""
    if not agg:
        return "n/a"
    ci = agg.get("iqm_ci")
    if ci is None or any(math.isnan(v) for v in ci):
        return f"{agg['iqm']:.{digits}f}"
    return f"{agg['iqm']:.{digits}f} [{ci[0]:.{digits}f}, {ci[1]:.{digits}f}]"
