"""BNC: the XY box learned from the demonstrations, reported next to the paper's Eq. 21
box, and the KGRL stepper with ``kgrl.constraints.source: learned``.

Learns from the demonstrator's planned poses (``kinematic_demonstrations``, no
simulation); the recorded demonstrations go through the same functions."""
import numpy as np
import pytest

from kgrl_drake.kmp.constraints import demonstration_envelope
from kgrl_drake.tasks.bnc.demonstrations import kinematic_demonstrations
from kgrl_drake.tasks.bnc.kgrl import fit_bnc_kgrl, learned_xy_box
from kgrl_drake.tasks.bnc.scenario import KgrlSettings, load_scenario
from kgrl_drake.tasks.scenarios import ConstraintSettings, ScenarioError


@pytest.fixture(scope="module")
def demos():
    return kinematic_demonstrations(5, seed=0, n_samples=400)


@pytest.fixture(scope="module")
def manual(demos):
    return fit_bnc_kgrl(KgrlSettings(), demos)


def test_the_learned_xy_box_is_the_demonstrations_envelope_beside_the_paper_box(demos, manual):
    box = learned_xy_box(manual)
    assert box["paper_mm"] == pytest.approx(2.0) and box["points"] == manual.n_steps
    s = manual.reference.s
    for j, name in enumerate(("x", "y")):
        # Each demonstration at s_n within its own duration (NaN after it ends), in mm.
        aligned = np.array([np.where(s <= demos.s[m, -1] + 1e-9,
                                     np.interp(s, demos.s[m], demos.eta[m, :, j]), np.nan)
                            for m in range(demos.n_demos)]) * 1e3
        assert box[f"{name}_mm"] == pytest.approx([np.nanmin(aligned), np.nanmax(aligned)])
        assert box[f"start_{name}_mm"] == pytest.approx([aligned[:, 0].min(), aligned[:, 0].max()])
        assert box[f"end_{name}_mm"] == pytest.approx([np.nanmin(aligned[:, -1]),
                                                       np.nanmax(aligned[:, -1])])
        lo, hi = box[f"{name}_mm"]
        w_min, w_med, w_max = box[f"width_{name}_mm"]
        assert 0 <= w_min <= w_med <= w_max <= hi - lo + 1e-9
    lo_all, hi_all, _ = demonstration_envelope(demos, s)
    inside = np.all((lo_all[:, :2] >= -2e-3) & (hi_all[:, :2] <= 2e-3), axis=1)
    assert box["inside_paper_box"] == pytest.approx(inside.mean())
    assert box["mean_margin_mm"] >= 0


def test_learned_constraints_bound_every_extreme_command_by_the_envelope(demos, manual):
    need = learned_xy_box(manual)["mean_margin_mm"] * 1e-3
    margin = need + 1e-5
    st = KgrlSettings(constraints=ConstraintSettings(source="learned", margin=margin,
                                                     outputs=["x", "y"]))
    models = fit_bnc_kgrl(st, demos)
    lo, hi, _ = demonstration_envelope(demos, models.reference.s)
    lo, hi = lo[:, :2] - margin, hi[:, :2] + margin
    tol = 1e-7 * models.unit[:2]
    narrower = 0
    for n in range(models.n_steps):
        for a in ((1, 1), (-1, -1), (1, -1), (-1, 1)):
            action = np.r_[a, 0, 0, 0, 0].astype(float)
            cmd = models.command(n, action)[:2]
            assert np.all(cmd >= lo[n] - tol) and np.all(cmd <= hi[n] + tol), (n, a)
            base = manual.command(n, action)[:2]
            narrower += bool(np.any(np.abs(cmd - base) > 1e-6))
    assert narrower > 0       # the learned box, not the paper's, shapes the commands
    if need > 1e-6:           # the reported margin is the one the mean needs
        with pytest.raises(ScenarioError, match=r"^bnc\.kgrl\.constraints\.margin: infeasible "
                                                r"for the reference mean at point n=\d+"):
            fit_bnc_kgrl(KgrlSettings(constraints=ConstraintSettings(
                source="learned", margin=0.5 * need, outputs=["x", "y"])), demos)


def test_the_constraints_section_is_checked_and_defaults_to_the_paper_box():
    sc = load_scenario()
    assert sc.kgrl.constraints.source == "manual"
    with pytest.raises(ScenarioError, match=r"^bnc\.kgrl\.constraints\.outputs: unknown "
                                            r"outputs \['q'\]"):
        load_scenario(overrides=["kgrl.constraints.outputs=[x, q]"])
    with pytest.raises(ScenarioError, match=r"^bnc\.kgrl\.constraints\.source: expected one of"):
        load_scenario(overrides=["kgrl.constraints.source=auto"])


def test_unknown_constraint_output_is_named():
    with pytest.raises(ScenarioError, match=r"^bnc\.kgrl\.constraints\.outputs: unknown outputs \['q'\]"):
        load_scenario(overrides={"kgrl": {"constraints": {"outputs": ["q"]}}})


def test_the_shipped_learned_margin_fits_the_recorded_demonstrations():
    # The shipped scenario with source: learned, on the recorded demonstrations: the fit
    # raises a ScenarioError if the margin no longer covers the GMR mean.
    from kgrl_drake.tasks.bnc.kgrl import fit_from_scenario

    scenario = load_scenario(overrides=["kgrl.constraints.source=learned"])
    models = fit_from_scenario(scenario)
    assert learned_xy_box(models)["mean_margin_mm"] * 1e-3 <= scenario.kgrl.constraints.margin
    a = np.r_[1.0, 1.0, 0, 0, 0, 0]
    assert all(np.all(np.isfinite(models.command(n, a))) for n in range(models.n_steps))
