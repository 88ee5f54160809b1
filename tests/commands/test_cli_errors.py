"""Bad input and failed writes end a `kgrl` command with one line naming the file or field."""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import pytest

from cli_helpers import NOBODY, assert_one_line_error, can_switch_user, run_kgrl
from kgrl_drake import cli


@pytest.fixture
def demos_npz(tmp_path) -> Path:
    from kgrl_drake.kmp import Demonstrations

    s = np.tile(np.linspace(0.0, 1.0, 20), (2, 1))
    path = tmp_path / "demos.npz"
    Demonstrations(s, np.zeros((2, 20, 6)) + s[..., None]).save(path)
    return path


@pytest.fixture
def no_simulation(monkeypatch):
    """Fail the test if a command starts simulating: its checks must come first."""
    from kgrl_drake.tasks.bnc import episode

    def refuse(*args, **kwargs):
        raise AssertionError("simulated before checking its arguments")

    monkeypatch.setattr(episode, "run_episode", refuse)


def _in_process(capsys, *argv) -> tuple[int, str]:
    status = cli.main(list(argv))
    return status, capsys.readouterr().err.strip()


# ---- demonstrations files -------------------------------------------------------------
@pytest.mark.parametrize("damage", ["truncated", "empty", "garbage"])
def test_broken_demos_file_is_named(damage, demos_npz, capsys, no_simulation):
    data = demos_npz.read_bytes()
    demos_npz.write_bytes({"truncated": data[: len(data) // 2], "empty": b"",
                           "garbage": os.urandom(512)}[damage])
    status, err = _in_process(capsys, "sim", "--policy", "replay", "--demos", str(demos_npz))
    assert status == 2 and "\n" not in err and "Traceback" not in err
    assert err.startswith("kgrl sim: error: --demos") and str(demos_npz) in err


def test_a_folder_as_demos_is_refused(tmp_path, capsys, no_simulation):
    status, err = _in_process(capsys, "sim", "--policy", "replay", "--demos", str(tmp_path))
    assert status == 2
    assert err == f"kgrl sim: error: --demos: {tmp_path} is a folder, expected a file"


# ---- output paths, checked before any work -------------------------------------------
def test_record_must_be_html(tmp_path, capsys, no_simulation):
    status, err = _in_process(capsys, "sim", "--record", str(tmp_path / "x.txt"))
    assert status == 2
    assert err == f"kgrl sim: error: --record: '{tmp_path / 'x.txt'}' must end in .html"
    status, err = _in_process(capsys, "sim", "--record", str(tmp_path / ".html"))
    assert (status, err) == (2, f"kgrl sim: error: --record: '{tmp_path / '.html'}' needs a file "
                                "name before .html")


def test_record_into_a_folder_or_under_a_file_is_refused(tmp_path, capsys, no_simulation):
    folder = tmp_path / "rec.html"
    folder.mkdir()
    status, err = _in_process(capsys, "sim", "--record", str(folder))
    assert status == 2 and "is a folder" in err
    a_file = tmp_path / "plain"
    a_file.write_text("x")
    status, err = _in_process(capsys, "sim", "--record", str(a_file / "rec.html"))
    assert status == 2 and f"inside {a_file}, which is a file" in err


def test_demos_out_is_a_folder(tmp_path, capsys):
    out = tmp_path / "d.npz"
    out.mkdir()
    status, err = _in_process(capsys, "demos", "--task", "narrow-passage", "--n", "1",
                              "--out", str(out))
    assert status == 2 and err == f"kgrl demos: error: --out: {out} is a folder, expected a file name"


@pytest.fixture
def read_only_dir():
    """A folder another user can read but not write (root ignores modes: see run_kgrl)."""
    if not can_switch_user():
        pytest.skip("needs root and setpriv to run the command as an unprivileged user")
    base = Path(tempfile.mkdtemp(prefix="kgrl-ro-"))
    base.chmod(0o755)
    ro = base / "ro"
    ro.mkdir(mode=0o755)
    yield ro


def test_outputs_in_a_read_only_folder_are_refused_before_work(read_only_dir):
    proc = run_kgrl("sim", "--policy", "hold", "--duration", "5",
                    "--record", read_only_dir / "bnc.html", user=NOBODY)
    assert_one_line_error(proc, "sim", "--record", f"cannot write in {read_only_dir}")
    assert proc.stdout == ""  # nothing simulated
    proc = run_kgrl("demos", "--task", "narrow-passage", "--n", "1",
                    "--out", read_only_dir / "sub" / "d.npz", user=NOBODY)
    assert_one_line_error(proc, "demos", "--out", f"cannot write in {read_only_dir}")


# ---- malformed YAML, unexpected errors -----------------------------------------------
def test_malformed_scenario_yaml_names_file_and_line(tmp_path, capsys):
    bad = tmp_path / "scenario.yaml"
    bad.write_text("plant:\n  time_step: [0.002\ndriver: arm\n")
    status, err = _in_process(capsys, "sim", "--scenario", str(bad))
    assert status == 2 and "\n" not in err
    assert err.startswith(f"kgrl sim: error: {bad}:") and "malformed YAML" in err


def test_an_unexpected_exception_is_one_line_and_debug_shows_it(monkeypatch, capsys):
    from kgrl_drake.commands import demos

    def broken(args):
        raise RuntimeError("solver\nexploded")

    monkeypatch.setattr(demos, "main", broken)
    status, err = _in_process(capsys, "demos", "--task", "bnc", "--out", "x.npz")
    assert status == 1
    assert err == "kgrl demos: error: RuntimeError: solver exploded (--debug shows the traceback)"
    with pytest.raises(RuntimeError, match="exploded"):
        cli.main(["--debug", "demos", "--task", "bnc", "--out", "x.npz"])
    with pytest.raises(RuntimeError, match="exploded"):   # anywhere on the line
        cli.main(["demos", "--task", "bnc", "--out", "x.npz", "--debug"])


def test_an_unknown_option_is_named_by_its_command_and_bench_without_a_name_is_an_error(capsys):
    with pytest.raises(SystemExit) as exit_:   # argparse's way out, as for every option error
        cli.main(["eval", "somewhere", "--bogus"])
    assert exit_.value.code == 2 and capsys.readouterr().err.strip() == (
        "kgrl eval: error: unrecognized arguments: --bogus (see kgrl eval --help)")
    assert cli.main(["bench"]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.startswith("usage: kgrl bench NAME")
    assert cli.main(["bench", "--help"]) == 0
    assert capsys.readouterr().out.startswith("usage: kgrl bench NAME")


def test_an_oserror_names_the_file(monkeypatch, capsys):
    from kgrl_drake.commands import demos

    def disk_full(args):
        raise OSError(28, "No space left on device", "/data/demos.npz")

    monkeypatch.setattr(demos, "main", disk_full)
    status, err = _in_process(capsys, "demos", "--task", "bnc", "--out", "x.npz")
    assert (status, err) == (2, "kgrl demos: error: /data/demos.npz: No space left on device")


def test_help_lists_every_benchmark_script():
    from kgrl_drake import resources

    scripts = sorted(p.stem[len("bench_"):].replace("_", "-")
                     for p in resources.data_dir("benchmarks").glob("bench_*.py"))
    assert "bnc-kgrl" in scripts
    text = " ".join(cli.build_parser().format_help().split())
    for name in scripts:
        assert name in text, name


def test_run_out_must_be_a_folder(tmp_path, capsys):
    a_file = tmp_path / "out"
    a_file.write_text("not a folder")
    status, err = _in_process(capsys, "run", "--only", "fig2", "--out", str(a_file))
    assert (status, err) == (2, f"kgrl run: error: --out: {a_file} is a file, expected a folder")


@pytest.mark.parametrize("argv, fragments", [
    (["sim", "--task", "bnc", "--seed", "-5"], ["argument --seed: must be an integer in [0, 4294967295], got -5"]),
    (["demos", "--task", "bnc", "--seed", "x", "--out", "d.npz"], ["argument --seed:", "'x'"]),
    (["run", "--seed", "-1"], ["argument --seed:", "-1"]),
    (["sim", "--policy", "nonsense"], ["argument --policy: invalid choice: 'nonsense'"]),
    (["train", "--episodes", "many", "--out", "r"], ["argument --episodes: invalid int value: 'many'"]),
    (["bench", "bnc", "--seeds", "0"], ["--seeds must be >= 1, got 0"]),
    (["bench", "tqc", "--threads", "two"], ["--threads must be comma-separated integers"]),
    (["bench", "kmp", "--families", "bogus"], ["argument --families: invalid choice: 'bogus'"]),
    (["bench", "bnc-kgrl", "--episodes", "abc"], ["argument --episodes: invalid int value: 'abc'"]),
    (["bench", "bnc-kgrl", "--runs", "1", "--seed", "-1"], ["argument --seed: must be an integer in [0, 4294967295]"]),
    (["bench", "bnc-kgrl", "--runs", "1", "--error-seed-base", "-3"], ["argument --error-seed-base:", "-3"]),
    (["bench", "bnc-kgrl", "--fixed-error-seed", "-4"], ["argument --fixed-error-seed:", "-4"]),
    (["bench", "kmp", "--seed", "-1"], ["argument --seed:", "-1"]),
    (["train", "--seed", "4294967296", "--out", "r"], ["argument --seed:", "4294967296"]),
    (["eval", "r", "--seed", "-1"], ["argument --seed:", "-1"]),
    (["sim", "--duration", "inf"], ["--duration:", "inf"]),
    (["bench", "bnc-kgrl", "--episodes", "0"], ["--episodes", "0"]),
])
def test_argument_errors_are_one_line_naming_the_argument(argv, fragments):
    """argparse's own errors too (it prints the usage above them by default)."""
    command = " ".join(argv[:2]) if argv[0] == "bench" else argv[0]
    line = assert_one_line_error(run_kgrl(*argv), command, *fragments)
    assert line.endswith(f"(see kgrl {command} --help)")


@pytest.mark.parametrize("seeds, message", [("0,-1", "--seeds: each must be an integer in [0, 4294967295], got -1"),
                                           ("0,99999999999999999999", "--seeds: each must be an integer in [0, 4294967295]")])
def test_sweep_seeds_out_of_range_are_refused_before_ray_starts(tmp_path, seeds, message):
    out = tmp_path / "sweep"
    proc = run_kgrl("sweep", "--task", "narrow-passage", "--methods", "kgrl", "--seeds", seeds,
                    "--episodes", "1", "--out", out)
    assert_one_line_error(proc, "sweep", message)
    assert not out.exists()


def test_empty_names_and_paths_of_the_wrong_kind_are_named_by_option(tmp_path):
    """An empty --task fell back to the default task; a file given as an output folder, or
    a folder as the scenario, gave OS messages that named no option."""
    afile = tmp_path / "afile"
    afile.write_text("x")
    cases = [
        (("train", "--task", "", "--method", "kgrl", "--out", tmp_path / "r"), "train",
         "argument --task: must not be empty"),
        (("train", "--env", "", "--out", tmp_path / "r"), "train", "argument --env: must not be empty"),
        (("sweep", "--methods", "kgrl", "--seeds", "0", "--episodes", "1", "--out", afile), "sweep",
         f"--out: {afile} is a file, expected a folder"),
        (("bench", "narrow-passage", "--out", afile / "x"), "bench",
         f"--out: {afile / 'x'} is inside {afile}, which is a file"),
        (("bench", "bnc-kgrl", "--out", afile), "bench bnc-kgrl", f"--out: {afile} is a file"),
        (("sim", "--scenario", tmp_path), "sim", f"--scenario: {tmp_path} is a folder, expected a file"),
        (("sim", "--scenario", tmp_path / "nope.yaml"), "sim", "--scenario: " + str(tmp_path / "nope.yaml") + " does not exist"),
    ]
    for argv, command, message in cases:
        assert_one_line_error(run_kgrl(*argv), command, message)
    assert afile.read_text() == "x" and not (tmp_path / "r").exists()


def test_a_report_on_a_folder_without_runs_is_refused(tmp_path):
    # A typo in --out used to print an all-n/a table, write it there and exit 0.
    typo = tmp_path / "narow_passage"
    proc = run_kgrl("bench", "narrow-passage", "--report", "--out", str(typo))
    assert_one_line_error(proc, "bench", "--report: no runs with an episodes.csv in")
    assert not typo.exists()


def test_a_missing_hyperparameter_file_is_bad_input(tmp_path):
    proc = run_kgrl("train", "--method", "kgrl", "--episodes", "1", "--out", str(tmp_path / "r"),
                    "--hyperparams", str(tmp_path / "missing.yml"))
    assert_one_line_error(proc, "train", "hyperparams file", "missing.yml does not exist")
    assert not (tmp_path / "r").exists()


def test_demonstrations_of_another_task_are_named_by_option(tmp_path, capsys):
    demos = tmp_path / "np.npz"
    assert run_kgrl("demos", "--task", "narrow-passage", "--n", "2", "--samples", "20",
                    "--out", str(demos)).returncode == 0
    for argv, command in ((["sim", "--policy", "replay"], "sim"),
                          (["bench", "bnc", "--seeds", "1", "--json", str(tmp_path / "b.json")], "bench")):
        proc = run_kgrl(*argv, "--demos", str(demos))
        assert_one_line_error(proc, command, "--demos: expected 6 outputs [x y z a_z a_y a_x], got 2")
    proc = run_kgrl("demos", "--task", "narrow-passage", "--n", "1", "--out", str(tmp_path / "d.npz"))
    assert_one_line_error(proc, "demos", "--n: narrow-passage takes 2 to 1000, got 1")
    # the bounds the generators and the scenarios hold, named as the options
    for argv, message in ((["--n", "100000000"], "--n: narrow-passage takes 2 to 1000"),
                          (["--samples", "2"], "--samples: narrow-passage takes 10 to 100000, got 2")):
        status, err = _in_process(capsys, "demos", "--task", "narrow-passage", *argv,
                                  "--out", str(tmp_path / "d.npz"))
        assert status == 2 and err.startswith(f"kgrl demos: error: {message}"), err


def test_sim_options_that_only_a_recording_or_a_replay_uses_are_refused_alone(capsys):
    for argv, message in ((["--camera", "close"], "--camera: only used with --record"),
                          (["--demos", "d.npz"], "--demos: only used with --policy replay")):
        status, err = _in_process(capsys, "sim", "--task", "bnc", *argv)
        assert (status, err) == (2, f"kgrl sim: error: {message}")
