"""Training on the toy env through the real code paths: CSV, seeding, resume, config checks."""
from __future__ import annotations

import json
import signal
import subprocess
import time

import pytest
import yaml

from kgrl_drake import cli
from kgrl_drake.rl import checkpoint as ckpt
from kgrl_drake.rl.config import ConfigMismatchError
from kgrl_drake.rl.episodes import COLUMNS, atomic_write_text, read_episodes
from kgrl_drake.rl.train import train
from rl_helpers import REPO, TOY_TASK, TOY_YAML, kgrl_cmd, subprocess_env

FAST = dict(hyperparams=TOY_YAML, progress=False)


def _run(out, method="kgrl", episodes=6, seed=0, **kw):
    return train(TOY_TASK, method, episodes, seed, out, **{**FAST, **kw})


def test_outputs_columns_and_contents(tmp_path):
    out = _run(tmp_path / "run", method="residual", episodes=6, checkpoint_every=4)
    text = (out / "episodes.csv").read_text().splitlines()
    assert text[0] == ",".join(COLUMNS) == ("episode,success,return,length,wall_collisions,"
                                            "constraint_violations,obstacle_cost,action_cost")
    rows = read_episodes(out / "episodes.csv")
    assert [r["episode"] for r in rows] == list(range(6))
    for r in rows:
        assert r["success"] in (0, 1) and 1 <= r["length"] <= 40
        assert r["obstacle_cost"] <= 0 and r["action_cost"] < 0
        # return = Σ(r_a + r_o + r_T) with r_T = 200 on success only (Eq. 18-20)
        assert r["return"] == pytest.approx(r["obstacle_cost"] + r["action_cost"] + 200 * r["success"])
    config = yaml.safe_load((out / "config.yaml").read_text())
    assert (config["task"], config["method"], config["seed"]) == (TOY_TASK, "residual", 0)
    assert config["hyperparams"]["train_freq"] == 8 and config["hyperparams"]["gradient_steps"] == 8
    assert {"torch", "stable-baselines3", "sb3-contrib", "drake"} <= set(config["versions"])
    assert [e for e, _ in ckpt.list_checkpoints(out / "checkpoints")] == [4, 6]
    assert (out / "model.zip").is_file()
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    events = EventAccumulator(str(next((out / "tb").iterdir())))
    events.Reload()
    assert {"episode/success", "episode/obstacle_cost", "train/critic_loss"} <= set(events.Tags()["scalars"])
    assert [e.value for e in events.Scalars("episode/success")] == [r["success"] for r in rows]
    progress = json.loads((out / "progress.json").read_text())
    assert progress["finished"] and progress["episodes_done"] == 6
    # learning happened: the model took gradient steps after learning_starts
    from sb3_contrib import TQC
    assert TQC.load(out / "model.zip")._n_updates > 0


def test_same_seed_same_csv_other_seed_differs(tmp_path):
    a = _run(tmp_path / "a", method="residual", episodes=5, seed=7)
    b = _run(tmp_path / "b", method="residual", episodes=5, seed=7)
    c = _run(tmp_path / "c", method="residual", episodes=5, seed=8)
    csv = lambda d: (d / "episodes.csv").read_text()  # noqa: E731
    assert csv(a) == csv(b)
    assert csv(a) != csv(c)


def test_extending_a_finished_run_equals_an_uninterrupted_one(tmp_path):
    """Resume from the final checkpoint of a shorter run reproduces the longer run exactly."""
    ref = _run(tmp_path / "ref", episodes=9, seed=3, checkpoint_every=3)
    part = _run(tmp_path / "part", episodes=4, seed=3, checkpoint_every=3)
    assert len(read_episodes(part / "episodes.csv")) == 4
    # The boundary falls mid update-chunk (train_freq 8), so the resumed run must also
    # restore the steps since the last update to stay on SB3's schedule.
    assert ckpt.load_state(part / "checkpoints" / "ep_000004")["steps_in_chunk"] != 0
    _run(part, episodes=9, seed=3, checkpoint_every=3)
    assert (part / "episodes.csv").read_text() == (ref / "episodes.csv").read_text()


def test_resume_after_sigkill_loses_and_repeats_no_episode(tmp_path):
    """SIGKILL a `kgrl train` subprocess after its first checkpoint, rerun, compare."""
    episodes, seed = 24, 5
    out = tmp_path / "killed"
    args = ["train", "--task", TOY_TASK, "--method", "residual", "--episodes", str(episodes),
            "--seed", str(seed), "--out", str(out), "--hyperparams", str(TOY_YAML),
            "--checkpoint-every", "3", "--no-progress"]
    proc = subprocess.Popen(kgrl_cmd(*args), cwd=REPO, env=subprocess_env(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    first = out / "checkpoints" / "ep_000003" / "meta.json"
    deadline = time.monotonic() + 90
    while not first.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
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


def test_resume_with_other_config_is_refused_naming_the_field(tmp_path, capsys):
    out = _run(tmp_path / "run", episodes=2, seed=1)
    before = (out / "episodes.csv").read_text()
    with pytest.raises(ConfigMismatchError, match="hyperparams.learning_rate") as err:
        _run(out, episodes=4, seed=1, overrides=["learning_rate=0.0005"])
    assert "saved 0.001, now 0.0005" in str(err.value)
    with pytest.raises(ConfigMismatchError, match="method: saved 'kgrl', now 'residual'"):
        _run(out, method="residual", episodes=4, seed=1)
    code = cli.main(["train", "--task", TOY_TASK, "--method", "kgrl", "--episodes", "4",
                     "--seed", "2", "--out", str(out), "--hyperparams", str(TOY_YAML), "--no-progress"])
    assert code == 2 and "seed: saved 1, now 2" in capsys.readouterr().err
    assert (out / "episodes.csv").read_text() == before  # nothing saved was touched


def test_stale_rows_after_the_checkpoint_are_dropped(tmp_path):
    """Rows a killed run wrote after its last checkpoint are redone, not kept."""
    out = _run(tmp_path / "run", episodes=4, seed=3, checkpoint_every=2)
    rows = (out / "episodes.csv").read_text().splitlines()
    import shutil
    shutil.rmtree(out / "checkpoints" / "ep_000004")  # as if killed after episode 3's row
    (out / "model.zip").unlink()
    atomic_write_text(out / "episodes.csv", "\n".join(rows[:4] + ["3,0,1.0,1,0,0,0.0,-0.1"]) + "\n")
    _run(out, episodes=4, seed=3, checkpoint_every=2)
    assert (out / "episodes.csv").read_text().splitlines() == rows


def test_atomic_write_keeps_the_old_file_when_the_write_fails(tmp_path, monkeypatch):
    path = tmp_path / "episodes.csv"
    atomic_write_text(path, "old\n")
    import kgrl_drake.rl.episodes as episodes_module

    def boom(src, dst):
        raise OSError("disk full")
    monkeypatch.setattr(episodes_module.os, "replace", boom)
    with pytest.raises(OSError):
        atomic_write_text(path, "new\n")
    assert path.read_text() == "old\n"
    assert list(tmp_path.iterdir()) == [path]  # no temporary left behind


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
