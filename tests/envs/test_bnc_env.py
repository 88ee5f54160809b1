"""The BNC KGRL env (paper §IV-B, Eq. 21-23): API checks, the zero-action KGRL mean, the
Eq. 21 box under random actions, reward terms, seeding, the jack error, lock and collision.

The env learns here from the demonstrator's planned poses (``kinematic_demonstrations``,
no simulation) so that the file stays within its time budget; the recorded
demonstrations go through the same code (``bnc_demonstrations``) in the benchmark."""
import math

import numpy as np
import pytest

from kgrl_drake.envs.bnc import (INFO_TYPES, KGRL_DEFAULTS, OBS_SCALE, BncKgrlEnv,
                                 box_constraints, kinematic_demonstrations, make_bnc_env)

XY = KGRL_DEFAULTS["xy_limit"]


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


def rollout(env, policy, *, seed=None, max_steps=None):
    obs, info0 = env.reset(seed=seed)
    out = {"obs": [obs], "info": [], "reward": [], "command": [], "desired": [], "action": []}
    for k in range(max_steps or env.max_episode_steps):
        a = np.asarray(policy(k, obs), dtype=np.float32)
        obs, r, term, trunc, info = env.step(a)
        for key, v in (("obs", obs), ("info", info), ("reward", r), ("action", a),
                       ("command", port(env, "command")), ("desired", port(env, "desired_pose"))):
            out[key].append(v)
        if term or trunc:
            break
    out.update(terminated=term, truncated=trunc, reset_info=info0)
    return out


@pytest.fixture(scope="module")
def nominal_zero(demos):
    """One zero-action episode with the jack at its nominal pose."""
    from kgrl_drake.tasks.bnc import JackError

    env = make_bnc_env("kgrl", seed=0, demonstrations=demos, jack_error=JackError())
    return env, rollout(env, lambda k, obs: np.zeros(6))


def test_gymnasium_and_sb3_checkers(env):
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    check_env(env, skip_render_check=True)
    sb3_check_env(env, warn=True)
    assert env.action_space == gym.spaces.Box(-1, 1, (6,), np.float32)
    assert env.observation_space.shape == (13,)


def test_models_constraints_and_calibration(env):
    m = env.models
    ref = m.reference
    assert np.allclose(np.diff(ref.s), KGRL_DEFAULTS["policy_period"])
    G, c = box_constraints(ref.n_points, XY)
    assert np.array_equal(m.stepper.G, G) and np.array_equal(m.stepper.c, c)
    assert G.shape == (ref.n_points, 4, 6) and np.all(c == -0.002)
    # the KGRL mean is the stepper's command at xi = mu_n, inside the box, close to LC-KMP
    for n in range(0, ref.n_points, 7):
        assert np.allclose(m.mean_command[n], m.stepper.step(n, ref.mu[n]).command)
    assert np.all(np.abs(m.mean_command[:, :2]) <= XY + 1e-7)
    assert np.max(np.abs(m.mean_command[:, :3] - m.lckmp_command[:, :3])) < 5e-4
    assert np.max(np.abs(m.mean_command[:, 3:] - m.lckmp_command[:, 3:])) < math.radians(2)
    # calibration: x, y: the smallest shift at |a| = 1 is the requested one (the box caps
    # the rest); z and the angles: the largest
    shift = m.null_space_gain * m.xi_scale
    assert KGRL_DEFAULTS["xi_shift_at"] == ["min", "min", "max", "max", "max", "max"]
    assert np.allclose(shift[:, :2].min(axis=0), KGRL_DEFAULTS["xi_shift"][:2], rtol=1e-9)
    assert np.allclose(shift[:, 2:].max(axis=0), KGRL_DEFAULTS["xi_shift"][2:], rtol=1e-9)
    # uncertainty-aware: the lateral gain during the insertion is well below its peak
    insert = (ref.s > 2.0) & (ref.s < 3.0)
    assert m.null_space_gain[insert, 0].max() < 0.5 * m.null_space_gain[:, 0].max()


def test_zero_action_reproduces_the_kgrl_mean(nominal_zero):
    env, ro = nominal_zero
    m = env.models
    cmds = np.array(ro["command"])
    k = len(cmds)
    expected = m.mean_command[np.minimum(np.arange(k), m.n_steps - 1)]
    assert np.allclose(cmds, expected, atol=1e-12)
    # the interpolated pose sent to the controller ramps from command k-1 to command k
    desired = np.array(ro["desired"])
    prev = np.vstack([m.mean_command[:1], expected[:-1]])
    frac = 1.0 - env.bnc.scenario["plant"]["time_step"] / env.time_step
    assert np.allclose(desired, prev + frac * (expected - prev), atol=1e-9)
    assert all(i["r_a"] == 0.0 for i in ro["info"])


def test_nominal_zero_action_episode_locks(nominal_zero):
    env, ro = nominal_zero
    last = ro["info"][-1]
    assert ro["terminated"] and not ro["truncated"]
    assert last["is_success"] and last["collisions"] == 0 and last["r_T"] == 60.0
    assert ro["reward"][-1] == pytest.approx(60.0 + last["r_f"])
    assert all(i["constraint_violations"] == 0 and i["qp_failures"] == 0 for i in ro["info"])
    assert abs(last["angle_to_lock"]) <= math.radians(8.0)
    # it lost no steps: the lock comes during the turn, before the time limit
    assert len(ro["info"]) < env.max_episode_steps


def test_random_actions_keep_the_xy_box(env):
    rng = np.random.default_rng(7)
    ro = rollout(env, lambda k, obs: rng.uniform(-1, 1, 6), seed=11, max_steps=45)
    cmds, desired = np.array(ro["command"]), np.array(ro["desired"])
    assert np.all(np.abs(cmds[:, :2]) <= XY + 1e-6)
    assert np.all(np.abs(desired[:, :2]) <= XY + 1e-6)
    assert all(i["constraint_violations"] == 0 for i in ro["info"])
    # the actions did move the command away from the mean
    n = np.arange(len(cmds))
    assert np.max(np.abs(cmds - env.models.mean_command[n])[:, 2]) > 2e-4
    # and the mean-ness of a = 0 is not an accident of the box: actions change xy too
    assert np.max(np.abs(cmds - env.models.mean_command[n])[:, :2]) > 1e-5


def test_constraint_violations_count_commands_outside_the_box(demos):
    """The counter itself: with the box shrunk below the GMR mean's start, the commanded
    x leaves a box the monitor is told is smaller (count per step, cumulative)."""
    env = make_bnc_env("kgrl", seed=0, demonstrations=demos)
    mon = env.diagram.GetSubsystemByName("bnc_kgrl_monitor")
    mon._xy = 1e-4  # judge the same commands against a 0.1 mm box
    ro = rollout(env, lambda k, obs: np.zeros(6), seed=0, max_steps=8)
    cmds = np.array(ro["command"])
    outside = np.cumsum(np.any(np.abs(cmds[:, :2]) > 1e-4 + 1e-6, axis=1))
    assert outside[-1] > 0
    assert [i["constraint_violations"] for i in ro["info"]] == outside.tolist()


def test_reward_terms_on_a_hand_checked_step(nominal_zero):
    env, ro = nominal_zero
    # Eq. 22 on every step of the zero-action episode: r = r_a + r_f + r_T
    for i, r in zip(ro["info"], ro["reward"]):
        assert r == pytest.approx(i["r_a"] + i["r_f"] + i["r_T"], abs=1e-12)
        assert i["r_o"] == i["r_f"]
    # one step by hand, in contact, with a known action (same env, nominal jack)
    env2 = env
    env2.reset()
    zero = np.zeros(6, dtype=np.float32)
    for _ in range(60):  # into the insertion: the plug touches the jack
        env2.step(zero)
    a = np.array([0.5, -0.25, 1.0, 0.0, -1.0, 0.2], dtype=np.float32)
    obs, r, term, trunc, info = env2.step(a)
    w, wctx = world(env2)
    f = w.GetOutputPort("wrench").Eval(wctx)
    p = w.GetOutputPort("plug_pose").Eval(wctx)
    assert np.linalg.norm(f) > 0.05
    assert info["r_a"] == pytest.approx(-0.01 * float(a.astype(float) @ a.astype(float)))
    assert info["r_f"] == pytest.approx(-0.01 * float(f @ f))
    assert info["force"] == pytest.approx(float(np.linalg.norm(f[3:])))
    assert info["r_T"] == 0.0 and not term
    assert r == pytest.approx(info["r_a"] + info["r_f"])
    t = env2.context.get_time()
    q = np.concatenate([[t / env2.horizon_time], p, f]) / OBS_SCALE
    assert np.allclose(obs, np.clip(q, -10, 10), atol=1e-6)


def test_seeded_reset_is_reproducible_and_moves_the_jack(env):
    from pydrake.math import RigidTransform, RotationMatrix

    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (3, 6)).astype(np.float32)

    def run(seed):
        obs, info = env.reset(seed=seed)
        seq = [obs] + [env.step(a)[0] for a in actions]
        return info["jack_error"], np.array(seq)

    e1, s1 = run(3)
    e2, s2 = run(3)
    e3, _ = run(4)
    assert e1 == e2 and np.array_equal(s1, s2)
    assert e1 != e3
    # the drawn error is applied in the Context: the jack top sits at nominal ∘ error
    env.reset(seed=3)
    err = env.jack_error
    plant = env.bnc.plant
    pctx = plant.GetMyContextFromRoot(env.context)
    board = plant.GetFrameByName("board_top")
    top = plant.GetFrameByName("jack_top")
    X_board_top = top.CalcPose(pctx, board)
    jk = env.scenario["jack"]
    X_expected = RigidTransform(RotationMatrix.MakeZRotation(math.radians(jk["nominal_yaw_deg"]) + err.dyaw),
                                [jk["nominal_xy"][0] + err.dx, jk["nominal_xy"][1] + err.dy, 0.0]) \
        @ RigidTransform([0.0, 0.0, 0.013])  # jack_base is 13 mm below jack_top
    assert np.allclose(X_board_top.GetAsMatrix4(), X_expected.GetAsMatrix4(), atol=1e-12)
    assert max(abs(err.dx), abs(err.dy)) > 1e-5
    # the lock monitor judges in the moved (true) frame: the plug's lateral offset from it
    from kgrl_drake.tasks.bnc import X_JT

    status = world(env)[0].GetOutputPort("lock_status").Eval(world(env)[1])
    X_WT_true = top.CalcPoseInWorld(pctx) @ X_JT
    X_WP = plant.GetFrameByName("plug_tip").CalcPoseInWorld(pctx)
    p_true = (X_WT_true.inverse() @ X_WP).translation()
    p_nom = (env.bnc.X_WT_nominal.inverse() @ X_WP).translation()
    assert np.allclose(p_nom, env.models.mean_command[0][:3], atol=1e-5)  # started at the mean
    assert status[1] == pytest.approx(math.hypot(p_true[0], p_true[1]), abs=1e-9)
    assert abs(status[1] - math.hypot(p_nom[0], p_nom[1])) > 0.2 * math.hypot(err.dx, err.dy)


def test_collision_terminates_with_minus_50(demos):
    env = make_bnc_env("kgrl", seed=0, demonstrations=demos, nominal=True, collision_force=2.0)
    ro = rollout(env, lambda k, obs: np.zeros(6))
    last = ro["info"][-1]
    assert ro["terminated"] and not last["is_success"]
    assert last["collisions"] == 1 and last["r_T"] == -50.0
    assert ro["reward"][-1] == pytest.approx(-50.0 + last["r_f"])
    assert all(i["r_T"] == 0.0 for i in ro["info"][:-1])
    assert last["force"] > 1.0  # detected from the filtered wrench, not a contact spike
    assert env.bnc.scenario["monitor"]["force_threshold"] == 1e9


def test_errors_name_the_field(demos):
    with pytest.raises(ValueError, match="method"):
        make_bnc_env("residual")
    with pytest.raises(ValueError, match="policy_period"):
        make_bnc_env("kgrl", policy_period=0.0)
    with pytest.raises(ValueError, match="xi_shift"):
        make_bnc_env("kgrl", xi_shift=[1, 2, 3])
    with pytest.raises(ValueError, match="beta"):
        make_bnc_env("kgrl", beta=0.0)
    with pytest.raises(ValueError, match="xi_shift_at"):
        make_bnc_env("kgrl", xi_shift_at=["min"] * 5 + ["mean"])
    with pytest.raises(ValueError, match="horizon"):
        make_bnc_env("kgrl", horizon=0)
    with pytest.raises(TypeError, match="jack_error"):
        make_bnc_env("kgrl", jack_error=(0.001, 0.0))
    with pytest.raises(ValueError, match="driver"):
        make_bnc_env("kgrl", demonstrations=demos, driver="gantry")
    with pytest.raises(ValueError, match="n_samples"):
        kinematic_demonstrations(2, n_samples=1)


def test_train_resolves_the_factory():
    import gymnasium as gym

    from kgrl_drake.envs import make_env
    from kgrl_drake.rl.envs import resolve_factory

    assert gym.registry["kgrl/Bnc-KGRL-v0"].entry_point == "kgrl_drake.envs.bnc:make_bnc_env"
    with pytest.raises(ValueError, match="method"):
        make_env("bnc", "residual")  # refused before any demonstration is recorded

    assert resolve_factory("kgrl_drake.envs.bnc:make_bnc_env") is make_bnc_env
    assert set(INFO_TYPES) >= {"terminated", "is_success", "collisions",
                               "constraint_violations", "r_a", "r_o", "r_T"}
    assert issubclass(BncKgrlEnv, __import__("gymnasium").Env)
