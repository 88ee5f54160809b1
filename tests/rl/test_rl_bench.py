"""`kgrl bench narrow-passage` end to end on the toy env (tiny budget)."""
from __future__ import annotations

import json

from kgrl_drake import cli
from rl_helpers import TOY_TASK, TOY_YAML


def test_bench_trains_all_methods_and_writes_table_json_and_plots(tmp_path, capsys):
    out = tmp_path / "bench"
    code = cli.main(["bench", "narrow-passage", "--task", TOY_TASK, "--hyperparams", str(TOY_YAML),
                     "--seeds", "1", "--episodes", "3", "--round-episodes", "2", "--jobs", "1",
                     "--env-episodes", "1", "--out", str(out)])
    printed = capsys.readouterr().out
    assert code == 0
    assert "| success, first episode |" in printed and "round done: every run has 2 episodes" in printed
    result = json.loads((out / "results.json").read_text())
    assert result["methods"] == ["kgrl", "residual", "safe-residual"]
    for method in result["methods"]:
        assert result["stats"][method]["episodes_per_seed"] == [3]
        assert result["env_timing"][method]["wall_per_episode_s"] > 0
    assert {t["target"].split(" ")[0] for t in result["targets"]} == {"KGRL", "Residual"}
    assert all((out / "plots" / n).is_file() for n in ("fig5_performance.png", "fig6_safety.png"))
