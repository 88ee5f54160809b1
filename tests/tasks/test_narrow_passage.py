"""The narrow-passage world: scenario checks, demonstrations, reward terms, safety filter,
diagram ports."""
import numpy as np
import pytest

from kgrl_drake.tasks.narrow_passage.demonstrations import generate_demonstrations
from kgrl_drake.tasks.narrow_passage.reward import (action_cost, obstacle_cost,
                                                    obstacle_distance, terminal_reward)
from kgrl_drake.tasks.narrow_passage.safety import clip_segment, inflated_boxes, project_to_safe
from kgrl_drake.tasks.narrow_passage.scenario import ScenarioError, load_scenario


@pytest.fixture(scope="module")
def scenario():
    return load_scenario()


# ---- scenario -------------------------------------------------------------------------
def test_default_scenario_matches_the_paper(scenario):
    assert scenario.restricted_x_min == 0.6
    assert scenario.episode_steps == 400
    assert scenario.obstacle_margin == 0.04
    assert scenario.methods["safe_residual"]["margin"] == 0.02
    assert scenario.methods["kgrl"]["g"] == [-1.0, 0.0] and scenario.methods["kgrl"]["c"] == -0.6
    x_lo, x_hi, y_lo, y_hi = scenario.passage_gap
    assert x_hi - x_lo == pytest.approx(0.08) and y_hi - y_lo == pytest.approx(0.06)


@pytest.mark.parametrize("override, field", [
    ({"goal__tolerance": -1.0}, "narrow_passage.goal.tolerance"),
    ({"plant__time_step": "fast"}, "narrow_passage.plant.time_step"),
    ({"policy_period": 0.003}, "narrow_passage.policy_period"),
    ({"start": [0.2]}, "narrow_passage.start"),
    ({"start": [0.3, 0.63]}, "narrow_passage.start"),
    ({"episode_steps": 401}, "narrow_passage.episode_steps"),
    ({"methods__residual__scale": 0}, "narrow_passage.methods.residual.scale"),
    ({"restricted_zone": {"x_min": 0.6}}, "narrow_passage.restricted_zone.tolerance"),
    ({"obstacle": {"center": [0.5, 0.3], "radius": 0.03, "colour": "red"}},
     "narrow_passage.obstacle.colour"),
])
def test_bad_fields_are_named(override, field):
    with pytest.raises(ScenarioError, match=field.replace(".", r"\.")):
        load_scenario(**override)


def test_unknown_override_and_missing_file(tmp_path):
    with pytest.raises(ScenarioError, match="no field"):
        load_scenario(plant__gains=1.0)
    with pytest.raises(FileNotFoundError):
        load_scenario(tmp_path / "missing.yaml")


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
    near_via = np.abs(y - scenario.via_point[1]) < 0.02
    # x spread across demonstrations at the same height
    spread_open = np.ptp([x[m][near_via[m]].mean() for m in range(9)])
    spread_passage = np.ptp(x[in_passage])
    assert spread_open > 0.1
    assert spread_passage < 0.01
    r = scenario.plant.robot_radius
    assert x[in_passage].min() - r > x_lo and x[in_passage].max() + r < x_hi
    assert x.max() < scenario.restricted_x_min  # taken before the zone was defined
    # the demonstrations reach the goal and rest there
    np.testing.assert_allclose(d.eta[:, -1], np.tile(scenario.goal, (9, 1)), atol=1e-6)


def test_mean_path_hits_the_obstacle(scenario):
    d = generate_demonstrations(scenario=scenario)
    mean = d.eta.mean(axis=0)
    dist = np.hypot(*(mean - scenario.obstacle_center).T)
    assert dist.min() < scenario.obstacle_radius  # the obstacle sits on the mean path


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
    assert built.plant.num_positions() == 2 and built.plant.num_actuators() == 2


def test_unknown_method(scenario):
    from kgrl_drake.tasks.narrow_passage.builder import build_diagram

    with pytest.raises(ValueError, match="method"):
        build_diagram("dagger", scenario)
