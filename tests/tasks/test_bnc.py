"""The BNC world: scripted insertion locks, hold does not, scenario errors name the field,
uncertainty is seeded, the builder puts the jack where the error says, `kgrl demos`."""
import math

import numpy as np
import pytest

from kgrl_drake.tasks.bnc import (JackError, ScenarioError, build_bnc_diagram, draw_jack_error,
                                  load_scenario, run_episode, validate_scenario)


@pytest.fixture(scope="module")
def scenario():
    return load_scenario()


def test_scripted_insertion_with_nominal_pose_locks(scenario):
    result = run_episode(scenario, policy="scripted", seed=0, nominal=True, duration=5.6)
    assert result["driver"] == "arm"
    assert result["locked"], f"scripted insertion did not lock: {result['final_lock_status']}"
    assert result["success"] and not result["collision"]
    assert 0.5 < result["max_force"] < scenario["monitor"]["force_threshold"]
    assert result["max_penetration"] <= 0.5e-3


def test_scripted_insertion_on_the_gantry_locks_under_pose_error():
    # The scripted demonstrator knows the true jack pose, so the error must not matter.
    s = load_scenario(driver="gantry")
    err = JackError(dx=0.0009, dy=-0.0006, dyaw=math.radians(1.5), friction_scale=1.3)
    result = run_episode(s, policy="scripted", jack_error=err, duration=5.6)
    assert result["locked"], result["final_lock_status"]


def test_hold_does_not_lock(scenario):
    result = run_episode(scenario, policy="hold", seed=0, nominal=True, duration=1.0)
    assert not result["locked"] and not result["success"]
    assert result["final_lock_status"][0] > 0.02  # still 30 mm above the seat


@pytest.mark.parametrize("path, value, match", [
    ("plant.time_step", -0.001, "plant.time_step"),
    ("plant.discrete_contact_approximation", "tamsi", "plant.discrete_contact_approximation"),
    ("driver", "hexapod", "driver"),
    ("uncertainty.xy_sigma", "big", "uncertainty.xy_sigma"),
    ("uncertainty.friction_scale", [1.3, 0.7], "uncertainty.friction_scale"),
    ("arm.stiffness", [1.0, 2.0], "arm.stiffness"),
    ("lock.angle_tol_deg", 0, "lock.angle_tol_deg"),
    ("jack.parent_frame", "board_top", "jack.parent_frame"),
])
def test_scenario_errors_name_the_field(scenario, path, value, match):
    bad = {**scenario}
    import copy

    bad = copy.deepcopy(scenario)
    node = bad
    keys = path.split(".")
    for k in keys[:-1]:
        node = node[k]
    node[keys[-1]] = value
    with pytest.raises(ScenarioError, match=match.replace(".", r"\.")):
        validate_scenario(bad)


def test_missing_field_is_named(scenario):
    import copy

    bad = copy.deepcopy(scenario)
    del bad["jack"]["mu"]
    with pytest.raises(ScenarioError, match=r"jack\.mu.*missing"):
        validate_scenario(bad)


def test_bad_directive_names_directives(scenario):
    import copy

    bad = copy.deepcopy(scenario)
    bad["directives"][0]["add_model"]["file"] = "package://kgrl_drake_models/bnc/nope.sdf"
    with pytest.raises(ScenarioError, match="directives"):
        build_bnc_diagram(bad)


def test_uncertainty_draws_are_seeded_and_have_the_set_spread(scenario):
    assert draw_jack_error(scenario, 7) == draw_jack_error(scenario, 7)
    assert draw_jack_error(scenario, 7) != draw_jack_error(scenario, 8)
    draws = [draw_jack_error(scenario, s) for s in range(2000)]
    xy = np.array([[d.dx, d.dy] for d in draws])
    yaw = np.array([d.dyaw for d in draws])
    fr = np.array([d.friction_scale for d in draws])
    assert np.std(xy, axis=0) == pytest.approx([0.0007, 0.0007], rel=0.1)
    assert np.std(yaw) == pytest.approx(math.radians(1.0), rel=0.1)
    assert fr.min() >= 0.7 and fr.max() <= 1.3 and fr.std() > 0.1


def test_builder_places_the_jack_with_the_error():
    s = load_scenario(driver="gantry")
    err = JackError(dx=0.0007, dy=-0.0004, dyaw=math.radians(1.0))
    bnc = build_bnc_diagram(s, jack_error=err)
    X = bnc.X_TnomT
    # T's z axis points into the board, so the planar error shows as (dx, -dy) in T_nom.
    np.testing.assert_allclose(np.abs(X.translation()[:2]), [0.0007, 0.0004], atol=1e-9)
    assert abs(X.translation()[2]) < 1e-12
    assert X.rotation().ToAngleAxis().angle() == pytest.approx(math.radians(1.0), rel=1e-9)
    nominal = build_bnc_diagram(s)
    assert nominal.X_TnomT.IsExactlyIdentity() or np.allclose(
        nominal.X_TnomT.GetAsMatrix4(), np.eye(4), atol=1e-12)
