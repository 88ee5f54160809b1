"""The BNC world: scripted insertion locks, hold does not, the typed scenario (defaults = YAML,
overrides, errors name the field path),
uncertainty is seeded, the builder puts the jack where the error says, `kgrl demos`."""
import math

import numpy as np
import pytest

from pydrake.multibody.parsing import ModelDirective
from pydrake.multibody.plant import MultibodyPlantConfig

from kgrl_drake.tasks.bnc import (BncScenario, JackError, KgrlSettings, ScenarioError,
                                  build_bnc_diagram, draw_jack_error, load_scenario, run_episode,
                                  scenario_yaml)


@pytest.fixture(scope="module")
def scenario():
    return load_scenario()


def test_scripted_insertion_with_nominal_pose_locks(scenario):
    result = run_episode(scenario, policy="scripted", seed=0, nominal=True, duration=5.6)
    assert result["driver"] == "arm"
    assert result["locked"], f"scripted insertion did not lock: {result['final_lock_status']}"
    assert result["success"] and not result["collision"]
    # The threshold judges the low-passed F/T force; the seat drop's raw spike is above it.
    assert result["max_force"] > 0.5
    assert 0.5 < result["max_low_pass_force"] < scenario.monitor.force_threshold
    assert result["max_penetration"] <= 0.5e-3


def test_scripted_insertion_on_the_gantry_locks_under_pose_error():
    # The scripted demonstrator knows the true jack pose, so the error must not matter.
    s = load_scenario(overrides={"driver": "gantry"})
    err = JackError(dx=0.0009, dy=-0.0006, dyaw=math.radians(1.5), friction_scale=1.3)
    result = run_episode(s, policy="scripted", jack_error=err, duration=5.6)
    assert result["locked"], result["final_lock_status"]


def test_a_jack_the_arm_cannot_reach_is_named_not_an_ik_traceback():
    far = load_scenario(overrides=["jack.nominal_xy=[0.5, 0.0]"])
    with pytest.raises(ValueError, match=r"^set_initial_pose: the arm cannot reach the start pose "
                                         r".*check jack\.nominal_xy"):
        run_episode(far, policy="hold", nominal=True, duration=0.01)


def test_hold_does_not_lock(scenario):
    result = run_episode(scenario, policy="hold", seed=0, nominal=True, duration=1.0)
    assert not result["locked"] and not result["success"]
    assert result["final_lock_status"][0] > 0.02  # still 30 mm above the seat


@pytest.mark.parametrize("override, match", [
    ("plant_config.time_step=-0.001", r"^bnc\.plant_config\.time_step: must be > 0"),
    ("plant_config.time_step=0.02", r"^bnc\.plant_config\.time_step: must be <= 0\.01"),
    ("plant_config.discrete_contact_approximation=fancy",
     r"^bnc\.plant_config\.discrete_contact_approximation: expected one of"),
    ("driver=hexapod", r"^bnc\.driver: expected one of \['gantry', 'arm'\]"),
    ("uncertainty.xy_sigma=big", r"^bnc\.uncertainty\.xy_sigma: "),
    ("uncertainty.friction_scale=[1.3, 0.7]", r"^bnc\.uncertainty\.friction_scale: .*low <= high"),
    ("arm.stiffness=[1.0, 2.0]", r"^bnc\.arm\.stiffness: expected 6 numbers"),
    ("gantry.damping=[1, 1, 1, 1, 1, -1]", r"^bnc\.gantry\.damping: every entry must be >= 0"),
    ("lock.angle_tol_deg=0", r"^bnc\.lock\.angle_tol_deg: must be > 0"),
    ("monitor.force_cutoff_hz=0", r"^bnc\.monitor\.force_cutoff_hz: must be > 0"),
    ("monitor.force_cutoff_hz=-2", r"^bnc\.monitor\.force_cutoff_hz: must be > 0"),
    ("monitor.force_cutoff_hz=fast", r"^bnc\.monitor\.force_cutoff_hz: "),
    ("jack.parent_frame=board_top", r"^bnc\.jack\.parent_frame: expected 'model::frame'"),
    ("jack.nmae=1", r"^bnc\.jack\.nmae: unknown field"),
    ("directives=[]", r"^bnc\.directives: expected a non-empty list"),
    ("arm.directives=[{add_model: {nmae: x}}]", r"^bnc\.arm\.directives\[0\]\.add_model\.nmae: unknown"),
    ("kgrl.demonstrations.n=0", r"^bnc\.kgrl\.demonstrations\.n: must be >= 1"),
    ("kgrl.solver=cvx", r"^bnc\.kgrl\.solver: expected one of"),
    # the speed limit is the narrow passage's (its stepper's derivative rows), not BNC's
    ("kgrl.constraints.speed_limit=0.8", r"^bnc\.kgrl\.constraints\.speed_limit: unknown field"),
    ("directives=[{add_weld: {parent: world, child: jack::base, X_PC: {translation: [.nan, 0, 0]}}}]",
     r"^bnc\.directives\[0\]\.add_weld\.X_PC\.translation: must be finite"),
    ("arm.directives=[{add_weld: {parent: world, child: x::y, X_PC: {translation: [0, .inf, 0]}}}]",
     r"^bnc\.arm\.directives\[0\]\.add_weld\.X_PC\.translation: must be finite"),
    ("lock.period=1e300", r"^bnc\.lock\.period: must be <= episode\.duration \(7\.0\)"),
    ("monitor.period=100", r"^bnc\.monitor\.period: must be <= episode\.duration"),
])
def test_scenario_errors_name_the_field_path(override, match):
    with pytest.raises(ScenarioError, match=match):
        load_scenario(overrides=[override])


def test_force_cutoff_null_compares_the_force_unfiltered():
    scenario = load_scenario(overrides=["monitor.force_cutoff_hz=null"])
    assert scenario.monitor.force_cutoff_hz is None
    bnc = build_bnc_diagram(scenario)
    assert not bnc.collision_monitor.HasOutputPort("low_pass_force")
    assert build_bnc_diagram(load_scenario()).collision_monitor.HasOutputPort("low_pass_force")


def test_default_scenario_matches_the_yaml():
    # The dataclass defaults are the YAML's values (the YAML carries the reasons).
    assert scenario_yaml(BncScenario()) == scenario_yaml(load_scenario())


def test_scenario_is_typed_with_drake_structs(scenario):
    assert isinstance(scenario.plant_config, MultibodyPlantConfig)
    assert (scenario.plant_config.time_step, scenario.plant_config.contact_model,
            scenario.plant_config.discrete_contact_approximation) == (0.002, "point", "lagged")
    assert all(isinstance(d, ModelDirective) for d in scenario.directives + scenario.arm.directives)
    assert [d.add_model.name for d in scenario.directives if d.add_model] == [
        "task_board", "bnc_jack", "bnc_plug"]
    assert isinstance(scenario.kgrl, KgrlSettings) and scenario.kgrl.lam == 0.05


def test_overrides_nested_and_dotted_agree():
    nested = load_scenario(overrides={"kgrl": {"beta": 2.0}, "monitor": {"force_threshold": 2.0}})
    dotted = load_scenario(overrides=["kgrl.beta=2.0", "monitor.force_threshold=2.0"])
    assert scenario_yaml(nested) == scenario_yaml(dotted)
    assert (nested.kgrl.beta, nested.monitor.force_threshold) == (2.0, 2.0)
    assert nested.kgrl.lam == 0.05  # the rest of the section is the YAML's
    base = load_scenario()
    again = load_scenario(defaults=base, overrides={"driver": "gantry"})
    assert again.driver == "gantry" and base.driver == "arm"


def test_world_fingerprint_follows_every_model_file_meshes_included(scenario, tmp_path, monkeypatch):
    """The sleeve's convex pieces are OBJ files the SDF only names: regenerated with another
    slot they left the SDF as it was, and the demonstrations cache served the old world."""
    import shutil

    from kgrl_drake import resources
    from kgrl_drake.tasks.bnc.demonstrations import world_fingerprint

    models = tmp_path / "models"
    shutil.copytree(resources.models_package_xml().parent, models)
    monkeypatch.setattr(resources, "models_package_xml", lambda: models / "package.xml")
    before = world_fingerprint(scenario)
    mesh = sorted((models / "bnc" / "meshes").glob("sleeve_*.obj"))[0]
    mesh.write_text(mesh.read_text() + "\n# another slot\n")
    assert world_fingerprint(scenario) != before


def test_world_fingerprint_follows_the_scenario(scenario):
    from kgrl_drake.tasks.bnc.demonstrations import world_fingerprint

    assert world_fingerprint(scenario) == world_fingerprint(load_scenario())
    assert world_fingerprint(scenario) != world_fingerprint(
        load_scenario(overrides=["jack.mu=0.31"]))


def test_a_posture_beyond_the_joint_limits_is_named_when_built():
    bad = load_scenario(overrides=["arm.q_nominal=[0, 0.5, 0, -1.6, 0, 1.04, 4.0]"])
    with pytest.raises(ScenarioError, match=r"^arm\.q_nominal\[6\]: 4 rad is outside the "
                                            r"joint's limits \[-3\.05, 3\.05\]"):
        build_bnc_diagram(bad)


def test_bad_directive_names_directives():
    bad = load_scenario(overrides={"directives": [
        {"add_model": {"name": "task_board", "file": "package://kgrl_drake_models/bnc/nope.sdf"}}]})
    with pytest.raises(ScenarioError, match=r"^directives"):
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
    s = load_scenario(overrides={"driver": "gantry"})
    err = JackError(dx=0.0007, dy=-0.0004, dyaw=math.radians(1.0))
    bnc = build_bnc_diagram(s)
    X = bnc.X_TnomT(err)
    # T's z axis points into the board, so the planar error shows as (dx, -dy) in T_nom.
    np.testing.assert_allclose(np.abs(X.translation()[:2]), [0.0007, 0.0004], atol=1e-9)
    assert abs(X.translation()[2]) < 1e-12
    assert X.rotation().ToAngleAxis().angle() == pytest.approx(math.radians(1.0), rel=1e-9)
    np.testing.assert_allclose(bnc.X_TnomT(JackError()).GetAsMatrix4(), np.eye(4), atol=1e-12)
