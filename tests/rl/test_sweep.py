"""`kgrl sweep` / run_sweep on a local Ray, with the toy env through the real `kgrl train`."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest

from kgrl_drake import cli
from kgrl_drake.rl.episodes import read_episodes
from kgrl_drake.rl.sweep import SweepError, Trial, run_sweep
from rl_helpers import HERE, TOY_TASK, TOY_YAML, kgrl_cmd, subprocess_env

TOY_ARGS = ("--hyperparams", str(TOY_YAML))


@pytest.fixture(scope="module")
def local_ray():
    """One small local Ray for the module: its startup dominates a sweep of toy runs."""
    import ray

    path = os.environ.get("PYTHONPATH", "")
    os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (str(HERE), path) if p)  # toy_env for kgrl train
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False,
             object_store_memory=80 * 1024 ** 2)
    yield
    ray.shutdown()
    os.environ["PYTHONPATH"] = path


def episodes_of(run_dir):
    return [r["episode"] for r in read_episodes(run_dir / "episodes.csv")]


def test_two_trials_then_a_rerun_that_extends_them_without_duplicates(local_ray, tmp_path):
    """Also: a third, failing trial stops neither of them, and the summary names it."""
    trials = [Trial(TOY_TASK, m, 0, 1, TOY_ARGS) for m in ("kgrl", "residual")]
    bad = Trial(TOY_TASK, "safe-residual", 0, 1, (*TOY_ARGS, "--set", "batch_size=-3"))
    summary = run_sweep([*trials, bad], tmp_path, max_retries=0, log=None)
    assert [r.trial.name for r in summary.results] == ["kgrl_seed0", "residual_seed0", "safe-residual_seed0"]
    assert [r.trial.name for r in summary.failed] == ["safe-residual_seed0"]
    assert "kgrl train exited with 2" in summary.failed[0].error and "batch_size" in summary.failed[0].error
    assert any(line.startswith("failed: safe-residual_seed0") for line in summary.lines())
    for name in ("kgrl_seed0", "residual_seed0"):
        assert episodes_of(tmp_path / name) == [0]
    saved = json.loads((tmp_path / "sweep.json").read_text())
    assert saved["failed"] == ["safe-residual_seed0"]
    assert [t["episodes_done"] for t in saved["trials"]] == [1, 1, 0]

    longer = [Trial(TOY_TASK, m, 0, 2, TOY_ARGS) for m in ("kgrl", "residual")]
    summary = run_sweep(longer, tmp_path, log=None)
    assert summary.ok, summary.lines()
    for name in ("kgrl_seed0", "residual_seed0"):
        assert episodes_of(tmp_path / name) == [0, 1]
    assert [r.attempts for r in summary.results] == [1, 1]

    # A sweep to fewer episodes than the runs have (a staged benchmark resumed past its
    # first stage) leaves them as they are and succeeds: kgrl train's no-op.
    summary = run_sweep(trials, tmp_path, log=None)
    assert summary.ok, summary.lines()
    assert [r.episodes_done for r in summary.results] == [2, 2]
    for name in ("kgrl_seed0", "residual_seed0"):
        assert episodes_of(tmp_path / name) == [0, 1]


def test_a_trial_whose_worker_or_trainer_is_killed_is_retried_and_resumes(local_ray, tmp_path):
    """Kill the trial's Ray worker after a checkpoint, then the retry's trainer process."""
    trial = Trial(TOY_TASK, "kgrl", 3, 40, (*TOY_ARGS, "--checkpoint-every", "2"))
    run_dir, pid_file = tmp_path / trial.name, tmp_path / "logs" / f"{trial.name}.pid"
    killed: list[int] = []

    def checkpoints():
        return {p.name for p in (run_dir / "checkpoints").glob("ep_*")}

    def kill_when(ready, which, deadline):
        while time.monotonic() < deadline:
            if ready() and pid_file.is_file():
                pids = [int(p) for p in pid_file.read_text().split()]
                os.kill(pids[which], signal.SIGKILL)
                killed.append(pids[0])
                return True
            time.sleep(0.02)
        return False

    def killer():
        deadline = time.monotonic() + 600  # a loaded machine starves Ray's niced workers for minutes
        if not kill_when(lambda: bool(checkpoints()), 0, deadline):  # the Ray worker
            return
        seen = checkpoints()
        # The retry (a new worker) writes a new checkpoint: kill its trainer.
        kill_when(lambda: int(pid_file.read_text().split()[0]) != killed[0] and bool(checkpoints() - seen),
                  1, deadline)

    thread = threading.Thread(target=killer)
    thread.start()
    summary = run_sweep([trial], tmp_path, max_retries=3, log=None)
    thread.join()
    assert len(killed) == 2, "the trial finished before both kills"
    (result,) = summary.results
    assert result.ok, summary.lines()
    assert result.attempts == 3
    assert episodes_of(run_dir) == list(range(40))  # none lost, none twice
    log = (tmp_path / "logs" / f"{trial.name}.log").read_text()
    assert f"worker pid {killed[0]}" in log and "exit code -9" in log


def test_a_trial_wider_than_every_node_is_refused_not_left_waiting(local_ray, tmp_path):
    """The module's Ray has 2 CPUs: a 3-CPU trial could never start, and Ray would wait."""
    started = time.monotonic()
    with pytest.raises(SweepError, match=r"^cpus_per_trial \(--cpus-per-trial\): 3 CPUs per "
                                         r"trial, but the widest node of this Ray has 2"):
        run_sweep([Trial(TOY_TASK, "kgrl", 0, 1)], tmp_path, cpus_per_trial=3, log=None)
    assert time.monotonic() - started < 30


def test_bad_sweep_settings_are_one_line_errors_naming_the_field(tmp_path, capsys):
    with pytest.raises(SweepError, match="episodes"):
        Trial(TOY_TASK, "kgrl", 0, 0)
    with pytest.raises(SweepError, match="unique names"):
        run_sweep([Trial(TOY_TASK, "kgrl", 0, 1)] * 2, tmp_path)
    with pytest.raises(SweepError, match="name"):
        Trial(TOY_TASK, "kgrl", 0, 1, name="../elsewhere")
    for argv, field in ((["--seeds", "0,x"], "--seeds"), (["--methods", "kgrl,fancy"], "--methods"),
                        (["--episodes", "0"], "--episodes"), (["--cpus-per-trial", "0"], "--cpus-per-trial"),
                        (["--cpus-per-trial", "inf"], "--cpus-per-trial"),
                        (["--address", ""], "--address: must not be empty"),
                        # checked before Ray starts, as every trial's kgrl train would
                        (["--set", "foo=1"], "foo: not a TQC argument"),
                        (["--checkpoint-every", "0"], "checkpoint_every"),
                        (["--hyperparams", str(tmp_path / "missing.yml")], "missing.yml")):
        base = {"--methods": "kgrl", "--seeds": "0", "--episodes": "1", "--hyperparams": str(TOY_YAML)}
        base.update(dict(zip(argv[::2], argv[1::2])))
        args = ["sweep", "--task", TOY_TASK, "--out", str(tmp_path / "x")]
        for key, value in base.items():
            args += [key, value]
        try:
            code = cli.main(args)
        except SystemExit as exit_:  # argparse's own check of --methods' type
            code = exit_.code
        assert code == 2
        err = capsys.readouterr().err.strip()
        assert field in err and len(err.splitlines()) == 1 and "Traceback" not in err


def test_killing_the_driver_and_rerunning_resumes_every_trial(tmp_path):
    """SIGKILL `kgrl sweep` (its local Ray goes with it) after a checkpoint; rerun the command.
    The run trains with the sweep's ``--algo`` before and after the kill."""
    out = tmp_path / "sweep"
    argv = kgrl_cmd("sweep", "--task", TOY_TASK, "--hyperparams", str(TOY_YAML), "--methods", "kgrl",
                    "--seeds", "4", "--episodes", "24", "--checkpoint-every", "2", "--num-cpus", "1",
                    "--algo", "fast_tqc", "--out", str(out))
    driver = subprocess.Popen(argv, env=subprocess_env(), stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL, start_new_session=True)
    run_dir = out / "kgrl_seed4"
    deadline = time.monotonic() + 180
    while not list((run_dir / "checkpoints").glob("ep_*")) and time.monotonic() < deadline:
        assert driver.poll() is None, "the sweep ended before it could be killed"
        time.sleep(0.05)
    driver.kill()
    driver.wait()
    partial = len(read_episodes(run_dir / "episodes.csv"))
    assert 1 <= partial < 24
    rerun = subprocess.run(argv, env=subprocess_env(), capture_output=True, text=True, timeout=300)
    assert rerun.returncode == 0, rerun.stdout + rerun.stderr
    assert episodes_of(run_dir) == list(range(24))  # none lost, none twice
    assert json.loads((out / "sweep.json").read_text())["ok"]
    assert "algo: fast_tqc" in (run_dir / "config.yaml").read_text()


@pytest.mark.parametrize("failure", [ConnectionError, RuntimeError])
def test_an_unreachable_address_is_an_error_naming_it(tmp_path, capsys, monkeypatch, failure):
    # "auto" joins any Ray running on this machine (this module's own included), so the
    # connection failure is Ray's answer, stood in for here: ConnectionError where nothing
    # listens, RuntimeError for an address Ray cannot parse ("Module: bogus does not exist").
    import ray

    def refuse(address=None, **kwargs):
        raise failure(f"Could not find any running Ray instance at {address}")

    monkeypatch.setattr(ray, "is_initialized", lambda: False)
    monkeypatch.setattr(ray, "init", refuse)
    with pytest.raises(SweepError, match="address 'ray://nowhere:10001': cannot connect"):
        run_sweep([Trial(TOY_TASK, "kgrl", 0, 1)], tmp_path, address="ray://nowhere:10001")
    code = cli.main(["sweep", "--task", TOY_TASK, "--hyperparams", str(TOY_YAML), "--methods", "kgrl",
                     "--seeds", "0", "--episodes", "1", "--address", "auto", "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "address 'auto'" in err and len(err.splitlines()) == 1


def test_an_address_where_nothing_listens_is_refused_at_once_without_ray(tmp_path, capsys,
                                                                         monkeypatch):
    """Ray retries an address where nothing listens for minutes; the sweep checks that it
    accepts a TCP connection first, and refuses a malformed one."""
    import socket

    import ray

    # An initialised Ray (this module's own, when it runs) would be reused, address or not.
    monkeypatch.setattr(ray, "is_initialized", lambda: False)

    with socket.socket() as probe:       # a port that was just free: nothing listens there
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    for address, why in ((f"127.0.0.1:{port}", "cannot connect to a Ray cluster (nothing answers"),
                         (f"ray://127.0.0.1:{port}", "cannot connect"),
                         ("head", "expected auto, HOST:PORT or ray://HOST:PORT"),
                         ("ray://head", "expected auto"), ("head:99999", "expected auto")):
        t0 = time.monotonic()
        code = cli.main(["sweep", "--task", TOY_TASK, "--hyperparams", str(TOY_YAML), "--methods",
                         "kgrl", "--seeds", "0", "--episodes", "1", "--address", address,
                         "--out", str(tmp_path / "out")])
        err = capsys.readouterr().err.strip()
        assert code == 2 and f"address {address!r}: {why}" in err and len(err.splitlines()) == 1, err
        assert time.monotonic() - t0 < 30.0
    assert not (tmp_path / "out").exists()  # nothing written for an address it cannot join
    # ray.init reads RAY_ADDRESS when given none; the sweep checks that address alike.
    monkeypatch.setenv("RAY_ADDRESS", f"127.0.0.1:{port}")
    code = cli.main(["sweep", "--task", TOY_TASK, "--hyperparams", str(TOY_YAML), "--methods", "kgrl",
                     "--seeds", "0", "--episodes", "1", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and f"address '127.0.0.1:{port}': cannot connect" in err, err


@pytest.mark.parametrize("argv, algo", [([], "tqc"), (["--algo", "fast_tqc"], "fast_tqc")])
def test_the_sweep_command_passes_its_algorithm_to_every_run(argv, algo):
    from kgrl_drake.commands.sweep import trials_from_args

    args = cli.build_parser().parse_args(["sweep", "--task", TOY_TASK, "--hyperparams", str(TOY_YAML),
                                          "--methods", "kgrl,residual", "--seeds", "0,1",
                                          "--episodes", "1", "--out", "sw", *argv])
    trials = trials_from_args(args)
    assert len(trials) == 4
    for trial in trials:
        i = trial.args.index("--algo")
        assert trial.args[i + 1] == algo and trial.command(Path("sw"))[-len(trial.args):] == list(trial.args)
