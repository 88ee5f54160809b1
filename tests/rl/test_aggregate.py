"""IQM and its bootstrap interval over runs (kgrl_drake.rl.aggregate)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from kgrl_drake.rl.aggregate import ScoresError, aggregate, format_iqm, iqm, iqm_interval


def test_iqm_is_the_mean_of_the_middle_half_and_ignores_outliers():
    assert iqm([1, 2, 3, 4, 5, 6, 7, 8]) == pytest.approx(4.5)  # mean of 3..6
    assert iqm([0.0, 1.0, 1.0, 1.0, 1.0]) == pytest.approx(1.0)  # one failed seed of five
    assert np.mean([0.0, 1.0, 1.0, 1.0, 1.0]) == pytest.approx(0.8)


def test_interval_matches_scipys_percentile_bootstrap_and_is_reproducible():
    x = np.array([0.2, 0.9, 1.0, 0.95, 0.8, 0.6, 0.7])
    ours = iqm_interval(x, resamples=20_000, seed=1)
    peer = stats.bootstrap((x,), lambda v, axis: stats.trim_mean(v, 0.25, axis=axis),
                           n_resamples=20_000, method="percentile", vectorized=True,
                           random_state=np.random.default_rng(2)).confidence_interval
    assert ours == pytest.approx((peer.low, peer.high), abs=0.03)
    assert ours == iqm_interval(x, resamples=20_000, seed=1)
    assert x.min() <= ours[0] <= iqm(x) <= ours[1] <= x.max()


def test_aggregate_reports_mean_std_iqm_and_interval():
    agg = aggregate([1.0, 1.0, 1.0])
    assert agg == {"runs": 3, "mean": 1.0, "std": 0.0, "iqm": 1.0, "iqm_ci": (1.0, 1.0)}
    assert aggregate([0.5])["iqm_ci"] is None  # one run has no spread to resample
    assert format_iqm(aggregate([0.0, 0.5, 1.0, 1.0]), 1).startswith("0.8 [")
    assert format_iqm(aggregate([0.5])) == "0.50" and format_iqm(None) == "n/a"


@pytest.mark.parametrize("call, field", [
    (lambda: iqm([]), "scores"),
    (lambda: iqm([0.5, float("nan")]), "scores"),
    (lambda: iqm_interval([0.1, 0.2], confidence=1.5), "confidence"),
    (lambda: iqm_interval([0.1, 0.2], resamples=0), "resamples"),
])
def test_bad_input_names_the_field(call, field):
    with pytest.raises(ScoresError) as err:
        call()
    assert err.value.field == field and str(err.value).startswith(f"{field}: ")
