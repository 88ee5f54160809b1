"""`kgrl bench narrow-passage` end to end on the toy env (tiny budget), its runs as a Ray sweep."""
from __future__ import annotations

import json
import os

from kgrl_drake import cli
from kgrl_drake.rl.episodes import read_episodes
from rl_helpers import HERE, TOY_TASK, TOY_YAML


def test_bench_trains_all_methods_through_the_sweep_and_writes_table_json_and_plots(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(p for p in (str(HERE), os.environ.get("PYTHONPATH")) if p))
    out = tmp_path / "bench"
    code = cli.main(["bench", "narrow-passage", "--task", TOY_TASK, "--hyperparams", str(TOY_YAML),
                     "--seeds", "1", "--episodes", "2", "--round-episodes", "1", "--jobs", "3",
                     "--env-episodes", "1", "--out", str(out)])
    printed = capsys.readouterr().out
    assert code == 0
    assert "| success, first episode |" in printed and "round done: every run has 1 episodes" in printed
    result = json.loads((out / "results.json").read_text())
    assert result["methods"] == ["kgrl", "residual", "safe-residual"]
    for method in result["methods"]:
        assert result["stats"][method]["episodes_per_seed"] == [2]
        assert result["env_timing"][method]["wall_per_episode_s"] > 0
        # One `kgrl train` run per (method, seed), in the sweep's folder, each episode once.
        run = out / "runs" / f"{method}_seed0"
        assert [r["episode"] for r in read_episodes(run / "episodes.csv")] == [0, 1]
    sweep = json.loads((out / "runs" / "sweep.json").read_text())
    assert sweep["ok"] and {t["name"] for t in sweep["trials"]} == {f"{m}_seed0" for m in result["methods"]}
    assert {t["target"].split(" ")[0] for t in result["targets"]} == {"KGRL", "Residual"}
    assert all((out / "plots" / n).is_file() for n in ("fig5_performance.png", "fig6_safety.png"))


def test_bench_tqc_times_stock_and_fast_side_by_side_and_writes_the_acceptance_keys(tmp_path, capsys):
    out = tmp_path / "tqc.json"
    code = cli.main(["bench", "tqc", "--task", TOY_TASK, "--hyperparams", str(TOY_YAML), "--steps", "2",
                     "--repeats", "2", "--json", str(out)])
    printed = capsys.readouterr().out
    assert code == 0 and "| wall ms / step (median) |" in printed and "load" in printed
    result = json.loads(out.read_text())
    assert result["stock_ms_per_step"] > 0 and result["project_ms_per_step"] > 0
    assert result["speedup"] == result["stock_ms_per_step"] / result["project_ms_per_step"]
    assert result["equivalence"]["max_param_diff"] <= 1e-5 and result["equivalence"]["max_loss_diff"] <= 1e-5
    assert set(result["load_average"]) == {"before", "after"}
    # The toy's 32x32 nets, batch 32: FLOPs counted from the networks, not assumed.
    assert result["per_threads"]["1"]["step_gflop_stock"] > result["per_threads"]["1"]["step_gflop_fast"] > 0
