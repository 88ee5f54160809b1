"""``kgrl bench narrow-passage --constraints``: one scenario override for every run.

Only the argument handling (no Ray, no training): the flag must reach every trial's
``kgrl train --set`` and the config that the env timing and results.json use."""
import runpy

import pytest

from kgrl_drake import resources


@pytest.fixture(scope="module")
def bench():
    return runpy.run_path(str(resources.benchmark_path("narrow-passage")))  # not __main__


def test_constraints_flag_overrides_the_scenario_of_every_run(bench):
    args = bench["parse_args"](["--constraints", "learned", "--methods", "kgrl,residual",
                                "--seeds", "2", "--set", "batch_size=128"])
    assert args.overrides == ["batch_size=128", "env_kwargs.constraints.source=learned"]
    trials = bench["trials"](args, 10)
    assert len(trials) == 4
    for trial in trials:
        pairs = list(zip(trial.args, trial.args[1:]))
        assert ("--set", "env_kwargs.constraints.source=learned") in pairs, trial
    from kgrl_drake.rl.config import resolve_config

    config = resolve_config("narrow-passage", "kgrl", 0, overrides=args.overrides)
    assert config["hyperparams"]["env_kwargs"] == {"constraints": {"source": "learned"}}
    from kgrl_drake.tasks.narrow_passage import load_scenario

    scenario = load_scenario(overrides=config["hyperparams"]["env_kwargs"])
    assert scenario.constraints.learned


def test_without_the_flag_the_scenario_decides(bench):
    args = bench["parse_args"]([])
    assert args.constraints is None and args.overrides == []
    assert all("constraints" not in a for t in bench["trials"](args, 10) for a in t.args)
    with pytest.raises(SystemExit):
        bench["parse_args"](["--constraints", "auto"])
