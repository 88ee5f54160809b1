"""Hyperparameter YAML loading, overrides, validation and resume-config comparison."""
from __future__ import annotations

import inspect

import pytest
import yaml

from kgrl_drake.rl import config as cfg
from rl_helpers import TOY_YAML


def test_narrow_passage_yaml_has_the_paper_settings_identical_for_all_methods():
    path = cfg.default_hyperparams_path("narrow-passage")
    assert path.name == "narrow_passage.yml"
    sections = {m: cfg.load_hyperparams(path, m) for m in cfg.METHODS}
    for method, hp in sections.items():
        for key, value in cfg.PAPER_TQC_NARROW_PASSAGE.items():
            if key == "policy_kwargs":
                assert hp[key]["net_arch"] == value["net_arch"], method
            else:
                assert hp[key] == value, (method, key)
        for key in ("learning_starts", "batch_size", "buffer_size"):
            assert isinstance(hp[key], int), (method, key)
    assert sections["kgrl"] == sections["residual"] == sections["safe-residual"]


def test_bnc_yaml_has_the_paper_settings():
    hp = cfg.load_hyperparams(cfg.default_hyperparams_path("bnc"), "kgrl")
    assert (hp["tau"], hp["gamma"], hp["ent_coef"], hp["learning_rate"]) == (0.01, 0.995, "auto_0.1", 1e-3)


def test_settable_keys_are_real_tqc_arguments():
    from sb3_contrib import TQC

    params = set(inspect.signature(TQC.__init__).parameters)
    assert cfg.TQC_KEYS <= params


def test_overrides_parse_nest_and_merge():
    parsed = cfg.parse_overrides(["batch_size=64", "policy_kwargs.net_arch=[8, 8]",
                                  "learning_rate=5e-4", "ent_coef=auto_0.5", "env_kwargs.max_steps=12"])
    assert parsed == {"batch_size": 64, "policy_kwargs": {"net_arch": [8, 8]},
                      "learning_rate": 5e-4, "ent_coef": "auto_0.5", "env_kwargs": {"max_steps": 12}}
    config = cfg.resolve_config("toy", "kgrl", 3, hyperparams=TOY_YAML,
                                overrides=["policy_kwargs.net_arch=[8,8]", "batch_size=16"])
    hp = config["hyperparams"]
    assert hp["policy_kwargs"] == {"net_arch": [8, 8], "n_quantiles": 5}  # merged, not replaced
    assert hp["batch_size"] == 16 and hp["gamma"] == 0.99
    assert config["task"] == "toy" and config["method"] == "kgrl" and config["seed"] == 3


def test_yaml_1e3_string_is_read_as_a_number(tmp_path):
    path = tmp_path / "h.yml"
    path.write_text("kgrl:\n  learning_rate: 1e-3\n  ent_coef: auto\n")
    assert yaml.safe_load(path.read_text())["kgrl"]["learning_rate"] == "1e-3"  # why we coerce
    assert cfg.load_hyperparams(path, "kgrl") == {"learning_rate": 1e-3, "ent_coef": "auto"}


@pytest.mark.parametrize("text, method, match", [
    ("kgrl:\n  learning_rat: 0.001\n", "kgrl", "unknown key 'learning_rat'"),
    ("kgrl:\n  tau: 2.0\n", "kgrl", "tau must be a number in \\(0, 1\\]"),
    ("kgrl:\n  batch_size: 0\n", "kgrl", "batch_size must be a positive integer"),
    ("kgrl:\n  train_freq: [1, episode]\n", "kgrl", "train_freq"),
    ("kgrl:\n  ent_coef: sometimes\n", "kgrl", "ent_coef"),
    ("kgrl:\n  policy_kwargs: {net_arch: [256, -1]}\n", "kgrl", "policy_kwargs.net_arch"),
    ("kgrl:\n  tau: 0.02\n", "residual", "no section for method 'residual'"),
    ("- just\n- a list\n", "kgrl", "must map method names"),
])
def test_bad_hyperparams_name_the_field(tmp_path, text, method, match):
    path = tmp_path / "bad.yml"
    path.write_text(text)
    with pytest.raises(cfg.ConfigError, match=match):
        cfg.load_hyperparams(path, method)


def test_bad_overrides_and_arguments_name_the_field():
    with pytest.raises(cfg.ConfigError, match="override 'batch_size' must look like key=value"):
        cfg.parse_overrides(["batch_size"])
    with pytest.raises(cfg.ConfigError, match="gamma must be"):
        cfg.resolve_config("toy", "kgrl", 0, hyperparams=TOY_YAML, overrides=["gamma=1.5"])
    with pytest.raises(cfg.ConfigError, match="method must be one of"):
        cfg.resolve_config("toy", "ppo", 0, hyperparams=TOY_YAML)
    with pytest.raises(cfg.ConfigError, match="seed must be"):
        cfg.resolve_config("toy", "kgrl", -1, hyperparams=TOY_YAML)
    with pytest.raises(FileNotFoundError, match="no hyperparams for task 'nowhere'"):
        cfg.resolve_config("nowhere", "kgrl", 0)


def test_config_differences_name_fields_and_ignore_resumable_ones():
    a = cfg.resolve_config("toy", "kgrl", 0, hyperparams=TOY_YAML, episodes=5, checkpoint_every=2)
    b = cfg.resolve_config("toy", "kgrl", 0, hyperparams=TOY_YAML, episodes=50, checkpoint_every=7,
                           overrides=["policy_kwargs.net_arch=[16,16]", "tau=0.05"])
    diffs = cfg.config_differences(a, b)
    assert [d[0] for d in diffs] == ["hyperparams.policy_kwargs.net_arch", "hyperparams.tau"]
    assert diffs[1][1:] == (0.02, 0.05)
    assert cfg.config_differences(a, dict(a, episodes=99, versions={"torch": "x"})) == []
    with pytest.raises(cfg.ConfigMismatchError, match="hyperparams.tau: saved 0.02, now 0.05"):
        cfg.check_resume_config(a, b, "somewhere")


def test_mapping_hyperparams_with_tuples_resolve_to_plain_yaml(tmp_path):
    config = cfg.resolve_config("toy", "kgrl", 0, hyperparams={"train_freq": (8, "step"), "tau": "2e-2"})
    assert config["hyperparams"]["train_freq"] == [8, "step"] and config["hyperparams"]["tau"] == 0.02
    cfg.save_config(config, tmp_path / "config.yaml")
    assert cfg.load_config(tmp_path / "config.yaml")["hyperparams"]["train_freq"] == [8, "step"]
