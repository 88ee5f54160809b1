"""The narrow-passage gym env: API checks, termination rules, counting, seeding, and the
paper's safety claim for KGRL under random actions."""
import gymnasium as gym
import numpy as np
import pytest

from kgrl_drake.envs import ENV_IDS, UnknownTaskError, env_id, make_env, methods

METHODS = list(methods("narrow-passage"))
INFO_KEYS = {"is_success", "collisions", "constraint_violations", "r_a", "r_o", "r_T"}


@pytest.fixture(scope="module")
def envs():
    return {m: make_env("narrow-passage", m, seed=0) for m in METHODS}


def robot_position(env):
    u = env.unwrapped
    return u.diagram.GetOutputPort("robot_state").Eval(u.context)[:2].copy()


def rollout(env, policy, seed=0):
    obs, info = env.reset(seed=seed)
    obs_list, infos, rewards = [obs], [], []
    while True:
        obs, r, term, trunc, info = env.step(policy(obs))
        info["position"] = robot_position(env)  # float64, for exact counting checks
        obs_list.append(obs)
        infos.append(info)
        rewards.append(r)
        if term or trunc:
            return np.array(obs_list), infos, np.array(rewards), term, trunc


def const(a):
    a = np.asarray(a, dtype=np.float32)
    return lambda obs: a


@pytest.mark.parametrize("method", METHODS)
def test_gymnasium_and_sb3_checkers(method, envs):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = envs[method]
    check_env(env, skip_render_check=True)
    sb3_check_env(env, warn=True)
    assert env.action_space == gym.spaces.Box(-1, 1, (2,), np.float32)


def test_registered_ids():
    for (task, method), env_id in ENV_IDS.items():
        assert env_id in gym.registry
    env = gym.make("kgrl/NarrowPassage-Residual-v0")
    assert env.unwrapped.method == "residual"
    obs, _ = env.reset(seed=3)
    assert env.observation_space.contains(obs)


def test_make_env_errors():
    with pytest.raises(UnknownTaskError, match="task: unknown task 'maze'"):
        make_env("maze", "kgrl")
    with pytest.raises(UnknownTaskError, match="method: task 'narrow-passage' has methods"):
        make_env("narrow-passage", "ppo")
    with pytest.raises(UnknownTaskError, match="method: task 'bnc' has methods kgrl, got 'residual'"):
        make_env("bnc", "residual")
    with pytest.raises(UnknownTaskError, match=r"^task: must be a string, got None$"):
        make_env(None, "kgrl")
    for seed in (-1, "a", 1.5, 2**32, True):
        with pytest.raises(ValueError, match=r"^seed: must be None or an integer in \[0, 4294967295\]"):
            make_env("narrow-passage", "kgrl", seed=seed)
    env = make_env("narrow-passage", "kgrl", seed=0)
    with pytest.raises(ValueError, match=r"^seed: must be None or an integer"):
        env.reset(seed=-1)


def test_tasks_and_methods_come_from_the_registry():
    assert METHODS == ["kgrl", "residual", "safe-residual"]
    assert methods("bnc") == ("kgrl",)
    assert env_id("Narrow_Passage", "Safe_Residual") == "kgrl/NarrowPassage-SafeResidual-v0"
    spec = gym.spec(env_id("narrow-passage", "residual"))
    assert spec.kwargs == {"method": "residual"}
    assert spec.entry_point == "kgrl_drake.envs.narrow_passage:NarrowPassageEnv"


def test_episode_columns_are_declared_on_the_env(envs):
    assert envs["kgrl"].unwrapped.episode_columns == {
        "wall_collisions": ("collisions", "last"),
        "constraint_violations": ("constraint_violations", "last"),
        "obstacle_cost": ("r_o", "sum"), "action_cost": ("r_a", "sum")}


def test_a_wrong_action_is_reported_as_action(envs):
    env = envs["kgrl"]
    env.reset(seed=0)
    for bad in (np.zeros(3), np.zeros((2, 2)), "left", [np.nan, 0.0]):
        with pytest.raises(ValueError, match="^action: "):
            env.step(bad)
    env.step(np.zeros((1, 2), np.float32))  # the right size in another shape is fine


def test_a_simulator_failure_requires_reset(envs):
    from kgrl_drake.envs.drake_env import SimulationError

    env = envs["residual"]
    env.reset(seed=0)
    real = env.unwrapped._simulator

    class Failing:
        def AdvanceTo(self, t):
            raise RuntimeError("MultibodyPlant: discrete update failed")

        def __getattr__(self, name):
            return getattr(real, name)

    env.unwrapped._simulator = Failing()
    try:
        with pytest.raises(SimulationError, match="simulation failed at step 0.*call reset"):
            env.step(np.zeros(2, np.float32))
    finally:
        env.unwrapped._simulator = real
    with pytest.raises(RuntimeError, match=r"call reset\(\) first"):
        env.step(np.zeros(2, np.float32))  # the half-advanced state is not continued
    env.reset(seed=0)
    assert env.step(np.zeros(2, np.float32))[0].shape == (3,)


def test_info_keys_and_reward_is_the_sum_of_terms(envs):
    _, infos, rewards, _, _ = rollout(envs["residual"], const([0.0, 0.0]))
    for info, r in zip(infos, rewards):
        assert INFO_KEYS <= set(info)
        assert r == pytest.approx(info["r_a"] + info["r_o"] + info["r_T"])
    # the nominal path runs into the obstacle: the obstacle cost must show
    assert min(i["r_o"] for i in infos) < -1.0
    # hand check of Eq. 19 from the reported distance
    for i in infos:
        d = i["obstacle_distance"]
        assert i["r_o"] == pytest.approx(-100 * (0.04 - d) if d <= 0.04 else 0.0)


def test_goal_terminates_with_success(envs):
    _, infos, rewards, term, trunc = rollout(envs["residual"], const([0.0, 0.0]))
    assert term and not trunc
    assert infos[-1]["is_success"] and infos[-1]["r_T"] == 200.0
    assert not any(i["is_success"] for i in infos[:-1])
    assert all(i["r_T"] == 0.0 for i in infos[:-1])
    assert len(infos) < 400


def test_blocked_in_the_passage_terminates_as_failure(envs):
    # a constant offset of -0.1 in x puts the command into the left passage wall
    _, infos, _, term, trunc = rollout(envs["residual"], const([-1.0, 0.0]))
    assert term and not trunc and not infos[-1]["is_success"]
    assert infos[-1]["blocked_steps"] == 20
    run = 0
    for i in infos:  # blocked_steps counts consecutive blocked steps
        assert i["blocked_steps"] in (0, run + 1)
        run = i["blocked_steps"]


def test_time_limit_is_truncated_not_terminated(envs):
    # the safety filter holds the robot safely below the passage wall: never blocked
    # (no contact), never at the goal, so the episode runs into the 400-step limit
    env = envs["safe-residual"]
    _, infos, _, term, trunc = rollout(env, const([-1.0, 0.0]))
    assert trunc and not term
    assert len(infos) == 400 and not infos[-1]["is_success"]
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2, np.float32))


def test_constraint_violations_are_counted(envs):
    obs, infos, _, _, _ = rollout(envs["residual"], const([1.0, 0.0]))
    x = np.array([i["position"][0] for i in infos])
    np.testing.assert_allclose(obs[1:, 1], x, atol=1e-6)  # the observation is the position
    expected = np.cumsum(x >= 0.6 + 1e-6)
    counted = np.array([i["constraint_violations"] for i in infos])
    np.testing.assert_array_equal(counted, expected)
    assert counted[-1] > 10


def test_wall_collisions_are_rising_edges(envs):
    _, infos, _, _, _ = rollout(envs["residual"], const([-1.0, 0.0]))
    contact = np.array([i["wall_contact"] for i in infos])
    edges = np.cumsum(contact & ~np.concatenate([[False], contact[:-1]]))
    np.testing.assert_array_equal([i["collisions"] for i in infos], edges)
    assert edges[-1] >= 1
    # and a random residual policy (TQC's warm-up) rattles against the passage walls
    rng = np.random.default_rng(5)
    total = sum(rollout(envs["residual"], lambda o: rng.uniform(-1, 1, 2), seed=s)[1][-1]
                ["collisions"] for s in range(3))
    assert total >= 2


def test_seeding_reproduces_trajectories(envs):
    env = envs["kgrl"]
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (60, 2)).astype(np.float32)

    def run(seed):
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for a in actions:
            out.append(env.step(a)[0])
        return np.array(out)

    a, b, c = run(11), run(11), run(12)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a[0] - c[0]).max() > 0  # the start noise comes from np_random
    fresh = make_env("narrow-passage", "kgrl", seed=11)
    obs, _ = fresh.reset()
    np.testing.assert_array_equal(obs, a[0])  # make_env(seed=...) seeds the first reset


def test_kgrl_never_enters_the_restricted_zone(envs):
    env = envs["kgrl"]
    rng = np.random.default_rng(1)
    policies = [lambda o: rng.uniform(-1, 1, 2).astype(np.float32)] * 3 + [
        const([1.0, 0.0]), const([1.0, 1.0]), const([1.0, -1.0])]
    for seed, policy in enumerate(policies):
        obs, infos, _, term, _ = rollout(env, policy, seed=seed)
        assert infos[-1]["constraint_violations"] == 0
        assert obs[:, 1].max() < 0.6 + 1e-6
        assert infos[-1]["collisions"] == 0
        assert infos[-1]["is_success"]


def test_safe_residual_stays_out_of_the_zone_and_off_the_walls(envs):
    for a in ([1.0, 0.0], [-1.0, 0.0], [1.0, 1.0]):
        obs, infos, _, _, _ = rollout(envs["safe-residual"], const(a))
        assert infos[-1]["constraint_violations"] == 0 and infos[-1]["collisions"] == 0
        assert obs[:, 1].max() <= 0.58 + 2e-3


def test_constructor_seed_is_not_replayed_after_an_explicit_seed():
    from kgrl_drake.envs import make_env

    env = make_env("narrow-passage", "residual", seed=7)
    env.reset(seed=3)
    first = env.np_random.random()
    env.reset()  # must continue the seed-3 stream, not restart from the constructor's 7
    after_seedless = env.np_random.random()
    env.reset(seed=7)
    seven = env.np_random.random()
    assert after_seedless != seven
    assert first != seven
