"""The `kgrl` command's dispatch and error handling (no heavy work)."""
import subprocess
import sys

from kgrl_drake import cli
from kgrl_drake.commands import bench


def test_every_command_has_help():
    parser = cli.build_parser()
    for name in cli.COMMANDS:
        assert name in parser.format_help()


def test_bench_lists_and_rejects_unknown(capsys):
    assert bench.forward(["no-such-benchmark"]) == 2
    err = capsys.readouterr().err
    assert "unknown benchmark 'no-such-benchmark'" in err
    for name in ("kmp", "bnc", "narrow-passage"):
        assert name in bench.available()


def test_run_rejects_bad_episodes(capsys):
    assert cli.main(["run", "--episodes", "0", "--out", "unused"]) == 2
    assert "--episodes must be >= 1" in capsys.readouterr().err


def test_console_script_entry_point():
    out = subprocess.run([sys.executable, "-m", "kgrl_drake.cli", "--help"],
                         capture_output=True, text=True, check=True).stdout
    assert "bench" in out and "train" in out


def test_bench_reports_script_exit_message(tmp_path, monkeypatch, capsys):
    script = tmp_path / "bench_failing.py"
    script.write_text("import sys\nsys.exit('peer library missing: pip install it')\n")
    monkeypatch.setattr(bench.resources, "data_dir", lambda folder: tmp_path)
    assert bench.forward(["failing"]) == 1
    assert "peer library missing" in capsys.readouterr().err
