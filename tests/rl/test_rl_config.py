"""Zoo-format hyperparameters, overrides, the run config and its comparison on resume."""
from __future__ import annotations

import argparse

import pytest
import yaml

from kgrl_drake.envs import ENV_IDS, UnknownTaskError
from kgrl_drake.rl import config as cfg
from kgrl_drake.rl.algos import ALGOS, AlgoError, algo_class, build_model, check_kwargs
from rl_helpers import TOY_TASK, TOY_YAML
from toy_env import ToyPassageEnv

NP_IDS = [i for (task, _), i in ENV_IDS.items() if task == "narrow-passage"]


def test_narrow_passage_yaml_is_keyed_by_id_with_the_paper_settings_identical_for_all():
    path = cfg.default_hyperparams_path("narrow-passage")
    assert path.name == "narrow_passage.yml"
    assert set(yaml.safe_load(path.read_text())) == set(NP_IDS)
    sections = {i: cfg.load_hyperparams(path, i) for i in NP_IDS}
    for env_id, hp in sections.items():
        for key, value in cfg.PAPER_TQC_NARROW_PASSAGE.items():
            if key == "policy_kwargs":
                assert hp[key]["net_arch"] == value["net_arch"], env_id
            else:
                assert hp[key] == value, (env_id, key)
        assert hp["n_timesteps"] == 40_000 and isinstance(hp["n_timesteps"], int)
    assert len({yaml.safe_dump(s) for s in sections.values()}) == 1


def test_bnc_yaml_has_only_the_bnc_id_with_the_paper_settings():
    path = cfg.default_hyperparams_path("bnc")
    assert list(yaml.safe_load(path.read_text())) == [ENV_IDS[("bnc", "kgrl")]]
    hp = cfg.load_hyperparams(path, "kgrl/Bnc-KGRL-v0")
    assert (hp["tau"], hp["gamma"], hp["ent_coef"], hp["learning_rate"]) == (0.01, 0.995, "auto_0.1", 1e-3)


@pytest.mark.parametrize("path", sorted(cfg.HYPERPARAMS_DIR.glob("*.yml")), ids=lambda p: p.name)
def test_rl_zoo3_reads_every_section_and_the_rest_are_tqc_arguments(path, tmp_path):
    """rl-baselines3-zoo's own loader (ExperimentManager, what `rl_zoo3.train -conf` runs)."""
    from rl_zoo3.exp_manager import ExperimentManager

    for env_id in yaml.safe_load(path.read_text()):
        manager = ExperimentManager(argparse.Namespace(), "tqc", env_id, str(tmp_path),
                                    eval_freq=-1, config=str(path), verbose=0, device="cpu")
        hyperparams, _ = manager.read_hyperparameters()
        kwargs = manager._preprocess_hyperparams(hyperparams)[0]
        assert manager.n_timesteps == cfg.load_hyperparams(path, env_id)["n_timesteps"]
        check_kwargs(algo_class("tqc"), {k: v for k, v in kwargs.items() if k != "policy"}, env_id)


def test_rl_zoo3_builds_the_tqc_model_of_a_narrow_passage_id(tmp_path):
    from rl_zoo3.exp_manager import ExperimentManager
    from sb3_contrib import TQC

    path = cfg.default_hyperparams_path("narrow-passage")
    manager = ExperimentManager(argparse.Namespace(), "tqc", "kgrl/NarrowPassage-Residual-v0",
                                str(tmp_path), eval_freq=-1, config=str(path), verbose=0,
                                device="cpu")
    model, _ = manager.setup_experiment()
    assert isinstance(model, TQC) and model.tau == 0.02 and model.gradient_steps == 8


def test_algorithms_come_from_the_algos_table():
    assert algo_class("tqc").__name__ == "TQC" and "tqc" in ALGOS
    with pytest.raises(AlgoError, match="algo: unknown algorithm 'ppo'"):
        algo_class("ppo")
    with pytest.raises(AlgoError, match="learning_rat: not a TQC argument"):
        check_kwargs(algo_class("tqc"), {"learning_rat": 1e-3}, "x")
    with pytest.raises(AlgoError, match="seed: not a TQC argument"):
        check_kwargs(algo_class("tqc"), {"seed": 1}, "x")  # the run's seed, not a hyperparameter

    class FasterTQC(algo_class("tqc")):  # a plug-in subclass that passes **kwargs on
        def __init__(self, *args, fused: bool = True, **kwargs):
            super().__init__(*args, **kwargs)

    check_kwargs(FasterTQC, {"fused": False, "tau": 0.02, "ent_coef": "auto"}, "x")
    with pytest.raises(AlgoError, match="tua: not a FasterTQC argument"):
        check_kwargs(FasterTQC, {"tua": 0.02}, "x")


@pytest.mark.parametrize("key, value", [
    ("batch_size", 0), ("batch_size", 2.5), ("buffer_size", 0), ("learning_starts", -1),
    ("gradient_steps", 0), ("gradient_steps", -2), ("train_freq", 0), ("train_freq", (8, "hour")),
    ("n_steps", 0), ("tau", 0.0), ("tau", 1.5), ("gamma", -0.1), ("gamma", True),
    ("ent_coef", -0.1), ("top_quantiles_to_drop_per_net", -1),
    ("learning_rate", float("inf")), ("learning_rate", 0.0), ("target_entropy", float("nan")),
    ("tau", float("nan")), ("use_sde", "abc"), ("optimize_memory_usage", "false"),
    ("learning_rate", 1e30), ("stats_window_size", 0), ("action_noise", "abc"),
    ("replay_buffer_kwargs", "abc"),
])
def test_values_sb3_would_take_and_fail_on_later_are_named(key, value):
    """TQC's constructor takes these (and then fails many steps in, or runs nonsense)."""
    with pytest.raises(AlgoError, match=rf"^x: {key}: must be "):
        check_kwargs(algo_class("tqc"), {key: value}, "x")


def test_values_in_range_pass():
    check_kwargs(algo_class("tqc"), {"batch_size": 1, "learning_starts": 0, "gradient_steps": -1,
                                      "train_freq": (1, "episode"), "tau": 1.0, "gamma": 0.0,
                                      "ent_coef": "auto_0.1", "top_quantiles_to_drop_per_net": 4,
                                      "policy_kwargs": {"n_quantiles": 5}, "learning_rate": 1e-3,
                                      "target_entropy": "auto", "use_sde": False}, "x")


@pytest.mark.parametrize("quantiles, dropped", [(None, 25), (5, 5)])
def test_dropping_every_quantile_is_named_when_built(quantiles, dropped):
    """The built model's own quantile count decides (TQC's default when not given)."""
    kwargs = {"top_quantiles_to_drop_per_net": dropped, "learning_starts": 0}
    if quantiles:
        kwargs["policy_kwargs"] = {"n_quantiles": quantiles, "net_arch": [8]}
    with pytest.raises(AlgoError, match=r"^x: top_quantiles_to_drop_per_net: must be less than n_quantiles"):
        build_model(algo_class("tqc"), "MlpPolicy", ToyPassageEnv(), 0, kwargs, "x")
    kwargs["top_quantiles_to_drop_per_net"] = dropped - 1
    model = build_model(algo_class("tqc"), "MlpPolicy", ToyPassageEnv(), 0, kwargs, "x")
    assert model.top_quantiles_to_drop_per_net == dropped - 1


def test_overrides_merge_into_the_hyperparameters():
    config = cfg.resolve_config(TOY_TASK, "kgrl", 3, hyperparams=TOY_YAML,
                                overrides=["policy_kwargs.net_arch=[8,8]", "batch_size=16"])
    hp = config["hyperparams"]
    assert hp["policy_kwargs"] == {"net_arch": [8, 8], "n_quantiles": 5}  # merged, not replaced
    assert hp["batch_size"] == 16 and hp["gamma"] == 0.99
    assert (config["task"], config["method"], config["seed"], config["env_id"]) == (TOY_TASK, "kgrl", 3, None)


def test_ids_tasks_and_methods_resolve_from_the_registry():
    a = cfg.resolve_config("kgrl/NarrowPassage-SafeResidual-v0", None, 0)
    b = cfg.resolve_config("narrow-passage", "safe-residual", 0)
    assert a == b and a["env_id"] == "kgrl/NarrowPassage-SafeResidual-v0"
    assert a["hyperparams_source"].endswith("narrow_passage.yml")
    assert cfg.resolve_config("bnc", "kgrl", 0)["hyperparams"]["tau"] == 0.01
    with pytest.raises(UnknownTaskError, match="task: unknown task 'foo'"):
        cfg.resolve_config("foo", "kgrl", 0)
    with pytest.raises(UnknownTaskError, match="method: task 'bnc' has methods kgrl, got 'residual'"):
        cfg.resolve_config("bnc", "residual", 0)
    with pytest.raises(UnknownTaskError, match="method: kgrl/Bnc-KGRL-v0 is method 'kgrl'"):
        cfg.resolve_config("kgrl/Bnc-KGRL-v0", "residual", 0)


@pytest.mark.parametrize("text, match", [
    ("default:\n  tau: 0.02\n", "n_timesteps: missing"),
    ("default:\n  n_timesteps: -3\n", "n_timesteps: must be a positive whole number"),
    ("default:\n  n_timesteps: 10\n  n_envs: 4\n", "n_envs: not supported"),
    ("default:\n  n_timesteps: 10\n  env_kwargs: 3\n", "env_kwargs: must be a mapping"),
    ("other/Env-v0:\n  n_timesteps: 10\n", "has no section for 'toy_env:make_toy_env'"),
    ("- just\n- a list\n", "must map env ids to sections"),
    ("default: [1\n", "is not valid YAML"),
])
def test_bad_hyperparams_files_name_the_field(tmp_path, text, match):
    path = tmp_path / "bad.yml"
    path.write_text(text)
    with pytest.raises(cfg.ConfigError, match=match):
        cfg.resolve_config(TOY_TASK, "kgrl", 0, hyperparams=path)


def test_bad_arguments_name_the_field():
    with pytest.raises(cfg.ConfigError, match="seed: must be"):
        cfg.resolve_config(TOY_TASK, "kgrl", -1, hyperparams=TOY_YAML)
    with pytest.raises(cfg.ConfigError, match="hyperparams: the custom task 'toy_env:make_toy_env' has no default"):
        cfg.resolve_config(TOY_TASK, "kgrl", 0)
    with pytest.raises(AlgoError, match="algo: unknown algorithm"):
        cfg.resolve_config(TOY_TASK, "kgrl", 0, hyperparams=TOY_YAML, algo="sac2")


def test_config_differences_name_fields_and_ignore_resumable_ones():
    a = cfg.resolve_config(TOY_TASK, "kgrl", 0, hyperparams=TOY_YAML, episodes=5, checkpoint_every=2)
    b = cfg.resolve_config(TOY_TASK, "kgrl", 0, hyperparams=TOY_YAML, episodes=50, checkpoint_every=7,
                           overrides=["policy_kwargs.net_arch=[16,16]", "tau=0.05"])
    diffs = cfg.config_differences(a, b)
    assert [d[0] for d in diffs] == ["hyperparams.policy_kwargs.net_arch", "hyperparams.tau"]
    assert diffs[1][1:] == (0.02, 0.05)
    assert cfg.config_differences(a, dict(a, episodes=99, versions={"torch": "x"})) == []
    with pytest.raises(cfg.ConfigMismatchError, match="hyperparams.tau: saved 0.02, now 0.05"):
        cfg.check_resume_config(a, b, "somewhere")
    # A field one side lacks is "missing" (not None, a value a field can hold), and a
    # damaged config.yaml, which differs everywhere, lists its first five differences.
    lacking = {k: v for k, v in a.items() if k != "algo"}
    assert cfg.config_differences(a, lacking) == [("algo", a["algo"], cfg.MISSING)]
    err = cfg.ConfigMismatchError(cfg.Path("run"), [(f"f{i}", i, cfg.MISSING) for i in range(12)])
    assert "f0: saved 0, now missing" in str(err) and "f5" not in str(err) and "and 7 more" in str(err)


def test_scenario_fields_added_since_a_run_was_saved_resume_with_a_note():
    base = cfg.resolve_config(TOY_TASK, "kgrl", 0, hyperparams=TOY_YAML, episodes=5)
    scenario = {"goal": {"x": 1.0}, "constraints": {"source": "manual", "margin": 0.005}}
    now = dict(base, scenario=scenario, scenario_sha256="new")
    older = dict(base, scenario={"goal": {"x": 1.0}}, scenario_sha256="old")  # before `constraints`
    notes = []
    cfg.check_resume_config(older, now, "run", log=notes.append)
    assert len(notes) == 1 and "constraints.margin (resumed with 0.005)" in notes[0]
    assert "constraints.source (resumed with 'manual')" in notes[0]
    # A field the saved record has must still match, hash or not ...
    changed = dict(older, scenario={"goal": {"x": 2.0}})
    with pytest.raises(cfg.ConfigMismatchError, match="scenario.goal.x: saved 2.0, now 1.0"):
        cfg.check_resume_config(changed, now, "run")
    # ... a field the schema lost is a difference ...
    removed = dict(now, scenario={**scenario, "old_field": 3})
    with pytest.raises(cfg.ConfigMismatchError, match="old_field"):
        cfg.check_resume_config(removed, now, "run")
    # ... and with the same fields the hash is compared as before.
    with pytest.raises(cfg.ConfigMismatchError, match="scenario_sha256"):
        cfg.check_resume_config(dict(now, scenario_sha256="other"), now, "run")


def test_saved_config_is_a_zoo_file_and_round_trips(tmp_path):
    config = cfg.resolve_config("narrow-passage", "kgrl", 2, episodes=3,
                                overrides=["train_freq=[8, step]", "tau=2e-2"])
    cfg.save_config(config, tmp_path / "config.yaml")
    doc = yaml.safe_load((tmp_path / "config.yaml").read_text())
    assert set(doc) == {"kgrl/NarrowPassage-KGRL-v0", "run"}
    assert doc["kgrl/NarrowPassage-KGRL-v0"]["train_freq"] == [8, "step"]
    assert cfg.load_config(tmp_path / "config.yaml") == config
    # passed back as --hyperparams it gives the run's hyperparameters
    again = cfg.resolve_config("narrow-passage", "kgrl", 2, hyperparams=tmp_path / "config.yaml")
    assert again["hyperparams"] == config["hyperparams"]


@pytest.mark.parametrize("text, match", [
    ("[1, 2]\n", "run: missing"),
    ("run: {task: x, method: kgrl, algo: tqc}\n", "run.seed: missing"),
    ("run: {task: x, method: kgrl, algo: tqc, seed: -1}\n", "run.seed: must be"),
    ("run: {task: x, method: kgrl, algo: tqc, seed: 0}\n", "'x': the run's hyperparameter section is missing"),
    ("run: {task: x\n", "is not valid YAML"),
    ("\x00\x01binary", "is not valid YAML"),
])
def test_malformed_run_config_names_the_field(tmp_path, text, match):
    path = tmp_path / "config.yaml"
    path.write_text(text)
    with pytest.raises(cfg.ConfigError, match=match):
        cfg.load_config(path)


def test_a_file_that_is_not_a_hyperparameter_file_is_not_printed(tmp_path):
    path = tmp_path / "other.yml"
    path.write_text("".join(f"key_{i}_{'x' * 60}: 1\n" for i in range(30)))
    with pytest.raises(cfg.ConfigError) as err:
        cfg.load_hyperparams(path, "kgrl/NarrowPassage-KGRL-v0")
    assert len(str(err.value)) < 400 and "(30 in all)" in str(err.value)


def test_a_buffer_beyond_memory_is_named_when_built_and_a_batch_larger_than_it_is_not_refused():
    """SB3 allocates the replay buffer whole at construction; its MemoryError named
    nothing. A batch larger than the buffer is legal (SB3 samples with replacement)."""
    base = {"learning_starts": 0, "policy_kwargs": {"net_arch": [8]}}
    with pytest.raises(AlgoError, match=r"^x: buffer_size: 99999999999999 transitions do not fit in memory"):
        build_model(algo_class("tqc"), "MlpPolicy", ToyPassageEnv(), 0,
                    dict(base, buffer_size=99_999_999_999_999), "x")
    model = build_model(algo_class("tqc"), "MlpPolicy", ToyPassageEnv(), 0,
                        dict(base, buffer_size=64, batch_size=65), "x")
    assert model.batch_size == 65


@pytest.mark.parametrize("policy_kwargs, match", [
    ({"net_arch": [-1]}, r"policy_kwargs\.net_arch: must list layer sizes >= 1"),
    ({"net_arch": [8, 0]}, r"policy_kwargs\.net_arch: must list layer sizes >= 1"),
    ({"net_arch": {"pi": [8], "qf": [2.5]}}, r"policy_kwargs\.net_arch: must list layer sizes >= 1"),
    ({"log_std_init": float("nan")}, r"policy_kwargs\.log_std_init: must be a finite number"),
    ("abc", r"policy_kwargs: must be a mapping"),
    ({"n_quantiles": 2.5}, r"policy_kwargs\.n_quantiles: must be an integer >= 1, got 2\.5"),
    ({"n_quantiles": 0}, r"policy_kwargs\.n_quantiles: must be an integer >= 1"),
    ({"n_critics": 0}, r"policy_kwargs\.n_critics: must be an integer >= 1"),
    ({"use_expln": "maybe"}, r"policy_kwargs\.use_expln: must be true or false"),
    ({"share_features_extractor": 7}, r"policy_kwargs\.share_features_extractor: must be true or false"),
    ({"activation_fn": "relu"}, r"policy_kwargs\.activation_fn: must be a Python class"),
    ({"optimizer_kwargs": 3}, r"policy_kwargs\.optimizer_kwargs: must be a mapping"),
])
def test_policy_kwargs_torch_would_warn_on_or_fail_late_are_named(policy_kwargs, match):
    with pytest.raises(AlgoError, match=rf"^x: {match}"):
        check_kwargs(algo_class("tqc"), {"policy_kwargs": policy_kwargs}, "x")
    check_kwargs(algo_class("tqc"), {"policy_kwargs": {"net_arch": {"pi": [8], "qf": [8, 8]},
                                                       "log_std_init": -1.0, "n_quantiles": 25,
                                                       "n_critics": 2, "use_expln": False}}, "x")


def test_networks_larger_than_the_machine_are_refused_before_torch_fills_them():
    """net_arch [100000000] had torch allocate and initialise for minutes."""
    import time

    from kgrl_drake.rl.algos import network_bytes

    env = ToyPassageEnv()
    policy_kwargs = {"net_arch": {"pi": [8, 4], "qf": [6]}, "n_quantiles": 5, "n_critics": 3}
    model = build_model(algo_class("tqc"), "MlpPolicy", env, 0, {"policy_kwargs": policy_kwargs}, "x")
    actor, critic = (sum(p.numel() for p in net.parameters()) for net in (model.actor, model.critic))
    assert network_bytes(policy_kwargs, *env.observation_space.shape, *env.action_space.shape) \
        == 4 * (4 * actor + 5 * critic)  # the estimate counts the very networks SB3 builds
    started = time.monotonic()
    with pytest.raises(AlgoError, match=r"^x: policy_kwargs\.net_arch: these networks need about "
                                        r"[0-9.]+ GiB to train, more than half of this machine's"):
        build_model(algo_class("tqc"), "MlpPolicy", env, 0,
                    {"policy_kwargs": {"net_arch": [1_000_000_000]}}, "x")  # about 1.3 TiB
    assert time.monotonic() - started < 5


def test_a_value_torch_refuses_at_construction_is_named():
    with pytest.raises(AlgoError, match=r"^x: device: TQC rejects 'bogus'"):
        build_model(algo_class("tqc"), "MlpPolicy", ToyPassageEnv(), 0,
                    {"device": "bogus", "policy_kwargs": {"net_arch": [8]}}, "x")


def test_a_key_given_twice_in_a_hyperparams_file_is_refused(tmp_path):
    """PyYAML keeps the last of two equal keys without a word."""
    path = tmp_path / "dup.yml"
    path.write_text("kgrl/NarrowPassage-KGRL-v0:\n  n_timesteps: 100\n  policy: MlpPolicy\n"
                    "  n_timesteps: 200\n")
    with pytest.raises(cfg.ConfigError, match=r"not valid YAML \(the key 'n_timesteps' is given "
                                              r"twice \(line 4\)\)"):
        cfg.load_hyperparams(path, "kgrl/NarrowPassage-KGRL-v0")


def test_zoo_merge_keys_merge_and_a_key_of_the_section_overrides_them(tmp_path):
    """rl-zoo's files share defaults with ``<<: *anchor``; a repeated key is still refused."""
    path = tmp_path / "merge.yml"
    path.write_text("defaults: &defaults\n  n_timesteps: 100\n  policy: MlpPolicy\n  gamma: 0.9\n"
                    "kgrl/NarrowPassage-KGRL-v0:\n  <<: *defaults\n  gamma: 0.95\n")
    section = cfg.load_hyperparams(path, "kgrl/NarrowPassage-KGRL-v0")
    assert section["n_timesteps"] == 100 and section["policy"] == "MlpPolicy"
    assert section["gamma"] == 0.95
    path.write_text("defaults: &defaults\n  n_timesteps: 100\nkgrl/NarrowPassage-KGRL-v0:\n"
                    "  <<: *defaults\n  gamma: 0.95\n  gamma: 0.9\n")
    with pytest.raises(cfg.ConfigError, match=r"the key 'gamma' is given twice"):
        cfg.load_hyperparams(path, "kgrl/NarrowPassage-KGRL-v0")
