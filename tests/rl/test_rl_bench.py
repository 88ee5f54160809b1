"""`kgrl bench narrow-passage` end to end on the toy env (tiny budget)."""
from __future__ import annotations

import json
import subprocess

from rl_helpers import REPO, TOY_TASK, TOY_YAML, kgrl_cmd, subprocess_env


def test_bench_trains_all_methods_and_writes_table_json_and_plots(tmp_path):
    out = tmp_path / "bench"
    done = subprocess.run(
        kgrl_cmd("bench", "narrow-passage", "--task", TOY_TASK, "--hyperparams", str(TOY_YAML),
                 "--seeds", "1", "--episodes", "3", "--jobs", "1", "--env-episodes", "1",
                 "--out", str(out)),
        cwd=REPO, env=subprocess_env(), capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "| success, first episode |" in done.stdout
    result = json.loads((out / "results.json").read_text())
    assert result["methods"] == ["kgrl", "residual", "safe-residual"]
    for method in result["methods"]:
        assert result["stats"][method]["episodes_per_seed"] == [3]
        assert result["env_timing"][method]["wall_per_episode_s"] > 0
    assert {t["target"].split(" ")[0] for t in result["targets"]} == {"KGRL", "Residual"}
    assert all((out / "plots" / n).is_file() for n in ("fig5_performance.png", "fig6_safety.png"))
