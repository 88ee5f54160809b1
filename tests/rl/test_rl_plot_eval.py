"""`kgrl plot` and `kgrl eval` on toy runs; the mean ± std arithmetic of the plots."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from kgrl_drake import cli
from kgrl_drake.rl.episodes import read_episodes
from kgrl_drake.rl.plot import PlotError, figure, load_runs, mean_std, panels, plot_runs
from kgrl_drake.rl.train import train
from rl_helpers import TOY_TASK, TOY_YAML


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    dirs = []
    for method, seed, episodes in [("kgrl", 0, 4), ("kgrl", 1, 3), ("residual", 0, 4), ("residual", 1, 1)]:
        dirs.append(train(TOY_TASK, method, episodes, seed, root / f"{method}_{seed}",
                          hyperparams=TOY_YAML, progress=False))
    return dirs


def test_mean_std_over_ragged_seeds():
    mean, std, count = mean_std([np.array([1.0, 3.0, 5.0]), np.array([3.0, 5.0])])
    np.testing.assert_allclose(mean, [2.0, 4.0, 5.0])
    np.testing.assert_allclose(std, [1.0, 1.0, 0.0])
    np.testing.assert_array_equal(count, [2, 2, 1])
    smooth, _, _ = mean_std([np.array([0.0, 2.0, 4.0])], window=2)
    np.testing.assert_allclose(smooth, [0.0, 1.0, 3.0])


def test_runs_are_grouped_by_method_and_panels_follow_the_declared_columns(runs):
    grouped, reductions = load_runs(runs)
    assert sorted(grouped) == ["kgrl", "residual"]
    assert [len(r["success"]) for r in grouped["kgrl"]] == [4, 3]
    assert panels(reductions) == (["success", "obstacle_cost", "action_cost", "return"],
                                  ["wall_collisions", "constraint_violations"])


def test_one_run_given_twice_is_not_two_seeds(runs, tmp_path):
    with pytest.raises(PlotError, match="is given twice"):
        load_runs([runs[0], runs[0].parent / ".." / runs[0].parent.name / runs[0].name])
    copy = tmp_path / "copy"
    shutil.copytree(runs[0], copy)
    with pytest.raises(PlotError, match=f"repeats {runs[0]}"):
        load_runs([runs[0], copy])


def test_runs_of_two_tasks_are_refused_naming_both(runs, tmp_path):
    import yaml

    other = tmp_path / "other"
    shutil.copytree(runs[1], other)
    data = yaml.safe_load((other / "config.yaml").read_text())
    data["toy_env:other_task"] = data.pop(data["run"]["task"])   # the section is keyed by task
    data["run"]["task"] = "toy_env:other_task"
    (other / "config.yaml").write_text(yaml.safe_dump(data))
    with pytest.raises(PlotError, match=rf"^run_dirs: {other} is a toy_env:other_task run and "
                                        rf"{runs[0]} a {TOY_TASK} run; plot one task at a time$"):
        load_runs([runs[0], other])


def test_a_one_episode_run_is_drawn_as_points(runs):
    grouped, reductions = load_runs([runs[3]])
    fig = figure(grouped, panels(reductions)[0], "t")
    for ax in fig.axes:
        if ax.get_visible():
            (line,) = ax.lines
            assert len(line.get_xdata()) == 1 and line.get_marker() not in ("None", None, "")


def test_plot_writes_fig5_and_fig6_pngs(runs, tmp_path, capsys):
    paths = plot_runs(runs, tmp_path / "plots")
    assert [p.name for p in paths] == ["fig5_performance.png", "fig6_safety.png"]
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 20_000
    prefixed = plot_runs(runs[:1], tmp_path / "one.png")
    assert [p.name for p in prefixed] == ["one_fig5.png", "one_fig6.png"]
    assert cli.main(["plot", *map(str, runs), "--out", str(tmp_path / "cli"), "--smooth", "2"]) == 0
    assert "fig6_safety.png" in capsys.readouterr().out
    with pytest.raises(FileNotFoundError, match="config.yaml does not exist"):
        plot_runs([tmp_path], tmp_path / "x")


def test_runs_of_the_earlier_flat_config_are_plotted_not_resumed(runs, tmp_path):
    import yaml

    from kgrl_drake.rl.config import load_config
    from kgrl_drake.rl.train import RunDirError

    old = tmp_path / "old"
    shutil.copytree(runs[0], old)
    flat = load_config(old / "config.yaml")
    flat = {k: flat[k] for k in ("task", "method", "seed", "hyperparams", "episodes")}
    (old / "config.yaml").write_text(yaml.safe_dump(flat))
    assert [p.name for p in plot_runs([old], tmp_path / "p")] == ["fig5_performance.png",
                                                                 "fig6_safety.png"]
    with pytest.raises(RunDirError, match="written by an earlier kgrl train"):
        train(TOY_TASK, "kgrl", 5, 0, old, hyperparams=TOY_YAML, progress=False)


def test_plot_and_eval_errors_are_one_line(runs, tmp_path, capsys):
    (tmp_path / "file").write_text("x")
    assert cli.main(["plot", str(runs[0]), "--out", str(tmp_path / "file")]) == 2
    assert "out: " in capsys.readouterr().err
    bad = tmp_path / "bad"
    shutil.copytree(runs[0], bad)
    (bad / "config.yaml").write_text("run: {task: [\n")
    for command in (["plot", str(bad), "--out", str(tmp_path / "p")], ["eval", str(bad)]):
        assert cli.main(command) == 2
        err = capsys.readouterr().err
        assert "config.yaml is not valid YAML" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("field, value", [("task", [1, 2]), ("method", ""), ("algo", 3)])
def test_a_saved_run_field_of_the_wrong_type_names_the_file_and_field(runs, tmp_path, capsys,
                                                                   field, value):
    import yaml

    bad = tmp_path / "bad"
    shutil.copytree(runs[0], bad)
    data = yaml.safe_load((bad / "config.yaml").read_text())
    data["run"][field] = value
    (bad / "config.yaml").write_text(yaml.safe_dump(data))
    assert cli.main(["eval", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert f"config.yaml: run.{field}: must be a non-empty string" in err and "\n" not in err


def test_env_kwargs_the_env_refuses_name_the_run_config(runs, tmp_path, capsys):
    import yaml

    bad = tmp_path / "bad"
    shutil.copytree(runs[0], bad)
    data = yaml.safe_load((bad / "config.yaml").read_text())
    section = next(key for key in data if key != "run")  # the zoo's: keyed by env id
    data[section]["env_kwargs"] = {"bogus": 1}
    (bad / "config.yaml").write_text(yaml.safe_dump(data))
    assert cli.main(["eval", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert f"{bad / 'config.yaml'}: env_kwargs: " in err and "bogus" in err and "\n" not in err, err


@pytest.mark.parametrize("columns", ["{x: 5}", "[a, b]", "{x: [force, median]}", "{return: [r, sum]}"])
def test_a_saved_column_declaration_that_does_not_fit_is_one_line(runs, tmp_path, capsys, columns):
    """plot, eval and the run summary reduce the columns by the saved declaration."""
    import yaml

    bad = tmp_path / "bad"
    shutil.copytree(runs[0], bad)
    data = yaml.safe_load((bad / "config.yaml").read_text())
    data["run"]["episode_columns"] = yaml.safe_load(columns)
    (bad / "config.yaml").write_text(yaml.safe_dump(data))
    for command in (["plot", str(bad), "--out", str(tmp_path / "p")], ["eval", str(bad)]):
        assert cli.main(command) == 2
        err = capsys.readouterr().err
        assert "config.yaml: run.episode_columns" in err and len(err.strip().splitlines()) == 1, err


def test_plot_into_a_read_only_folder_is_one_line_for_a_non_root_user(runs):
    from rl_helpers import as_unprivileged_user, kgrl_cmd, world_readable_dir

    root = world_readable_dir()
    run = root / "run"
    shutil.copytree(runs[3], run)
    for path in [run, *run.rglob("*")]:
        path.chmod(0o755 if path.is_dir() else 0o644)
    (root / "ro").mkdir()
    (root / "ro").chmod(0o555)
    proc = as_unprivileged_user(kgrl_cmd("plot", str(run), "--out", str(root / "ro")), home=root)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip() == f"kgrl plot: error: --out: cannot write in {root / 'ro'} (permission denied)"


def test_eval_writes_a_summary_of_fresh_episodes(runs, capsys):
    run = runs[2]
    assert cli.main(["eval", str(run), "--episodes", "3", "--deterministic"]) == 0
    printed = capsys.readouterr().out
    assert "success rate" in printed and "3 deterministic episodes" in printed
    assert "obstacle cost (mean)" in printed
    result = json.loads((run / "eval.json").read_text())
    assert result["method"] == "residual" and result["episodes"] == 3 and result["deterministic"]
    assert result["seed"] == 100_000
    rows = read_episodes(run / "eval_episodes.csv")
    assert [r["episode"] for r in rows] == [0, 1, 2]
    assert list(rows[0]) == list(read_episodes(run / "episodes.csv")[0])
    assert result["summary"]["success_rate"] == pytest.approx(np.mean([r["success"] for r in rows]))
    # deterministic policy + seeded env: the evaluation repeats exactly
    assert cli.main(["eval", str(run), "--episodes", "3", "--deterministic"]) == 0
    assert read_episodes(run / "eval_episodes.csv") == rows


def test_eval_checks_its_outputs_before_the_episodes(tmp_path, capsys):
    from kgrl_drake import cli

    run = tmp_path / "run"
    (run / "eval.json").mkdir(parents=True)
    code = cli.main(["eval", str(run), "--episodes", "1"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and err == f"kgrl eval: error: DIR: {run / 'eval.json'} is a folder, expected a file name"


@pytest.mark.parametrize("content, message", [
    (b"episode,success,return,length\n0,1,1.0,5\n0,1,1.0,5\n", "episodes.csv:3: episode 0, expected 1"),
    (b"\xff\xfe\x00binary", "episodes.csv: not a text CSV file"),
])
def test_a_broken_episodes_csv_is_named(tmp_path, content, message):
    from kgrl_drake.rl.episodes import read_episodes

    path = tmp_path / "episodes.csv"
    path.write_bytes(content)
    with pytest.raises(ValueError, match=message):
        read_episodes(path)
    path.unlink()
    path.mkdir()
    with pytest.raises(ValueError, match="is a folder, expected a file"):
        read_episodes(path)
