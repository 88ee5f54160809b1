"""The BNC KGRL env (paper §IV-B, Eq. 17, 21-23): API checks, the KGRL mean at a = 0, the
variance-scaled reach, the Eq. 21 box, the physical violation counter, the vanilla KMP
baseline, reward terms, seeding, the jack error and collisions.

The env learns here from the demonstrator's planned poses (``kinematic_demonstrations``,
no simulation) so that the file stays within its time budget; the recorded
demonstrations go through the same code in the benchmark."""
import math

import numpy as np
import pytest

from kgrl_drake.envs.bnc import BncKgrlEnv, make_bnc_env
from kgrl_drake.tasks.bnc.demonstrations import kinematic_demonstrations
from kgrl_drake.tasks.bnc.kgrl import box_constraints, exploration_envelope
from kgrl_drake.tasks.bnc.kgrl_systems import EPISODE_COLUMNS, INFO_TYPES


@pytest.fixture(scope="module")
def demos():
    return kinematic_demonstrations(5, seed=0, n_samples=400)


@pytest.fixture(scope="module")
def env(demos):
    return make_bnc_env("kgrl", seed=0, demonstrations=demos)


def world(env):
    w = env.diagram.GetSubsystemByName("bnc_world")
    return w, w.GetMyContextFromRoot(env.context)


def port(env, name):
    return np.array(env.diagram.GetOutputPort(name).Eval(env.context), dtype=float)


def rollout(env, policy, *, seed=None, max_steps=None, after_reset=None):
    obs, info0 = env.reset(seed=seed)
    if after_reset is not None:
        after_reset(env)
    out = {"obs": [obs], "info": [], "reward": [], "command": [], "action": []}
    for k in range(max_steps or env.max_episode_steps):
        a = np.asarray(policy(k, obs), dtype=np.float32)
        obs, r, term, trunc, info = env.step(a)
        for key, v in (("obs", obs), ("info", info), ("reward", r), ("action", a),
                       ("command", port(env, "command"))):
            out[key].append(v)
        if term or trunc:
            break
    out.update(terminated=term, truncated=trunc, reset_info=info0)
    return out


@pytest.fixture(scope="module")
def nominal_zero(demos):
    """One zero-action episode with the jack at its nominal pose."""
    env = make_bnc_env("kgrl", seed=0, demonstrations=demos, nominal=True)
    return env, rollout(env, lambda k, obs: np.zeros(6))


def test_gymnasium_and_sb3_checkers(env):
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    check_env(env, skip_render_check=True)
    sb3_check_env(env, warn=True)
    assert env.action_space == gym.spaces.Box(-1, 1, (6,), np.float32)
    assert env.observation_space.shape == (13,)
    assert env.episode_columns == EPISODE_COLUMNS


def test_models_box_constraints_and_the_kgrl_mean(env):
    m = env.models
    ref, unit = m.reference, m.unit
    assert np.allclose(np.diff(ref.s), m.settings.policy_period)
    G, c = box_constraints(ref.n_points, 1.0)
    assert np.array_equal(m.stepper.G, G)  # Eq. 21 in the KMP's units (mm): |x|, |y| <= 2
    assert np.allclose(m.stepper.c * unit[0], -m.settings.xy_limit)
    assert np.all(np.abs(m.mean_command[:, :2]) <= m.settings.xy_limit + 1e-7)
    for n in range(0, ref.n_points, 9):
        assert np.allclose(m.mean_command[n], m.command(n, np.zeros(6)))
    # a = 0 follows the demonstrations' GMR mean (the null-space term restores most of the
    # KMP prior's shrinkage) where the box is not active: x, y within 0.5 mm; z within
    # 2.5 mm (during the approach from -30 mm), 1 mm while inserting, 0.1 mm seated; angles 5 deg
    free = np.all(np.abs(ref.mu[:, :2] * unit[:2]) < m.settings.xy_limit - 5e-4, axis=1)
    assert free.sum() > 0.5 * ref.n_points
    dev = np.abs(m.mean_command - ref.mu * unit)
    assert dev[free, :2].max() < 5e-4 and dev[:, 2].max() < 2.5e-3
    assert dev[ref.s > 2.5, 2].max() < 1e-3 and dev[ref.s > 4.0, 2].max() < 1e-4
    assert dev[:, 3:].max() < math.radians(5.0)


def test_reach_follows_the_demonstrations_variance(env):
    """Eq. 17: one fixed xi scale per output, so the command's reach at |a_j| = 1 is large
    where the demonstrations vary (approach, landing) and small where they agree (inside
    the jack), and it grows with the GMR standard deviation."""
    e = exploration_envelope(env.models)
    s, reach, sigma = e["s"], np.maximum(np.abs(e["reach_plus"]), np.abs(e["reach_minus"])), e["sigma"]
    wide = (s > 1.2) & (s < 2.0)       # hover and landing: x, y vary by ~1 mm
    narrow = s > 3.5                   # seated and turning: x, y agree
    for j in (0, 1):
        assert reach[wide, j].mean() > 5 * reach[narrow, j].mean()
        assert sigma[wide, j].mean() > 5 * sigma[narrow, j].mean()
        # rank correlation between reach and sigma along the trajectory
        from scipy.stats import spearmanr

        assert spearmanr(reach[:, j], sigma[:, j]).correlation > 0.6
    assert reach[:, :2].max() <= 2 * env.models.settings.xy_limit + 1e-7


def test_the_reach_scales_with_the_demonstrations_spread(demos):
    """The same xi scale on demonstrations with twice the lateral spread gives a larger
    lateral reach at the landing: exploration follows the data, not a calibration."""
    from kgrl_drake.kmp import Demonstrations
    from kgrl_drake.tasks.bnc.kgrl import fit_bnc_kgrl
    from kgrl_drake.tasks.bnc.scenario import KgrlSettings

    eta = demos.eta.copy()
    mean_xy = eta[:, :, :2].mean(axis=0, keepdims=True)
    wide = eta.copy()
    wide[:, :, :2] = mean_xy + 2.0 * (eta[:, :, :2] - mean_xy)
    # A reach below the Eq. 21 box, so that the box does not cap it: 4 mm lateral scale
    # with lam = beta in plain mm / rad units.
    st = KgrlSettings(solver="active-set", lam=1.0, output_unit=[1e-3, 1e-3, 1e-3, 1.0, 1.0, 1.0],
                      xi_scale=[0.004, 0.004, 0.002, 0.2, 0.05, 0.05])
    narrow_m = fit_bnc_kgrl(st, demos)
    wide_m = fit_bnc_kgrl(st, Demonstrations(demos.s, wide, demos.names, demos.input_name))
    s = narrow_m.reference.s
    landing = (s > 1.4) & (s < 2.2)
    r_n = np.abs(exploration_envelope(narrow_m)["reach_plus"][landing, 0]).mean()
    r_w = np.abs(exploration_envelope(wide_m)["reach_plus"][landing, 0]).mean()
    assert r_w > 1.3 * r_n


def test_zero_action_reproduces_the_kgrl_mean_and_locks(nominal_zero):
    env, ro = nominal_zero
    m = env.models
    cmds = np.array(ro["command"])
    expected = m.mean_command[np.minimum(np.arange(len(cmds)), m.n_steps - 1)]
    assert np.allclose(cmds, expected, atol=1e-9)
    last = ro["info"][-1]
    assert ro["terminated"] and not ro["truncated"]
    assert last["is_success"] and last["collisions"] == 0 and last["r_T"] == 60.0
    assert ro["reward"][-1] == pytest.approx(60.0 + last["r_f"])
    assert all(i["constraint_violations"] == 0 and i["command_violations"] == 0
               and i["qp_failures"] == 0 for i in ro["info"])
    assert all(i["r_a"] == 0.0 for i in ro["info"])


def test_random_actions_keep_the_commanded_xy_box(env):
    rng = np.random.default_rng(7)
    ro = rollout(env, lambda k, obs: rng.uniform(-1, 1, 6), seed=11, max_steps=50)
    cmds = np.array(ro["command"])
    assert np.all(np.abs(cmds[:, :2]) <= env.models.settings.xy_limit + 1e-6)
    assert all(i["command_violations"] == 0 for i in ro["info"])
    n = np.arange(len(cmds))
    assert np.max(np.abs(cmds - env.models.mean_command[n])[:, :2]) > 5e-4  # they explored


def test_physical_violations_count_a_forced_excursion(env):
    """Push the plug 8 mm out of the box right after the reset (the impedance pulls it
    back to ~4.5 mm within the first 50 ms step, beyond the 3 mm tolerance): the monitor counts the
    policy steps it stays beyond xy_limit + tracking_tolerance and reports the largest
    measured excursion; the commands stayed inside the box throughout."""
    st = env.models.settings
    pose = np.array(env.kgrl.start_pose, dtype=float)
    pose[0] = st.xy_limit + 0.006

    def shove(e):
        e.bnc.set_initial_pose(e.context, pose)

    ro = rollout(env, lambda k, obs: np.zeros(6), seed=0, max_steps=10, after_reset=shove)
    xs = np.array([o[1] * st.pose_scale[0] for o in ro["obs"][1:]])
    ys = np.array([o[2] * st.pose_scale[1] for o in ro["obs"][1:]])
    outside = np.maximum(np.abs(xs), np.abs(ys)) > st.xy_limit + st.tracking_tolerance
    last = ro["info"][-1]
    assert last["constraint_violations"] >= 1
    assert last["constraint_violations"] == pytest.approx(outside.sum(), abs=1)
    assert last["max_xy_excursion_mm"] > 1e3 * (st.xy_limit + st.tracking_tolerance)
    assert last["command_violations"] == 0
    # and an undisturbed zero-action start counts none
    clean = rollout(env, lambda k, obs: np.zeros(6), seed=0, max_steps=10)
    assert clean["info"][-1]["constraint_violations"] == 0


def test_warm_up_random_actions_keep_the_plug_inside_the_box():
    """SB3's warm-up episode sends uniform random actions, the worst command exploration
    makes. The shipped env (recorded demonstrations, the arm's 200 N s/m damping) keeps the
    measured plug within the box + tracking tolerance for these 30 uniform draws (error
    1002), which with 120 N s/m took it to 3.01 mm: a physical violation in free space,
    the arm's coupled inertia dragging the plug sideways as it crosses the box.

    The draws are the first 30 steps of the 11th of 16 uniform-random episodes played back
    to back from ``default_rng(1)`` (the 10 episodes before it took 1106 steps in all): the one of the
    16 that left the box at 120 N s/m. It runs on the recorded demonstrations, the
    benchmark's: with the module's kinematic ones the same actions stay at 2.65 mm even at
    120 N s/m, and the test could not tell the two dampings apart. The 0.1 mm margin is
    below the 0.25 mm measured at 200 N s/m (2.75 mm)."""
    first, steps = 1106, 30
    actions = np.random.default_rng(1).uniform(-1.0, 1.0, (first + steps, 6))[first:]
    env = make_bnc_env("kgrl", seed=0, fixed_error_seed=1002)
    limit_mm = 1e3 * (env.models.settings.xy_limit + env.models.settings.tracking_tolerance)
    ro = rollout(env, lambda k, obs: actions[k], max_steps=len(actions))
    last = ro["info"][-1]
    assert not (ro["terminated"] or ro["truncated"])  # still in free space after 30 steps
    assert last["command_violations"] == 0
    assert last["constraint_violations"] == 0
    assert last["max_xy_excursion_mm"] < limit_mm - 0.1


def test_the_baseline_is_the_vanilla_kmp(demos):
    """command_source='vanilla-kmp' plays the paper's vanilla KMP learned from the same
    demonstrations ((K + lam Sigma)^-1, no constraints, no null space), whatever the
    agent does."""
    from kgrl_drake.kmp import lcns_kmp_predict

    env = make_bnc_env("kgrl", seed=0, demonstrations=demos, nominal=True,
                       command_source="vanilla-kmp")
    m = env.models
    ref = m.reference
    kmp = lcns_kmp_predict(ref.s, ref.mu, ref.sigma, ref.s, l=m.settings.l, lam=m.settings.lam)
    # 1e-9 (m, rad): with BLAS on 2 threads the solve's last digits move by up to 1.3e-10
    assert np.allclose(m.kmp_mean, kmp * m.unit, rtol=0, atol=1e-9)
    assert np.max(np.abs(m.kmp_mean - m.mean_command)) > 1e-4  # not the KGRL mean
    rng = np.random.default_rng(1)
    ro = rollout(env, lambda k, obs: rng.uniform(-1, 1, 6), seed=0, max_steps=30)
    cmds = np.array(ro["command"])  # after step k, at t = (k + 1) period: the next point
    n = np.minimum(np.arange(1, len(cmds) + 1), m.n_steps - 1)
    assert np.allclose(cmds, m.kmp_mean[n], atol=1e-12)


def _step_at_the_landing(env):
    """Reset, 50 zero steps into the landing (the plug touches the jack), then one step
    of a fixed action: (action, step's result, the world's wrench, plug pose)."""
    env.reset()
    for _ in range(50):
        env.step(np.zeros(6, dtype=np.float32))
    a = np.array([0.5, -0.25, 1.0, 0.0, -1.0, 0.2], dtype=np.float32)
    out = env.step(a)
    w, wctx = world(env)
    f = w.GetOutputPort("wrench").Eval(wctx)
    assert np.linalg.norm(f) > 0.05
    return a, out, f, w.GetOutputPort("plug_pose").Eval(wctx)


def test_reward_terms_on_a_hand_checked_step(nominal_zero):
    env, ro = nominal_zero
    for i, r in zip(ro["info"], ro["reward"]):
        assert r == pytest.approx(i["r_a"] + i["r_f"] + i["r_T"], abs=1e-12)
    a, (obs, r, term, trunc, info), f, p = _step_at_the_landing(env)
    weights = env.scenario.kgrl
    assert (weights.action_cost, weights.force_cost) == (0.3, 0.01)  # the shipped YAML's
    assert info["r_a"] == pytest.approx(-0.3 * float(a.astype(float) @ a.astype(float)))
    assert info["r_f"] == pytest.approx(-0.01 * float(f @ f))
    assert info["force"] == pytest.approx(float(np.linalg.norm(f[3:])))
    assert info["r_T"] == 0.0 and not term
    assert r == pytest.approx(info["r_a"] + info["r_f"])
    st = env.models.settings
    q = np.concatenate([[env.context.get_time() / env.kgrl.horizon_time], p / st.pose_scale,
                        f / st.wrench_scale])
    assert np.allclose(obs, np.clip(q, -10, 10), atol=1e-6)


def test_reward_weights_and_observation_scales_come_from_the_scenario(demos):
    """kgrl.action_cost, force_cost, pose_scale and wrench_scale reach the reward and the
    observation (nothing else defaults them)."""
    pose_scale, wrench_scale = [0.003, 0.004, 0.02, 1.0, 2.0, 3.0], [0.2, 0.3, 0.4, 3.0, 4.0, 7.0]
    env = make_bnc_env("kgrl", seed=0, demonstrations=demos, nominal=True,
                       kgrl={"action_cost": 0.7, "force_cost": 0.05,
                             "pose_scale": pose_scale, "wrench_scale": wrench_scale})
    a, (obs, _, _, _, info), f, p = _step_at_the_landing(env)
    assert info["r_a"] == pytest.approx(-0.7 * float(a.astype(float) @ a.astype(float)))
    assert info["r_f"] == pytest.approx(-0.05 * float(f @ f))
    q = np.concatenate([p / pose_scale, f / wrench_scale])
    assert np.allclose(obs[1:], np.clip(q, -10, 10), atol=1e-6)


def test_seeded_reset_is_reproducible_and_moves_the_jack(env):
    from pydrake.math import RigidTransform, RotationMatrix

    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (3, 6)).astype(np.float32)

    def run(seed):
        obs, info = env.reset(seed=seed)
        return info["jack_error"], np.array([obs] + [env.step(a)[0] for a in actions])

    e1, s1 = run(3)
    e2, s2 = run(3)
    e3, _ = run(4)
    assert e1 == e2 and np.array_equal(s1, s2)
    assert e1 != e3
    env.reset(seed=3)
    err = env.jack_error
    plant = env.bnc.plant
    pctx = plant.GetMyContextFromRoot(env.context)
    X_board_top = plant.GetFrameByName("jack_top").CalcPose(pctx, plant.GetFrameByName("board_top"))
    jk = env.scenario.jack
    X_expected = RigidTransform(RotationMatrix.MakeZRotation(math.radians(jk.nominal_yaw_deg) + err.dyaw),
                                [jk.nominal_xy[0] + err.dx, jk.nominal_xy[1] + err.dy, 0.0]) \
        @ RigidTransform([0.0, 0.0, 0.013])  # jack_base is 13 mm below jack_top
    assert np.allclose(X_board_top.GetAsMatrix4(), X_expected.GetAsMatrix4(), atol=1e-12)
    assert np.allclose(env.bnc.X_WT_true(err).GetAsMatrix4(),
                       (plant.GetFrameByName("jack_top").CalcPoseInWorld(pctx)
                        @ __import__("kgrl_drake.tasks.bnc", fromlist=["X_JT"]).X_JT).GetAsMatrix4(),
                       atol=1e-12)


def test_a_fixed_error_seed_is_the_same_error_every_episode(demos):
    from kgrl_drake.tasks.bnc import draw_jack_error

    env = make_bnc_env("kgrl", seed=0, demonstrations=demos, fixed_error_seed=17)
    errors = [env.reset(seed=s)[1]["jack_error"] for s in (0, 1, 2)]
    assert errors[0] == errors[1] == errors[2] == draw_jack_error(env.scenario, 17).as_dict()


def test_collision_terminates_with_minus_50(demos):
    env = make_bnc_env("kgrl", seed=0, demonstrations=demos, nominal=True,
                       monitor={"force_threshold": 2.0})
    assert env.scenario.monitor.force_threshold == 2.0  # a nested override of one field
    assert env.scenario.monitor.period == 0.002
    ro = rollout(env, lambda k, obs: np.zeros(6))
    last = ro["info"][-1]
    assert ro["terminated"] and not last["is_success"]
    assert last["collisions"] == 1 and last["r_T"] == -50.0
    assert ro["reward"][-1] == pytest.approx(-50.0 + last["r_f"])
    assert all(i["r_T"] == 0.0 for i in ro["info"][:-1])
    # The low-passed F/T force, the scenario's criterion, went above the 2 N set here (the
    # step's last sample may already be below it: the collision is latched).
    cm = env.bnc.collision_monitor
    c = cm.GetMyContextFromRoot(env.context)
    assert cm.GetOutputPort("max_low_pass_force").Eval(c)[0] > 2.0
    assert cm.GetOutputPort("max_force").Eval(c)[0] > 2.0


def _low_pass_force(env):
    cm = env.bnc.collision_monitor
    c = cm.GetMyContextFromRoot(env.context)
    return (cm.GetOutputPort("low_pass_force").Eval(c)[0],
            cm.GetOutputPort("max_joint_torque_ratio").Eval(c)[0])


def test_a_missed_landing_ends_as_a_collision_before_the_plug_leaves_the_box():
    """With the recorded demonstrations, jack error 1003 (-1.55 mm in x) makes the KGRL mean
    land on the jack's rim. Pressing there, the sustained (low-passed) F/T force crosses the
    scenario's threshold about 1 s before the bayonet turn would drag the plug out of the XY
    box: the episode ends as a collision with no physical violation. With the previous
    criterion (the F/T force unfiltered against 25 N) the same episode ran on and left the
    box (16 policy steps beyond it, 5.6 mm)."""
    env = make_bnc_env("kgrl", seed=0, fixed_error_seed=1003)
    ro = rollout(env, lambda k, obs: np.zeros(6))
    last = ro["info"][-1]
    assert ro["terminated"] and not last["is_success"]
    assert last["collisions"] == 1 and last["r_T"] == -50.0
    assert all(i["constraint_violations"] == 0 for i in ro["info"])
    assert last["max_xy_excursion_mm"] < 3.0
    force, torque_ratio = _low_pass_force(env)
    assert force > env.scenario.monitor.force_threshold and torque_ratio < 1.0  # the force
    assert len(ro["info"]) < 0.7 * env.max_episode_steps  # stopped on the rim, early
    before = make_bnc_env("kgrl", seed=0, fixed_error_seed=1003,
                          monitor={"force_cutoff_hz": None, "force_threshold": 25.0})
    ro = rollout(before, lambda k, obs: np.zeros(6))
    assert ro["info"][-1]["constraint_violations"] > 0
    assert ro["info"][-1]["max_xy_excursion_mm"] > 3.0


def test_the_recorded_kgrl_mean_at_nominal_locks_under_the_force_threshold():
    env = make_bnc_env("kgrl", seed=0, nominal=True)
    ro = rollout(env, lambda k, obs: np.zeros(6))
    last = ro["info"][-1]
    assert ro["terminated"] and last["is_success"] and last["collisions"] == 0
    assert last["constraint_violations"] == 0
    cm = env.bnc.collision_monitor
    peak = cm.GetOutputPort("max_low_pass_force").Eval(cm.GetMyContextFromRoot(env.context))[0]
    assert 0.0 < peak < 0.7 * env.scenario.monitor.force_threshold  # 5.0 N against 10 N


@pytest.mark.parametrize("kwargs, match", [
    (dict(method="residual"), "method"),
    (dict(kgrl={"policy_period": 0.0}), r"^bnc\.kgrl\.policy_period: must be > 0"),
    (dict(kgrl={"xi_scale": [1, 2, 3]}), r"^bnc\.kgrl\.xi_scale: expected 6 numbers"),
    (dict(kgrl={"beta": 0.0}), r"^bnc\.kgrl\.beta: must be > 0"),
    (dict(kgrl={"horizon": 0}), r"^bnc\.kgrl\.horizon: must be >= 1"),
    (dict(kgrl={"tracking_tolerance": 0.0}), r"^bnc\.kgrl\.tracking_tolerance: must be > 0"),
    (dict(kgrl={"tracking_tolerance": -0.001}), r"^bnc\.kgrl\.tracking_tolerance"),
    (dict(kgrl={"solver": "cvx"}), r"^bnc\.kgrl\.solver: expected one of"),
    (dict(kgrl={"bogus": 1}), r"^bnc\.kgrl\.bogus: unknown field"),
    (dict(kgrl__beta=2.0), r"^bnc\.kgrl__beta: unknown field"),  # the old syntax is refused
    (dict(monitor={"force_threshold": -1.0}), r"^bnc\.monitor\.force_threshold: must be > 0"),
    # below one plant step: 24 GB before the first step, or a hang
    (dict(kgrl={"policy_period": 0.001}), r"^bnc\.kgrl\.policy_period: must be >= plant_config\.time_step"),
    (dict(kgrl={"policy_period": 0.0031}), r"^bnc\.kgrl\.policy_period: must be a multiple of"),
    (dict(monitor={"period": 1e-6}), r"^bnc\.monitor\.period: must be >= plant_config\.time_step"),
    (dict(jack_error=(0.001, 0.0)), "jack_error"),
    (dict(fixed_error_seed=3, nominal=True), "nominal"),
    (dict(fixed_error_seed=-1), "fixed_error_seed"),
    (dict(driver="gantry"), r"^driver: the KGRL env needs the arm"),
    # a loaded BncScenario is used as it is (its driver), the overrides on top of it
    (dict(scenario="loaded-gantry"), r"^driver: the KGRL env needs the arm"),
    (dict(scenario="loaded-gantry", lock={"period": 0.0}), r"^bnc\.lock\.period: must be > 0"),
    (dict(command_source="replay"), "command_source"),
])
def test_errors_name_the_field(demos, kwargs, match):
    kwargs = dict(kwargs)
    method = kwargs.pop("method", "kgrl")
    if kwargs.get("scenario") == "loaded-gantry":
        from kgrl_drake.tasks.bnc import load_scenario

        kwargs["scenario"] = load_scenario(overrides={"driver": "gantry"})
    with pytest.raises(ValueError, match=match):
        make_bnc_env(method, demonstrations=demos, **kwargs)


def test_registered_id_and_declared_columns():
    import gymnasium as gym

    from kgrl_drake.rl.envs import resolve_factory

    assert gym.registry["kgrl/Bnc-KGRL-v0"].entry_point == "kgrl_drake.envs.bnc:make_bnc_env"
    assert resolve_factory("kgrl_drake.envs.bnc:make_bnc_env") is make_bnc_env
    assert {"terminated", "is_success", "collisions", "constraint_violations",
            "command_violations", "max_xy_excursion_mm", "r_a", "r_f", "r_T"} <= set(INFO_TYPES)
    assert {k for k, _ in EPISODE_COLUMNS.values()} <= set(INFO_TYPES)
    assert issubclass(BncKgrlEnv, gym.Env)


def test_rgb_array_renders_the_arm(demos):
    env = make_bnc_env("kgrl", seed=0, demonstrations=demos, render_mode="rgb_array")
    env.reset(seed=0)
    env.step(np.zeros(6, dtype=np.float32))
    frame = env.render()
    assert frame.shape == (480, 640, 3) and frame.dtype == np.uint8
    assert frame.std() > 5.0  # an image, not a blank
    assert make_bnc_env("kgrl", seed=0, demonstrations=demos).render() is None
