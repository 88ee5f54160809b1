"""The narrow-passage world: scenario checks, demonstrations, reward terms, safety filter,
diagram ports."""
import numpy as np
import pytest
from pydrake.common.yaml import yaml_dump_typed
from pydrake.multibody.plant import MultibodyPlantConfig

from kgrl_drake.tasks.narrow_passage.demonstrations import generate_demonstrations
from kgrl_drake.tasks.narrow_passage.reward import (action_cost, obstacle_cost,
                                                    obstacle_distance, terminal_reward)
from kgrl_drake.tasks.narrow_passage.safety import clip_segment, inflated_boxes, project_to_safe
from kgrl_drake.tasks.narrow_passage.scenario import (DEFAULT_SCENARIO, NarrowPassageScenario,
                                                      load_scenario)
from kgrl_drake.tasks.scenarios import ScenarioError


@pytest.fixture(scope="module")
def scenario():
    return load_scenario()


# ---- scenario -------------------------------------------------------------------------
def test_default_scenario_matches_the_paper(scenario):
    assert scenario.constraints.speed_limit is None  # the paper's KGRL: position rows only
    assert scenario.restricted_zone.x_min == 0.6
    assert scenario.episode_steps == 400
    assert scenario.reward.obstacle_margin == 0.04
    assert scenario.methods.safe_residual.margin == 0.02
    assert scenario.methods.kgrl.g.tolist() == [-1.0, 0.0] and scenario.methods.kgrl.c == -0.6
    x_lo, x_hi, y_lo, y_hi = scenario.passage_gap
    assert x_hi - x_lo == pytest.approx(0.08) and y_hi - y_lo == pytest.approx(0.06)
    config = scenario.plant_config
    assert isinstance(config, MultibodyPlantConfig)
    assert (config.time_step, config.discrete_contact_approximation, config.contact_model) == (
        0.005, "sap", "point")


def test_yaml_spells_out_the_dataclass_defaults(scenario):
    # The YAML is the documented world; the dataclass defaults are what a partial YAML or
    # an override falls back on. They must not drift apart.
    assert yaml_dump_typed(scenario) == yaml_dump_typed(NarrowPassageScenario())


@pytest.mark.parametrize("override, message", [
    ("goal.tolerance=-1", "narrow_passage.goal.tolerance: must be > 0"),
    ("plant_config.time_step=fast", "narrow_passage.plant_config.time_step: "),
    ("plant_config.contact_model=pointy", "narrow_passage.plant_config.contact_model: expected one of"),
    ("plant_config.contact_mode=point", "narrow_passage.plant_config.contact_mode: unknown field"),
    ("policy_period=0.003", "narrow_passage.policy_period: must be >= plant_config.time_step"),
    ("policy_period=0.0125", "narrow_passage.policy_period: must be a multiple"),
    ("start=[0.2]", "narrow_passage.start: expected 2 numbers"),
    ("start=[0.3, 0.63]", "narrow_passage.start: the robot would start inside wall"),
    ("episode_steps=401", "narrow_passage.episode_steps: 401 exceeds"),
    ("episode_steps=2.5", "narrow_passage.episode_steps: Expected a int value"),
    ("methods.residual.scale=0", "narrow_passage.methods.residual.scale: must be > 0"),
    ("restricted_zone.tolerance=.inf", "narrow_passage.restricted_zone.tolerance: must be finite"),
    ("obstacle.colour=red", "narrow_passage.obstacle.colour: unknown field"),
    ("walls=[{name: a, centre: [0, 1]}]", "narrow_passage.walls[0].centre: unknown field"),
    ("walls=[{name: a, center: [0, x]}]", "narrow_passage.walls[0].center: "),
    ("walls=[]", "narrow_passage.walls: expected a non-empty list"),
    ("walls=3", "narrow_passage.walls: expected a list"),
    ("kmp=3", "narrow_passage.kmp: expected a mapping"),
    ("constraints.source=hand", "narrow_passage.constraints.source: expected one of"),
    ("constraints.kind=hull", "narrow_passage.constraints.kind: expected one of"),
    ("constraints.margin=-1", "narrow_passage.constraints.margin: must be >= 0"),
    ("constraints.outputs=[z]", "narrow_passage.constraints.outputs: unknown outputs ['z']"),
    ("constraints.outputs=[x, x]", "narrow_passage.constraints.outputs: duplicate names"),
    ("constraints.speed_limit=-0.1", "narrow_passage.constraints.speed_limit: must be a "
                                     "fraction in (0, 1]"),
    ("constraints.speed_limit=0", "narrow_passage.constraints.speed_limit: must be a fraction"),
    ("constraints.speed_limit=1.5", "narrow_passage.constraints.speed_limit: must be a fraction"),
    ("constraints.speed_limit=fast", "narrow_passage.constraints.speed_limit: "),
    ("constraints.speed_limit=[0.8, 0.8]", "narrow_passage.constraints.speed_limit: Expected a "
                                          "float value"),
    ("robot.radius=[1, 2]", "narrow_passage.robot.radius: Expected a float value"),
    ("plant_config.time_step=1e9", "narrow_passage.policy_period: must be >= plant_config.time_step"),
    ("episode_steps=1e300", "narrow_passage.episode_steps: must be at most 9007199254740992 in size"),
    ("demonstrations.n=1e300", "narrow_passage.demonstrations.n: must be at most"),
    ("obstacle.center=[0.15, 0.10]", "narrow_passage.obstacle.center: the robot would start inside"),
])
def test_bad_fields_are_named_in_one_line(override, message):
    """Wrong types and unknown keys (the loader's errors) and range checks alike."""
    with pytest.raises(ScenarioError) as err:
        load_scenario(overrides=[override])
    assert str(err.value).startswith(message), str(err.value)
    assert "\n" not in str(err.value)


def test_a_goal_inside_the_restricted_zone_is_refused():
    with pytest.raises(ScenarioError, match=r"^narrow_passage\.goal\.position: inside the "
                                            r"restricted zone x >= 0\.6"):
        load_scenario(overrides=["goal.position=[0.8, 0.9]"])


@pytest.mark.parametrize("c", [0.6, 5.0])
def test_a_kgrl_constraint_that_excludes_the_start_is_refused(c):
    """c = 0.6 is the sign error for the paper's x <= 0.6 (c = -0.6): the robot was driven
    through the boundary wall, with 0 constraint violations counted."""
    with pytest.raises(ScenarioError, match=r"^narrow_passage\.methods\.kgrl\.c: the constraint "
                                            r"g\^T p >= c .* excludes the start \[0\.15, 0\.1\]"):
        load_scenario(overrides=[f"methods.kgrl.c={c}"])


def test_a_bad_field_in_the_file_is_named(tmp_path):
    text = DEFAULT_SCENARIO.read_text().replace("    tolerance: 0.03", "    tolerance: -0.03")
    text = text.replace("  kmp:\n", "  kmp:\n    lamda: 1.0\n")
    (tmp_path / "bad.yaml").write_text(text)
    with pytest.raises(ScenarioError, match=r"^narrow_passage\.kmp\.lamda: unknown field"):
        load_scenario(tmp_path / "bad.yaml")
    (tmp_path / "bad.yaml").write_text(text.replace("    lamda: 1.0\n", ""))
    with pytest.raises(ScenarioError, match=r"^narrow_passage\.goal\.tolerance: must be > 0"):
        load_scenario(tmp_path / "bad.yaml")
    (tmp_path / "other.yaml").write_text("bnc: {}\n")
    with pytest.raises(ScenarioError, match="top-level key 'narrow_passage' missing"):
        load_scenario(tmp_path / "other.yaml")
    with pytest.raises(FileNotFoundError, match="scenario file not found"):
        load_scenario(tmp_path / "missing.yaml")
    with pytest.raises(ScenarioError, match=rf"^scenario: {tmp_path} is a folder, expected a YAML file$"):
        load_scenario(tmp_path)
    with pytest.raises(ScenarioError, match=r"^scenario: expected a YAML path or a "
                                            r"NarrowPassageScenario, got int 5$"):
        load_scenario(5)


def test_overrides_layer_on_the_yaml(scenario):
    # strings and the nested mapping they parse to are the same override
    dotted = load_scenario(overrides=["goal.tolerance=0.05", "methods.residual.scale=0.2",
                                      "kmp.n_components=null"])
    nested = load_scenario(overrides={"goal": {"tolerance": 0.05},
                                      "methods": {"residual": {"scale": 0.2}},
                                      "kmp": {"n_components": None}})
    assert yaml_dump_typed(dotted) == yaml_dump_typed(nested)
    assert dotted.goal.tolerance == 0.05 and dotted.methods.residual.scale == 0.2
    assert dotted.kmp.n_components is None
    # mappings merge: the sibling fields keep the file's values
    np.testing.assert_array_equal(dotted.goal.position, scenario.goal.position)
    assert dotted.methods.safe_residual.scale == 0.1 and dotted.kmp.horizon == 25
    # lists replace
    one = load_scenario(overrides=["walls=[{name: a, center: [0.3, 0.63], size: [0.1, 0.06], "
                                   "passage: true}, {name: b, center: [0.6, 0.63], "
                                   "size: [0.1, 0.06], passage: true}]"])
    assert [w.name for w in one.walls] == ["a", "b"]
    # an already loaded scenario as the base
    again = load_scenario(defaults=dotted, overrides={"init_noise": 0.0})
    assert again.init_noise == 0.0 and again.goal.tolerance == 0.05
    assert dotted.init_noise == scenario.init_noise  # the base is not modified


# ---- demonstrations -------------------------------------------------------------------
def test_demonstrations_shape_and_seed(scenario):
    d = generate_demonstrations(scenario=scenario)
    assert d.eta.shape == (9, 400, 2) and d.names == ("x", "y")
    np.testing.assert_allclose(d.s[0], np.arange(400) * 0.01)
    again = generate_demonstrations(scenario=scenario)
    np.testing.assert_array_equal(d.eta, again.eta)
    other = generate_demonstrations(seed=1, scenario=scenario)
    assert np.abs(other.eta - d.eta).max() > 1e-3


def test_demonstrations_wide_in_the_open_narrow_in_the_passage(scenario):
    d = generate_demonstrations(scenario=scenario)
    x, y = d.eta[..., 0], d.eta[..., 1]
    x_lo, x_hi, y_lo, y_hi = scenario.passage_gap
    in_passage = (y > y_lo - 0.01) & (y < y_hi + 0.01)
    near_via = np.abs(y - scenario.demonstrations.via_point[1]) < 0.02
    # x spread across demonstrations at the same height
    spread_open = np.ptp([x[m][near_via[m]].mean() for m in range(9)])
    spread_passage = np.ptp(x[in_passage])
    assert spread_open > 0.1
    assert spread_passage < 0.01
    r = scenario.robot.radius
    assert x[in_passage].min() - r > x_lo and x[in_passage].max() + r < x_hi
    assert x.max() < scenario.restricted_zone.x_min  # taken before the zone was defined
    # the demonstrations reach the goal and rest there
    np.testing.assert_allclose(d.eta[:, -1], np.tile(scenario.goal.position, (9, 1)), atol=1e-6)


def test_mean_path_hits_the_obstacle(scenario):
    d = generate_demonstrations(scenario=scenario)
    mean = d.eta.mean(axis=0)
    dist = np.hypot(*(mean - scenario.obstacle.center).T)
    assert dist.min() < scenario.obstacle.radius  # the obstacle sits on the mean path


# ---- reward (Eq. 18-20), hand-computed ----------------------------------------------
def test_reward_terms():
    assert action_cost([0.03, -0.04]) == pytest.approx(-10 * 0.0025)
    assert action_cost([0.0, 0.0]) == 0.0
    assert obstacle_cost(0.05) == 0.0
    assert obstacle_cost(0.04) == pytest.approx(0.0)
    assert obstacle_cost(0.01) == pytest.approx(-3.0)
    assert obstacle_cost(0.0) == pytest.approx(-4.0)
    assert obstacle_cost(-0.002) == pytest.approx(-4.0)  # penetration counts as contact
    assert terminal_reward(True) == 200.0 and terminal_reward(False) == 0.0
    assert obstacle_distance([0.6, 0.3], [0.5, 0.3], 0.03, 0.01) == pytest.approx(0.06)
    assert obstacle_distance([0.5, 0.33], [0.5, 0.3], 0.03, 0.01) == 0.0


# ---- safety filter ----------------------------------------------------------------------
def test_safety_projection(scenario):
    boxes = inflated_boxes(scenario.walls, 0.03)
    hard = inflated_boxes(scenario.walls, 0.01)
    # restricted zone: stop 0.02 before x = 0.6
    p = project_to_safe([0.65, 0.3], [0.5, 0.3], boxes, 0.58, hard)
    np.testing.assert_allclose(p, [0.58, 0.3])
    # below the left passage wall: pushed down to 0.02 before its face (y = 0.60 - 0.03)
    p = project_to_safe([0.3, 0.61], [0.3, 0.5], boxes, 0.58, hard)
    np.testing.assert_allclose(p, [0.3, 0.57])
    # inside the gap, too close to the left side: pushed to x = 0.48 + 0.03
    p = project_to_safe([0.495, 0.63], [0.52, 0.63], boxes, 0.58, hard)
    np.testing.assert_allclose(p, [0.51, 0.63])
    # a safe command is left alone
    np.testing.assert_allclose(project_to_safe([0.52, 0.4], [0.5, 0.35], boxes, 0.58, hard),
                               [0.52, 0.4])
    # a command on the far side of the wall is not reached through the wall
    p = project_to_safe([0.3, 0.75], [0.3, 0.5], boxes, 0.58, hard)
    assert p[1] <= 0.57 + 1e-12


def test_clip_segment():
    box = np.array([[0.0, 0.0, 1.0, 1.0]])
    np.testing.assert_allclose(clip_segment([-1.0, 0.5], [2.0, 0.5], box), [0.0, 0.5])
    np.testing.assert_allclose(clip_segment([-1.0, 2.0], [2.0, 2.0], box), [2.0, 2.0])
    np.testing.assert_allclose(clip_segment([0.5, 0.5], [2.0, 0.5], box), [2.0, 0.5])
    # a diagonal move slides along the face it hits (virtual fixture) ...
    np.testing.assert_allclose(clip_segment([-1.0, 0.2], [1.0, 0.6], box), [0.0, 0.6])
    # ... or stops there
    np.testing.assert_allclose(clip_segment([-1.0, 0.2], [1.0, 0.6], box, slide=False),
                               [0.0, 0.4])


# ---- diagram --------------------------------------------------------------------------
@pytest.mark.parametrize("method", ["kgrl", "residual", "safe-residual"])
def test_diagram_ports(method, scenario):
    from kgrl_drake.tasks.narrow_passage.builder import build_diagram

    built = build_diagram(method, scenario)
    d = built.diagram
    assert d.GetInputPort("actions").size() == 2
    assert d.GetOutputPort("observations").size() == 3
    assert d.GetOutputPort("reward").size() == 1
    assert d.HasOutputPort("kmp_status") == (method == "kgrl")
    assert not d.HasOutputPort("command_rate")  # constraints.speed_limit is off by default
    assert built.plant.num_positions() == 2 and built.plant.num_actuators() == 2


def test_unknown_method(scenario):
    from kgrl_drake.tasks.narrow_passage.builder import build_diagram

    with pytest.raises(ValueError, match="method"):
        build_diagram("dagger", scenario)


def test_env_keyword_overrides_go_through_the_scenario_loader(scenario):
    """``make_env(..., **overrides)``: nested mappings of top-level fields, as
    ``env_kwargs.methods.residual.scale=0.05`` parses; unknown or bad fields are named."""
    from kgrl_drake.envs import make_env

    env = make_env("narrow-passage", "residual", methods={"residual": {"scale": 0.05}},
                   init_noise=0.0)
    assert env.unwrapped.scenario.methods.residual.scale == 0.05
    assert env.unwrapped.scenario.methods.safe_residual.scale == 0.1  # siblings kept
    assert env.unwrapped.action_scale == "dp = 0.05 * action per axis"
    again = make_env("narrow-passage", "residual", scenario=env.unwrapped.scenario,
                     episode_steps=50)
    assert again.unwrapped.scenario.episode_steps == 50
    assert again.unwrapped.scenario.init_noise == 0.0
    with pytest.raises(ScenarioError, match=r"^narrow_passage\.methods\.residual\.scael: unknown"):
        make_env("narrow-passage", "residual", methods={"residual": {"scael": 0.05}})


# ---- constraints learned from the demonstrations ---------------------------------------
def test_learned_constraints_keep_every_extreme_command_inside_and_out_of_the_zone(scenario):
    from kgrl_drake.tasks.narrow_passage.builder import fit_models

    manual = fit_models(scenario)
    assert manual.stepper.G.shape == (400, 1, 2) and np.all(manual.stepper.c == -0.6)
    learned_sc = load_scenario(overrides=["constraints.source=learned"])
    models = fit_models(learned_sc)
    ref, G, c = models.reference, models.stepper.G, models.stepper.c
    assert G.shape == (400, 4, 2) and c.shape == (400, 4)
    assert np.all(np.einsum("nfo,no->nf", G, ref.mu) >= c)     # the mean is feasible
    # The learned upper bound on x stays below the real zone: the envelope's widest swing
    # plus the margin.
    assert -c[:, 1].min() < scenario.restricted_zone.x_min
    corners = [np.array(a) for a in ((1, 1), (1, -1), (-1, 1), (-1, -1), (1, 0), (-1, 0))]
    binds = 0
    for n in range(0, 400, 3):
        for a in corners:
            res = models.stepper.step(n, ref.mu[n] + models.xi_scale * a)
            assert res.solved
            assert np.all(G[n] @ res.command[:2] - c[n] >= -1e-7), (n, a)
            assert res.command[0] < scenario.restricted_zone.x_min
            binds += res.n_active > 0
    assert binds > 0  # the learned bounds shape the commands, they are not slack


def test_learned_constraints_that_exclude_the_mean_name_the_point():
    from kgrl_drake.tasks.narrow_passage.builder import fit_models

    sc = load_scenario(overrides=["constraints.source=learned", "constraints.margin=0.0"])
    with pytest.raises(ScenarioError, match=r"^narrow_passage\.constraints\.margin: infeasible "
                                            r"for the reference mean at point n=\d+ "):
        fit_models(sc)
