"""The generic typed-scenario loader: override parsing, layering, field paths in errors,
Drake config structs (MultibodyPlantConfig, ModelDirective) inside a schema."""
from dataclasses import dataclass, field

import pytest
from pydrake.multibody.parsing import ModelDirective
from pydrake.multibody.plant import MultibodyPlantConfig

from kgrl_drake.tasks.scenarios import ScenarioError, check_number, load_scenario


@dataclass
class Arm:
    gain: float = 1.0

    def __post_init__(self):
        check_number("gain", self.gain, gt=0)


@dataclass
class World:
    plant_config: MultibodyPlantConfig = field(
        default_factory=lambda: MultibodyPlantConfig(time_step=0.002))
    directives: list[ModelDirective] = field(default_factory=list)
    arms: list[Arm] = field(default_factory=lambda: [Arm()])
    arm: Arm = field(default_factory=Arm)
    label: str = "world"


WORLD_YAML = """\
world:
  plant_config:
    time_step: 0.001
    discrete_contact_approximation: lagged
  directives:
    - add_model:
        name: jack
        file: package://kgrl_drake_models/bnc/jack.sdf
    - add_weld:
        parent: world
        child: jack::base
  arm:
    gain: 3.0
"""


def test_defaults_then_file_then_overrides(tmp_path):
    path = tmp_path / "world.yaml"
    path.write_text(WORLD_YAML)
    world = load_scenario(World, filename=path, child_name="world",
                          overrides=["plant_config.contact_model=point", "label=board"])
    assert world.plant_config.time_step == 0.001  # file over default
    assert world.plant_config.discrete_contact_approximation == "lagged"
    assert world.plant_config.contact_model == "point"  # override over default
    assert world.label == "board" and world.arm.gain == 3.0 and world.arms[0].gain == 1.0
    assert [d.add_model.name for d in world.directives if d.add_model] == ["jack"]
    assert world.directives[1].add_weld.child == "jack::base"
    bare = load_scenario(World)
    assert bare.plant_config.time_step == 0.002 and bare.directives == []


def test_errors_name_the_field_path(tmp_path):
    path = tmp_path / "world.yaml"
    path.write_text(WORLD_YAML.replace("name: jack", "nmae: jack"))
    with pytest.raises(ScenarioError, match=r"^world\.directives\[0\]\.add_model\.nmae: unknown"):
        load_scenario(World, filename=path, child_name="world")
    # __post_init__ range checks run on loaded values, in lists too
    with pytest.raises(ScenarioError, match=r"^arms\[1\]\.gain: must be > 0, got -1\.0$"):
        load_scenario(World, overrides=["arms=[{gain: 2}, {gain: -1}]"])
    with pytest.raises(ScenarioError, match=r"^arm\.gain: must be > 0"):
        load_scenario(World, overrides={"arm": {"gain": 0}})
    with pytest.raises(ScenarioError, match=r"^plant_config\.time_step: Expected a float value"):
        load_scenario(World, overrides={"plant_config": {"time_step": [1]}})


@pytest.mark.parametrize("task, override, match", [
    ("bnc", "episode.duration=1e300", r"^bnc\.episode\.duration: must be <= 600"),
    ("bnc", "kgrl.demonstrations.n=1e10", r"^bnc\.kgrl\.demonstrations\.n: must be <= 1000"),
    ("bnc", "kgrl.beta=1e300", r"^bnc\.kgrl\.beta: must be <= 1000000"),
    ("narrow-passage", "demonstrations.n_samples=1e9", r"^narrow_passage\.demonstrations\.n_samples: must be <= 100000"),
    ("narrow-passage", "kmp.lam=1e7", r"^narrow_passage\.kmp\.lam: must be <= 1000000"),
    ("narrow-passage", "start=[-1, -1]", r"^narrow_passage\.start: \[-1\.0, -1\.0\] lies outside the arena"),
    ("narrow-passage", "goal.position=[1.5, 0.9]", r"^narrow_passage\.goal\.position: .* outside the arena"),
])
def test_values_that_ran_for_ever_allocated_without_end_or_trained_outside_the_world_are_named(
        task, override, match):
    """Each loaded before, and then simulated for ever, failed allocating, flooded the
    console with solver messages, or trained a robot outside the boundary walls."""
    from kgrl_drake.tasks.bnc import load_scenario as bnc
    from kgrl_drake.tasks.narrow_passage import load_scenario as narrow_passage

    load = bnc if task == "bnc" else narrow_passage
    with pytest.raises(ScenarioError, match=match):
        load(overrides=[override])
