"""Training on the toy env through the real code paths: CSV, seeding, resume, config checks."""
from __future__ import annotations

import csv
import json
import signal
import socket
import subprocess
import shutil
import time

import pytest
import yaml

from kgrl_drake import cli
from kgrl_drake.rl import checkpoint as ckpt
from kgrl_drake.rl.algos import AlgoError
from kgrl_drake.rl.config import ConfigMismatchError
from kgrl_drake.rl.episodes import read_episodes
from kgrl_drake.rl.train import RunDirError, train
from rl_helpers import REPO, TOY_TASK, TOY_YAML, kgrl_cmd, subprocess_env

FAST = dict(hyperparams=TOY_YAML, progress=False)
HEADER = ("episode,success,return,length,wall_collisions,constraint_violations,obstacle_cost,"
          "action_cost")


def _run(out, method="kgrl", episodes=6, seed=0, **kw):
    return train(TOY_TASK, method, episodes, seed, out, **{**FAST, **kw})


def _tb_scalars(run):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run / "tb"))
    events.Reload()
    return events


def test_outputs_columns_and_contents(tmp_path):
    out = _run(tmp_path / "run", method="residual", episodes=6, checkpoint_every=4)
    assert (out / "episodes.csv").read_text().splitlines()[0] == HEADER
    rows = read_episodes(out / "episodes.csv")
    assert [r["episode"] for r in rows] == list(range(6))
    for r in rows:
        assert r["success"] in (0, 1) and 1 <= r["length"] <= 40
        assert r["obstacle_cost"] <= 0 and r["action_cost"] < 0
        # return = Σ(r_a + r_o + r_T) with r_T = 200 on success only (Eq. 18-20)
        assert r["return"] == pytest.approx(r["obstacle_cost"] + r["action_cost"] + 200 * r["success"])
    doc = yaml.safe_load((out / "config.yaml").read_text())
    run = doc["run"]
    assert (run["task"], run["method"], run["seed"], run["algo"]) == (TOY_TASK, "residual", 0, "tqc")
    assert doc[TOY_TASK]["train_freq"] == 8 and doc[TOY_TASK]["gradient_steps"] == 8
    assert run["episode_columns"]["obstacle_cost"] == ["r_o", "sum"]
    assert {"torch", "stable-baselines3", "sb3-contrib", "drake"} <= set(run["versions"])
    assert [e for e, _ in ckpt.list_checkpoints(out / "checkpoints")] == [4, 6]
    assert (out / "model.zip").is_file()
    # SB3's Monitor CSV with the task's info keys, one row per episode
    with (out / "monitor.csv").open() as f:
        assert f.readline().startswith("#")
        monitor = list(csv.DictReader(f))
    assert list(monitor[0]) == ["r", "l", "t", "is_success", "collisions", "constraint_violations"]
    assert [int(m["l"]) for m in monitor] == [r["length"] for r in rows]
    # SB3's standard TensorBoard tags beside the episode columns
    events = _tb_scalars(out)
    tags = set(events.Tags()["scalars"])
    assert {"rollout/ep_rew_mean", "rollout/success_rate", "time/fps", "train/critic_loss",
            "episode/success", "episode/obstacle_cost", "episode/wall_collisions"} <= tags
    assert [e.value for e in events.Scalars("episode/success")] == [r["success"] for r in rows]
    progress = json.loads((out / "progress.json").read_text())
    assert progress["finished"] and progress["episodes_done"] == 6
    from sb3_contrib import TQC
    assert TQC.load(out / "model.zip")._n_updates > 0  # learning happened


def test_same_seed_same_csv_other_seed_differs(tmp_path):
    a = _run(tmp_path / "a", method="residual", episodes=5, seed=7)
    b = _run(tmp_path / "b", method="residual", episodes=5, seed=7)
    c = _run(tmp_path / "c", method="residual", episodes=5, seed=8)
    csv_text = lambda d: (d / "episodes.csv").read_text()  # noqa: E731
    assert csv_text(a) == csv_text(b)
    assert csv_text(a) != csv_text(c)


@pytest.mark.parametrize("seed, chunk_end", [(3, False), (0, True)])
def test_extending_a_finished_run_equals_an_uninterrupted_one(tmp_path, seed, chunk_end):
    """Resume from the final checkpoint of a shorter run reproduces the longer run exactly,
    whether the boundary falls mid update-chunk (train_freq 8: the resumed run continues
    the chunk) or at its end (the resumed run first does the chunk's gradient steps)."""
    ref = _run(tmp_path / "ref", episodes=7, seed=seed, checkpoint_every=3)
    part = _run(tmp_path / "part", episodes=4, seed=seed, checkpoint_every=3)
    assert len(read_episodes(part / "episodes.csv")) == 4
    chunk_steps = ckpt.load_state(part / "checkpoints" / "ep_000004")["step"]["chunk_steps"]
    assert (chunk_steps == 8) == chunk_end
    _run(part, episodes=7, seed=seed, checkpoint_every=3)
    assert (part / "episodes.csv").read_text() == (ref / "episodes.csv").read_text()


def test_resume_after_sigkill_loses_and_repeats_no_episode(tmp_path):
    """SIGKILL a `kgrl train` subprocess after its first checkpoint, rerun, compare."""
    episodes, seed = 24, 5
    out = tmp_path / "killed"
    args = ["train", "--task", TOY_TASK, "--method", "residual", "--episodes", str(episodes),
            "--seed", str(seed), "--out", str(out), "--hyperparams", str(TOY_YAML),
            "--checkpoint-every", "3", "--quiet"]
    proc = subprocess.Popen(kgrl_cmd(*args), cwd=REPO, env=subprocess_env(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    first = out / "checkpoints" / "ep_000003" / "meta.json"
    deadline = time.monotonic() + 90
    while not first.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    time.sleep(0.3)  # let it write a few episodes past the checkpoint
    proc.send_signal(signal.SIGKILL)
    stderr = proc.communicate(timeout=30)[1].decode()
    assert proc.returncode == -signal.SIGKILL, f"training ended on its own before the kill: {stderr}"
    killed_at = ckpt.list_checkpoints(out / "checkpoints")[-1][0]
    assert 3 <= killed_at < episodes
    assert not (out / "model.zip").exists()

    assert cli.main(args) == 0  # the rerun (in this process, to save a torch import)
    rows = read_episodes(out / "episodes.csv")
    assert [r["episode"] for r in rows] == list(range(episodes))  # each exactly once
    # ...and they are the episodes an uninterrupted run produces.
    ref = _run(tmp_path / "ref", method="residual", episodes=episodes, seed=seed, checkpoint_every=3)
    assert (out / "episodes.csv").read_text() == (ref / "episodes.csv").read_text()
    # TensorBoard holds every episode once, at the uninterrupted run's steps
    steps = [e.step for e in _tb_scalars(out).Scalars("episode/success")]
    assert steps == [e.step for e in _tb_scalars(ref).Scalars("episode/success")]
    assert len(steps) == episodes


def test_a_resumed_writer_sorts_after_a_killed_one_from_the_same_second(tmp_path):
    """TensorBoard applies a purge only to event files that sort before it; a killed
    run's file from this very second with a larger pid must still come first."""
    import torch.utils.tensorboard  # noqa: F401  (imported first: the import takes seconds)

    from kgrl_drake.rl.train import _tensorboard_logger

    second = f"{int(time.time()):010d}"
    killed = tmp_path / f"events.out.tfevents.{second}.{socket.gethostname()}.9999999999.0"
    killed.write_bytes(b"")
    logger = _tensorboard_logger(tmp_path, purge_step=0)
    logger.close()
    assert sorted(p.name for p in tmp_path.glob("events.out.tfevents.*"))[0] == killed.name


@pytest.fixture(scope="module")
def four_episodes(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("ref") / "ref", episodes=4, seed=4, checkpoint_every=1)


@pytest.mark.parametrize("damaged", ["model.zip", "replay_buffer.pkl", "state.pkl"])
def test_a_damaged_checkpoint_falls_back_to_the_newest_intact_one(tmp_path, damaged, four_episodes):
    out = _run(tmp_path / "run", episodes=3, seed=4, checkpoint_every=1)
    path = out / "checkpoints" / "ep_000003" / damaged
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])  # truncated
    notes = []
    _run(out, episodes=4, seed=4, checkpoint_every=1, log=notes.append)
    assert any(f"checkpoint ep_000003 is damaged: {damaged}" in n for n in notes)
    assert any("from checkpoints/ep_000002 (episode 2" in n for n in notes)
    assert (out / "episodes.csv").read_text() == (four_episodes / "episodes.csv").read_text()
    assert (out / "checkpoints" / "damaged_ep_000003" / damaged).is_file()  # kept, set aside
    assert [e for e, _ in ckpt.list_checkpoints(out / "checkpoints")] == [3, 4]


def test_resume_with_other_config_is_refused_naming_the_field(tmp_path, capsys):
    out = _run(tmp_path / "run", episodes=2, seed=1)
    before = (out / "episodes.csv").read_text()
    with pytest.raises(ConfigMismatchError, match="hyperparams.learning_rate") as err:
        _run(out, episodes=4, seed=1, overrides=["learning_rate=0.0005"])
    assert "saved 0.001, now 0.0005" in str(err.value)
    with pytest.raises(ConfigMismatchError, match="method: saved 'kgrl', now 'residual'"):
        _run(out, method="residual", episodes=4, seed=1)
    code = cli.main(["train", "--task", TOY_TASK, "--method", "kgrl", "--episodes", "4",
                     "--seed", "2", "--out", str(out), "--hyperparams", str(TOY_YAML), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1
    assert "in seed: saved 1, now 2. Use the saved settings" in err
    assert (out / "episodes.csv").read_text() == before  # nothing saved was touched


def test_saved_config_reproduces_the_run_as_hyperparams(tmp_path):
    a = _run(tmp_path / "a", episodes=3, seed=2, overrides=["batch_size=16", "tau=0.05"])
    b = train(TOY_TASK, "kgrl", 3, 2, tmp_path / "b", hyperparams=a / "config.yaml", progress=False)
    assert (a / "episodes.csv").read_text() == (b / "episodes.csv").read_text()
    doc = yaml.safe_load((b / "config.yaml").read_text())
    assert doc[TOY_TASK]["tau"] == 0.05 and doc["run"]["overrides"] == {}


def test_the_scenario_and_its_hash_are_recorded(tmp_path):
    from kgrl_drake.rl.config import scenario_record
    from toy_env import ToyPassageEnv

    class WithScenario(ToyPassageEnv):
        scenario = {"goal": [0.0, 1.0], "noise": 0.02}

    data, digest = scenario_record(WithScenario())
    assert data == {"goal": [0.0, 1.0], "noise": 0.02} and len(digest) == 64
    assert scenario_record(ToyPassageEnv()) == (None, None)


def test_stale_rows_after_the_checkpoint_are_dropped(tmp_path):
    """Rows a killed run wrote after its last checkpoint are redone, not kept."""
    import shutil

    from kgrl_drake.fileio import atomic_write_text

    out = _run(tmp_path / "run", episodes=4, seed=3, checkpoint_every=2)
    rows = (out / "episodes.csv").read_text().splitlines()
    shutil.rmtree(out / "checkpoints" / "ep_000004")  # as if killed after episode 3's row
    (out / "model.zip").unlink()
    atomic_write_text(out / "episodes.csv", "\n".join(rows[:4] + ["3,0,1.0,1,0,0,0.0,-0.1"]) + "\n")
    _run(out, episodes=4, seed=3, checkpoint_every=2)
    assert (out / "episodes.csv").read_text().splitlines() == rows
    assert len((out / "monitor.csv").read_text().splitlines()) == 2 + 4  # header + 4 episodes


@pytest.mark.parametrize("damage", ["replace", "delete", "row"])
def test_a_resume_never_appends_to_a_monitor_csv_that_is_not_monitors(tmp_path, damage):
    """Resuming over a garbage, missing or torn monitor.csv leaves a valid Monitor log (its
    header, then one row per episode of this run) and keeps the damaged file aside."""
    out = _run(tmp_path / "run", episodes=2, seed=3, checkpoint_every=2)
    monitor = out / "monitor.csv"
    lines = monitor.read_text().splitlines(keepends=True)
    if damage == "replace":
        monitor.write_text("garbage\n")
    elif damage == "delete":
        monitor.unlink()
    else:
        monitor.write_text("".join(lines[:2]) + "1.5,not a length\n" + "".join(lines[3:]))
    _run(out, episodes=4, seed=3, checkpoint_every=2)
    with monitor.open() as f:
        assert f.readline().startswith("#")
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == ["r", "l", "t", "is_success", "collisions", "constraint_violations"]
    assert all(float(r["l"]) > 0 for r in rows)
    assert len(rows) == 2  # episodes 3 and 4: those before are in episodes.csv and set aside
    aside = sorted(p.name for p in out.glob("monitor.damaged-*.csv"))
    assert aside == ([] if damage == "delete" else ["monitor.damaged-1.csv"])


def test_nothing_to_train_on_a_broken_episodes_csv_is_one_error_not_a_no_op_then_an_error(
        tmp_path, capsys):
    run = _run(tmp_path / "r", episodes=2)
    lines = (run / "episodes.csv").read_text().splitlines()
    (run / "episodes.csv").write_text("\n".join(lines[:2] + ["1,1,2.0"]) + "\n")
    code = cli.main(["train", "--task", TOY_TASK, "--method", "kgrl", "--episodes", "1", "--seed",
                     "0", "--out", str(run), "--hyperparams", str(TOY_YAML), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "episodes.csv:3: 3 cells for" in err and "nothing changed" not in err, err


def test_fewer_episodes_than_done_is_a_said_no_op(tmp_path):
    out = _run(tmp_path / "run", episodes=3, seed=0)
    before = {p.name: p.read_bytes() for p in (out / "config.yaml", out / "episodes.csv")}
    notes = []
    _run(out, episodes=2, seed=0, log=notes.append)
    assert notes == [f"{out} already has 3 episodes (asked for 2): nothing to train, nothing changed"]
    assert {p.name: p.read_bytes() for p in (out / "config.yaml", out / "episodes.csv")} == before


def test_a_refused_first_run_leaves_no_config(tmp_path, capsys):
    out = tmp_path / "run"
    with pytest.raises(AlgoError, match=r"ent_coef: TQC rejects 'sometimes'"):
        _run(out, episodes=1, overrides=["ent_coef=sometimes"])
    assert not out.exists()
    with pytest.raises(ValueError, match="method must be kgrl, residual or safe-residual"):
        _run(out, method="bogus", episodes=1)
    assert not out.exists()
    with pytest.raises(RuntimeError, match="simulated crash"):  # fails after it started
        _run(out, episodes=3, overrides=["env_kwargs.fail_after=50"])
    assert not out.exists()
    out.mkdir()  # a folder the user made stays, without a config
    with pytest.raises(RuntimeError, match="simulated crash"):
        _run(out, episodes=3, overrides=["env_kwargs.fail_after=50"])
    assert out.is_dir() and not (out / "config.yaml").exists()
    # the corrected command is accepted
    assert len(read_episodes(_run(out, episodes=1) / "episodes.csv")) == 1


def test_without_episodes_the_zoo_budget_n_timesteps_is_trained(tmp_path):
    out = train(TOY_TASK, "kgrl", None, 0, tmp_path / "run", hyperparams=TOY_YAML, progress=False,
                overrides=["n_timesteps=100"], checkpoint_every=1)
    rows = read_episodes(out / "episodes.csv")
    from sb3_contrib import TQC
    steps = TQC.load(out / "model.zip").num_timesteps
    assert 100 <= steps < 100 + 8  # as learn(100) does: whole train_freq chunks of 8 steps
    assert sum(r["length"] for r in rows) <= steps < sum(r["length"] for r in rows) + 40


def test_cli_ends_with_a_table_or_json_and_names_an_unknown_task(tmp_path, capsys):
    base = ["train", "--task", TOY_TASK, "--method", "kgrl", "--episodes", "2",
            "--hyperparams", str(TOY_YAML), "--quiet"]
    assert cli.main([*base, "--out", str(tmp_path / "a")]) == 0
    printed = capsys.readouterr().out
    assert "success rate" in printed and "wall collisions (total)" in printed
    assert "{" not in printed
    assert cli.main([*base, "--out", str(tmp_path / "a"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["episodes"] == 2
    assert cli.main(["train", "--task", "foo", "--method", "kgrl", "--out", str(tmp_path / "f")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("kgrl train: error: task: unknown task 'foo'") and len(err.splitlines()) == 1


def test_cli_refuses_an_out_that_is_a_file_and_a_malformed_config(tmp_path, capsys):
    (tmp_path / "file").write_text("x")
    args = ["train", "--task", TOY_TASK, "--method", "kgrl", "--episodes", "1",
            "--hyperparams", str(TOY_YAML), "--quiet"]
    assert cli.main([*args, "--out", str(tmp_path / "file")]) == 2
    assert "out: " in capsys.readouterr().err and (tmp_path / "file").read_text() == "x"
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.yaml").write_text("run: [1, 2\n")
    assert cli.main([*args, "--out", str(run)]) == 2
    err = capsys.readouterr().err
    assert "config.yaml is not valid YAML" in err and len(err.strip().splitlines()) == 1


def test_a_write_failure_while_checkpointing_is_one_line_and_keeps_older_checkpoints(
        tmp_path, capsys, monkeypatch):
    out = _run(tmp_path / "run", episodes=2, seed=0, checkpoint_every=2)
    import kgrl_drake.rl.checkpoint as module

    def full(*args, **kwargs):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(module.pickle, "dump", full)
    code = cli.main(["train", "--task", TOY_TASK, "--method", "kgrl", "--episodes", "4",
                     "--seed", "0", "--out", str(out), "--hyperparams", str(TOY_YAML),
                     "--checkpoint-every", "2", "--quiet"])
    err = capsys.readouterr().err
    assert code == 1 and "No space left on device" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) <= 2  # the resume note + error
    assert [e for e, _ in ckpt.list_checkpoints(out / "checkpoints")] == [2]
    assert ckpt.verify(out / "checkpoints" / "ep_000002") is None
    assert not [p for p in (out / "checkpoints").iterdir() if p.name.startswith(".tmp_")]


def test_a_read_only_out_folder_is_one_line_error_for_a_non_root_user():
    from rl_helpers import as_unprivileged_user, world_readable_dir

    root = world_readable_dir()
    (root / "ro").mkdir(mode=0o555)
    (root / "ro").chmod(0o555)
    for out in (root / "ro", root / "ro" / "run"):
        proc = as_unprivileged_user(kgrl_cmd(
            "train", "--task", TOY_TASK, "--method", "kgrl", "--episodes", "1", "--out", str(out),
            "--hyperparams", str(TOY_YAML), "--quiet"), home=root)
        assert proc.returncode == 2, proc.stderr
        assert proc.stderr.startswith(f"kgrl train: error: out: cannot ") and "Permission denied" in proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1
    assert list((root / "ro").iterdir()) == []


def test_a_run_folder_in_use_is_refused(tmp_path):
    from kgrl_drake.rl.train import _lock_run_dir

    out = _run(tmp_path / "run", episodes=1)
    held = _lock_run_dir(out)
    try:
        with pytest.raises(RuntimeError, match="in use by another `kgrl train` process"):
            _run(out, episodes=2)
    finally:
        held.close()
    _run(out, episodes=2)  # free again
    assert len(read_episodes(out / "episodes.csv")) == 2


def test_checkpoints_without_a_config_are_not_adopted(tmp_path):
    out = _run(tmp_path / "run", episodes=2, checkpoint_every=1)
    (out / "config.yaml").unlink()
    with pytest.raises(RunDirError, match="is not empty and holds no kgrl train run"):
        _run(out, episodes=3)


def test_a_checkpoint_that_verifies_but_cannot_be_loaded_is_skipped(tmp_path):
    class Model:
        num_timesteps = 5

        def save(self, path):
            path.write_bytes(b"zip")

        def save_replay_buffer(self, path):
            path.write_bytes(b"buffer")

    for episode in (1, 2):
        ckpt.save_checkpoint(tmp_path, episode, Model(), {"episodes": episode})
    assert ckpt.verify(tmp_path / "ep_000002") is None

    def load(path):
        if path.name == "ep_000002":
            raise EOFError("Ran out of input")
        return ckpt.load_state(path)
    notes = []
    path, state = ckpt.newest_intact(tmp_path, load, notes.append)
    assert path.name == "ep_000001" and state == {"episodes": 1}
    assert "ep_000002 is damaged: it cannot be loaded (EOFError: Ran out of input)" in notes[0]


def test_a_rerun_killed_before_its_first_checkpoint_starts_clean(tmp_path):
    """No checkpoint to resume: the rerun starts over, and TensorBoard shows episode 0 once."""
    import shutil

    out = _run(tmp_path / "run", episodes=2, seed=6, checkpoint_every=5)
    shutil.rmtree(out / "checkpoints")  # as if killed before the first checkpoint
    (out / "model.zip").unlink()
    first = (out / "episodes.csv").read_text()
    notes = []
    _run(out, episodes=2, seed=6, checkpoint_every=5, log=notes.append)
    assert notes == [f"{out} has no intact checkpoint: starting the run over"]
    assert (out / "episodes.csv").read_text() == first
    steps = [e.step for e in _tb_scalars(out).Scalars("episode/success")]
    assert len(steps) == 2 and steps[0] < steps[1]


def test_a_folder_that_is_not_a_run_is_left_alone(tmp_path):
    foreign = tmp_path / "project"
    (foreign / "tb").mkdir(parents=True)
    (foreign / "tb" / "notes.txt").write_text("precious")
    (foreign / "model.zip").write_text("a user's model")
    with pytest.raises(RunDirError, match=r"is not empty and holds no kgrl train run"):
        _run(foreign, episodes=1)
    assert (foreign / "tb" / "notes.txt").read_text() == "precious"
    assert (foreign / "model.zip").read_text() == "a user's model"
    assert sorted(p.name for p in foreign.iterdir()) == ["model.zip", "tb"]


def test_a_run_whose_checkpoints_are_all_damaged_is_refused_not_restarted(tmp_path):
    out = _run(tmp_path / "run", episodes=2, seed=1, checkpoint_every=1)
    before = {name: (out / name).read_bytes() for name in ("episodes.csv", "model.zip")}
    for path in (out / "checkpoints").glob("ep_*"):
        (path / "model.zip").write_bytes(b"truncated")
    with pytest.raises(RunDirError, match=r"has no intact checkpoint to resume from"):
        _run(out, episodes=3, seed=1, checkpoint_every=1, log=lambda _: None)
    assert {name: (out / name).read_bytes() for name in before} == before
    with pytest.raises(RunDirError, match=r"has no intact checkpoint to resume from"):
        _run(out, episodes=3, seed=1, checkpoint_every=1)  # now all set aside as damaged_*


@pytest.mark.parametrize("episodes", [2, 3])
def test_a_finished_run_whose_checkpoints_were_deleted_is_refused_not_restarted(tmp_path, episodes):
    """Deleting checkpoints/ to free disk after a run must not let a rerun (the same
    command, or one that extends it) train from episode 0 over its results."""
    out = _run(tmp_path / "run", episodes=2, seed=1, checkpoint_every=1)
    shutil.rmtree(out / "checkpoints")
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    tb = sorted(p.name for p in (out / "tb").iterdir())
    with pytest.raises(RunDirError, match=r"has no intact checkpoint to resume from \(the run "
                                          r"finished, and its checkpoints/ are gone\)"):
        _run(out, episodes=episodes, seed=1, checkpoint_every=1, log=lambda _: None)
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before
    assert sorted(p.name for p in (out / "tb").iterdir()) == tb


@pytest.mark.parametrize("name, kind", [("checkpoints", "file"), ("tb", "file"),
                                        ("model.zip", "folder"), ("episodes.csv", "folder")])
def test_a_damaged_run_layout_is_refused_before_training(tmp_path, name, kind):
    out = _run(tmp_path / "run", episodes=1, seed=1)
    target = out / name
    shutil.rmtree(target) if target.is_dir() else target.unlink()
    target.mkdir() if kind == "folder" else target.write_text("x")
    with pytest.raises(RunDirError, match=f"{name} is a {kind}, expected a "
                                          f"{'file' if kind == 'folder' else 'folder'}"):
        _run(out, episodes=2, seed=1)


def test_a_batch_beyond_memory_is_named_and_leaves_no_run(tmp_path):
    """SB3 draws a batch's indices whole at the first gradient step; its MemoryError named
    nothing, and the half-made run folder stayed."""
    with pytest.raises(AlgoError, match=r"batch_size: 99999999999 transitions do not fit in memory"):
        _run(tmp_path / "r", episodes=2, overrides=["batch_size=99999999999", "learning_starts=2"])
    assert not (tmp_path / "r").exists()


def test_a_non_finite_reward_or_info_is_refused_at_its_step_naming_it(tmp_path, monkeypatch):
    """A NaN cell could not be read back (episodes.csv refuses it), so it is refused when
    it is made, naming the info key, and no run is left behind."""
    import toy_env

    real_step = toy_env.ToyPassageEnv.step

    def nan_cost(self, action):
        obs, reward, terminated, truncated, info = real_step(self, action)
        return obs, reward, terminated, truncated, {**info, "r_o": float("nan")}

    monkeypatch.setattr(toy_env.ToyPassageEnv, "step", nan_cost)
    with pytest.raises(ValueError, match=r"^info\['r_o'\]: not finite \(nan\) at step 0 of the episode$"):
        _run(tmp_path / "r", episodes=1)
    assert not (tmp_path / "r").exists()



@pytest.mark.parametrize("keep", [0, -1, 1.5])
def test_keep_checkpoints_is_checked_before_training(tmp_path, keep):
    with pytest.raises(ValueError, match=r"^keep_checkpoints: must be an integer >= 1"):
        _run(tmp_path / "r", episodes=1, keep_checkpoints=keep)
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("folder", [".", "tb", "checkpoints"])
def test_a_resume_that_cannot_write_its_folders_is_refused_before_training(tmp_path, folder):
    """A read-only tb/ or checkpoints/ failed only after an episode was trained (the
    writer thread's traceback, or "Operation not permitted" naming no option)."""
    from rl_helpers import as_unprivileged_user, kgrl_cmd, world_readable_dir

    out = _run(tmp_path / "run", episodes=1, seed=1, checkpoint_every=1)
    root = world_readable_dir()
    run = root / "run"
    shutil.copytree(out, run)
    for path in [run, *run.rglob("*")]:
        path.chmod(0o777 if path.is_dir() else 0o666)
    (run / folder).chmod(0o555)
    before = (run / "episodes.csv").read_bytes()
    proc = as_unprivileged_user(kgrl_cmd("train", "--task", TOY_TASK, "--method", "kgrl",
                                         "--episodes", "2", "--seed", "1", "--checkpoint-every",
                                         "1", "--hyperparams", str(TOY_YAML), "--out", str(run)),
                                home=root)
    target = run if folder == "." else run / folder
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip() == f"kgrl train: error: out: cannot write in {target} (Permission denied)"
    assert (run / "episodes.csv").read_bytes() == before


def test_a_custom_env_without_is_success_in_its_info_is_named(tmp_path):
    """SB3's Monitor reads it at an episode's end; it failed there with a bare KeyError."""
    task = "toy_env:make_toy_env_without_success"
    with pytest.raises(ValueError, match=rf"^task '{task}': the env's info at the end of an "
                                         r"episode has no 'is_success'"):
        train(task, "kgrl", 1, 0, tmp_path / "run", **FAST)
    assert not (tmp_path / "run").exists()
