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
        iqm = result["stats"][method]["success_iqm"]["overall"]  # one seed: no interval
        assert iqm["runs"] == 1 and iqm["iqm"] == result["stats"][method]["success_overall"][0]
        assert result["env_timing"][method]["wall_per_episode_s"] > 0
        # One `kgrl train` run per (method, seed), in the sweep's folder, each episode once.
        run = out / "runs" / f"{method}_seed0"
        assert [r["episode"] for r in read_episodes(run / "episodes.csv")] == [0, 1]
    projection = result["cluster_projection"]  # 3 runs, 3 at a time on one machine: the longest run
    assert projection["runs"] == projection["runs_measured_to_the_end"] == 3
    assert projection["projected_s"]["1"] == projection["longest_run_s"] > 0
    assert "Projected study wall time" in printed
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


def test_bench_bnc_kgrl_runs_go_through_the_sweep_name_a_failure_and_resume(tmp_path, capsys, monkeypatch):
    """Two fresh-error runs of one episode, one of whose training is refused (its folder
    holds another run) while the other finishes; then a rerun extends the good one to two
    episodes, each episode once."""
    from kgrl_drake.rl.config import resolve_config, save_config

    monkeypatch.delenv("RAY_ADDRESS", raising=False)  # a local Ray of its own, never a running one
    out = tmp_path / "bnc"
    (out / "fresh_seed1" / "train").mkdir(parents=True)
    save_config(resolve_config("bnc", "kgrl", 99), out / "fresh_seed1" / "train" / "config.yaml")
    argv = ["bench", "bnc-kgrl", "--fresh-errors", "--jobs", "2", "--out", str(out)]
    assert cli.main([*argv, "--runs", "2", "--episodes", "1"]) == 1
    printed = capsys.readouterr().out
    assert "failed: fresh_seed1: kgrl_tqc: kgrl train exited with 2" in printed
    ok, bad = (json.loads((out / n / "summary.json").read_text()) for n in ("fresh_seed0", "fresh_seed1"))
    assert ok["failed"] == {} and ok["kgrl_tqc"]["episodes"] == 1
    assert len(ok["kgrl_tqc"]["success_per_episode"]) == 1 and set(ok["kgrl_tqc"]["success_per_episode"]) <= {"0", "1"}
    assert len(ok["lfd_vanilla_kmp"]["success_per_episode"]) == 1
    assert list(bad["failed"]) == ["kgrl_tqc"] and "seed" in bad["failed"]["kgrl_tqc"]
    assert len(bad["lfd_vanilla_kmp"]["success_per_episode"]) == 1  # its vanilla arm still ran
    sweep = json.loads((out / "sweep.json").read_text())
    assert sweep["failed"] == ["fresh_seed1/train"]
    assert {t["name"] for t in sweep["trials"]} == {"fresh_seed0/train", "fresh_seed1/train"}

    assert cli.main([*argv, "--runs", "1", "--episodes", "2"]) == 0  # fresh_seed0 only
    printed = capsys.readouterr().out
    run = out / "fresh_seed0"
    assert [r["episode"] for r in read_episodes(run / "train" / "episodes.csv")] == [0, 1]
    assert [json.loads(line)["episode"] for line in (run / "lfd.jsonl").read_text().splitlines()] == [0, 1]
    summary = json.loads((run / "summary.json").read_text())
    assert summary["failed"] == {} and summary["kgrl_tqc"]["episodes"] == 2
    assert len(summary["kgrl_tqc"]["mean_force_per_episode"]) == 2
    # The report covers every run in --out and still names the refused one.
    assert "IQM [95% bootstrap CI]" in printed and "failed: fresh_seed1: kgrl_tqc" in printed
    report = json.loads((out / "report_fresh.json").read_text())
    assert list(report["failed"]) == ["fresh_seed1"]
    assert report["success_over_runs"]["success_1_10"]["runs"] == 1  # the refused run has no episodes
    vanilla = report["success_over_runs"]["vanilla_success"]
    assert vanilla["runs"] == 2 and vanilla["iqm_ci"][0] <= vanilla["iqm"] <= vanilla["iqm_ci"][1]


def test_bench_bnc_kgrl_refuses_fresh_errors_with_a_fixed_error_seed(capsys):
    assert cli.main(["bench", "bnc-kgrl", "--fresh-errors", "--fixed-error-seed", "3"]) == 2
    assert "--fixed-error-seed: cannot be combined with --fresh-errors" in capsys.readouterr().err
