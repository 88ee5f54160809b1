"""`kgrl train` on the real narrow-passage env (Drake): a couple of short episodes."""
from __future__ import annotations

import pytest
import yaml

from kgrl_drake.rl.config import ConfigMismatchError, load_config
from kgrl_drake.rl.episodes import read_episodes
from kgrl_drake.rl.train import train

SMALL = ["batch_size=16", "policy_kwargs.net_arch=[16,16]", "policy_kwargs.n_quantiles=5",
         "learning_starts=10", "env_kwargs.episode_steps=25"]


def test_resume_on_the_real_env_reproduces_the_uninterrupted_run(tmp_path):
    """Seeded resets of the Drake env survive a checkpoint/resume (pending-seed case)."""
    kw = dict(overrides=SMALL, progress=False, checkpoint_every=1)
    ref = train("narrow-passage", "residual", 2, 0, tmp_path / "ref", **kw)
    part = train("narrow-passage", "residual", 1, 0, tmp_path / "part", **kw)
    train("narrow-passage", "residual", 2, 0, part, **kw)
    assert (part / "episodes.csv").read_text() == (ref / "episodes.csv").read_text()
    rows = read_episodes(ref / "episodes.csv")
    assert [r["length"] for r in rows] == [25, 25]  # env_kwargs reached the scenario
    assert all(r["obstacle_cost"] <= 0 and r["action_cost"] <= 0 for r in rows)
    run = load_config(ref / "config.yaml")
    assert run["env_id"] == "kgrl/NarrowPassage-Residual-v0"
    assert run["scenario"]["episode_steps"] == 25 and len(run["scenario_sha256"]) == 64
    # a run whose saved scenario differs is not resumed
    doc = yaml.safe_load((part / "config.yaml").read_text())
    doc["run"]["scenario"]["episode_steps"] = 30
    (part / "config.yaml").write_text(yaml.safe_dump(doc))
    with pytest.raises(ConfigMismatchError, match="scenario.episode_steps: saved 30, now 25"):
        train("narrow-passage", "residual", 3, 0, part, **kw)


def test_kgrl_random_exploration_is_successful_and_safe(tmp_path, capsys):
    """Two full KGRL episodes of TQC's random warm-up actions: the paper's Fig. 5/6 start,
    trained through `kgrl train --env ID`."""
    from kgrl_drake import cli

    out = tmp_path / "kgrl"
    assert cli.main(["train", "--env", "kgrl/NarrowPassage-KGRL-v0", "--episodes", "2",
                     "--out", str(out), "--quiet", "--set", "learning_starts=100000",
                     "--set", "buffer_size=2000"]) == 0
    printed = capsys.readouterr().out
    assert "kgrl on kgrl/NarrowPassage-KGRL-v0, seed 0" in printed
    assert "constraint violations (total)  0" in printed
    rows = read_episodes(out / "episodes.csv")
    assert [r["success"] for r in rows] == [1, 1]
    assert sum(r["constraint_violations"] + r["wall_collisions"] for r in rows) == 0
    assert all(r["return"] > 0 and r["length"] < 400 for r in rows)
