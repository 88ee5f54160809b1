"""The benchmarks' report arithmetic, without training: IQM over seeds/runs beside mean ± std
and the projected study wall time on a cluster (bench narrow-passage, bench bnc-kgrl)."""
from __future__ import annotations

import json
import math
import runpy

import pytest

from kgrl_drake import resources
from kgrl_drake.rl.episodes import write_episodes

COLUMNS = ("episode", "return", "length", "success", "constraint_violations", "wall_collisions",
           "obstacle_cost", "action_cost")


@pytest.fixture(scope="module")
def narrow():
    return runpy.run_path(str(resources.benchmark_path("narrow-passage")))


def _run(path, successes, wall_time_s, episodes_done):
    path.mkdir(parents=True)
    rows = [{"episode": i, "success": s, "constraint_violations": 0, "wall_collisions": 0,
             "obstacle_cost": -1.0, "action_cost": -0.5, "return": 1.0, "length": 9} for i, s in enumerate(successes)]
    write_episodes(path / "episodes.csv", rows, COLUMNS)
    (path / "progress.json").write_text(json.dumps({"episodes_done": episodes_done, "wall_time_s": wall_time_s,
                                                    "finished": episodes_done == len(successes)}))


def test_narrow_passage_stats_put_the_iqm_and_its_interval_beside_mean_and_std(narrow, tmp_path):
    overall = [1.0, 1.0, 0.5, 0.0]  # four seeds: mean 0.625, IQM (middle two) 0.75
    for seed, rate in enumerate(overall):
        _run(tmp_path / f"s{seed}", [1] * int(4 * rate) + [0] * (4 - int(4 * rate)), 10.0, 4)
    stats = narrow["_method_stats"]([tmp_path / f"s{i}" for i in range(4)], budget=4)
    agg = stats["success_iqm"]["overall"]
    assert agg["runs"] == 4 and agg["mean"] == pytest.approx(0.625) == stats["success_overall"][0]
    assert agg["iqm"] == pytest.approx(0.75)
    assert 0.0 <= agg["iqm_ci"][0] <= 0.75 <= agg["iqm_ci"][1] <= 1.0
    table = "\n".join(narrow["print_table"]({"kgrl": stats}, {}, 4))
    assert "| success, overall | 0.62 ± 0.41; IQM 0.75 [" in table


def test_cluster_projection_divides_the_run_seconds_and_is_bounded_by_the_longest_run(narrow):
    stats = {"kgrl": {"run_walls": [{"wall_time_s": 100.0, "episodes_done": 10},    # 300 s at 30
                                    {"wall_time_s": 300.0, "episodes_done": 30}]},
             "residual": {"run_walls": []}}                                         # 2 x 300 s, unmeasured
    p = narrow["cluster_projection"](stats, episodes=30, runs=4, runs_per_machine=2)
    assert p["runs"] == 4 and p["runs_measured"] == 2 and p["runs_measured_to_the_end"] == 1
    assert p["total_run_s"] == pytest.approx(1200.0) and p["longest_run_s"] == pytest.approx(300.0)
    assert p["projected_s"] == {"1": 600.0, "2": 300.0, "4": 300.0, "8": 300.0}
    assert narrow["cluster_projection"]({"kgrl": {"run_walls": []}}, 30, 2, 2) is None


def test_bnc_kgrl_success_over_runs_skips_windows_a_run_has_not_reached():
    bnc = runpy.run_path(str(resources.benchmark_path("bnc-kgrl")))
    rows = [{"vanilla_success": v, "success_1_10": s, "success_11_20": s, "success_36_45": s,
             "success_81_100": math.nan, "success_1_45": s} for v, s in ((0.0, 0.2), (1.0, 0.9), (0.0, 1.0), (1.0, 0.6))]
    over = bnc["success_over_runs"](rows)
    assert set(over) == set(bnc["SUCCESS_METRICS"]) - {"success_81_100"}
    assert over["success_1_10"]["runs"] == 4 and over["success_1_10"]["iqm"] == pytest.approx(0.75)  # 0.6, 0.9
    assert over["vanilla_success"]["mean"] == pytest.approx(0.5)
