"""The narrow passage's speed limit, end to end: ``make_env("narrow-passage", "kgrl",
constraints={"speed_limit": 0.8})`` bounds KGRL's commands by v_j = 0.8 x the
demonstrations' peak speed along axis j, in two ways, both checked on the diagram's
outputs at every env step of an episode of extreme actions (random corners of the action
box):

- the executed commands: their finite-difference speed |command_n - command_{n-1}| /
  period <= v_j (the stepper's step bound, max_step = v * period, tied to the command the
  LcNsKmpSystem holds in its Context);
- the slope of each step's prediction: |d eta_j/dt| at s_n <= v_j (derivative rows,
  exported as ``command_rate``, the same solution as ``command``).

The position rows x <= 0.6 still hold, no step falls back to the held command, and the
episode still reaches the goal. Without the limit the same actions drive the commands'
finite-difference speed to about 37 times v and the derivative to about 3 times.
"""
import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from kgrl_drake.envs import make_env
from kgrl_drake.kmp import RecedingHorizonStepper

FRACTION = 0.8
TOL = 1e-6


def _episode(env, actions):
    """Run ``actions`` until the episode ends; per step the diagram's command, its rate
    (when exported) and the KMP status, read after the step; ``command0`` is the command
    output after the reset (the one the first step starts from); ``success`` the last
    step's ``is_success``."""
    u = env.unwrapped
    env.reset(seed=0)
    d, ctx = u.diagram, u.context
    out = {"command": [], "command_rate": [], "kmp_status": []}
    command0 = d.GetOutputPort("command").Eval(ctx).copy()
    info, term = {}, False
    for a in actions:
        _, _, term, trunc, info = env.step(a)
        for name, rows in out.items():
            if d.HasOutputPort(name):
                rows.append(d.GetOutputPort(name).Eval(ctx).copy())
        if term or trunc:
            break
    ep = {name: np.array(rows) for name, rows in out.items()}
    ep["command0"], ep["success"], ep["terminated"] = command0, info.get("is_success"), term
    return ep


def _fd_speed(env, ep):
    """|command_n - command_{n-1}| / period at every step (n = 0 against ``command0``)."""
    cmds = np.vstack([ep["command0"], ep["command"]])
    return np.abs(np.diff(cmds, axis=0)) / env.unwrapped.scenario.policy_period


@pytest.fixture(scope="module")
def corners():
    rng = np.random.default_rng(0)
    return rng.choice([-1.0, 1.0], size=(400, 2)).astype(np.float32)  # the box's corners


@pytest.fixture(scope="module")
def limited(corners):
    env = make_env("narrow-passage", "kgrl", seed=0, constraints={"speed_limit": FRACTION})
    return env, _episode(env, corners)


@pytest.fixture(scope="module")
def unlimited(corners):
    env = make_env("narrow-passage", "kgrl", seed=0)
    return env, _episode(env, corners)


def test_speed_limit_holds_in_every_step_of_a_kgrl_episode(limited):
    env, ep = limited
    models = env.unwrapped.built.models
    demos = models.demonstrations
    peak = np.max([np.abs(np.gradient(demos.eta[m], demos.s[m], axis=0)).max(axis=0)
                   for m in range(demos.n_demos)], axis=0)
    np.testing.assert_allclose(models.speed_limit, FRACTION * peak, rtol=1e-12)
    limit = models.speed_limit
    np.testing.assert_allclose(env.unwrapped.built.command_system.max_step,
                               limit * env.unwrapped.scenario.policy_period, rtol=1e-12)
    n = len(ep["command"])
    assert n >= 100 and ep["command_rate"].shape == (n, 2)
    fallbacks = int(np.count_nonzero(ep["kmp_status"][:, 1]))
    fd = _fd_speed(env, ep)
    ratio = np.abs(ep["command_rate"]) / limit
    print(f"{n} steps, {fallbacks} held (fallback) steps, success {ep['success']}; "
          f"max finite-difference speed / limit = {(fd / limit).max():.9f} (excess "
          f"{(fd - limit).max():.2e}); max |command_rate| / limit = {ratio.max():.9f}")
    # the executed commands move no faster than the limit, in every step
    assert (fd - limit).max() <= TOL
    assert (fd / limit).max() >= 1 - TOL, "the extreme actions should drive them to it"
    # the slope of every step's prediction too
    assert (np.abs(ep["command_rate"]) - limit).max() <= TOL
    assert ratio.max() >= 1 - TOL
    assert ep["command"][:, 0].max() <= 0.6 + 1e-7  # the position rows x <= 0.6 still hold
    assert fallbacks == 0, "every step solved (no held command)"
    assert ep["terminated"] and ep["success"], "the limited episode still reaches the goal"


def test_the_limit_binds(limited, unlimited, corners):
    """Without the limit, the same actions drive the commanded derivative more than 20 %
    past it and the commands' finite-difference speed more than 10 times: the derivative of the unlimited env's commands is read from the same stepper
    with slack derivative rows, whose commands are checked to be the env's."""
    env, ep = unlimited
    assert not env.unwrapped.diagram.HasOutputPort("command_rate")
    models = env.unwrapped.built.models
    assert models.speed_limit is None
    assert models.xi_scale == limited[0].unwrapped.built.models.xi_scale  # same actions
    ref, base = models.reference, models.stepper
    with threadpool_limits(1):
        slack = RecedingHorizonStepper(
            ref.s, ref.mu, ref.sigma, horizon=base.horizon, l=base.l, lam=base.lam,
            beta=base.beta, G=base.G, c=base.c, solver=base.solver,
            G_v=np.vstack([np.eye(2), -np.eye(2)]), c_v=np.full(4, -1e6))
    n = len(ep["command"])
    steps = [slack.step(k, ref.mu[k] + models.xi_scale * corners[k].astype(float))
             for k in range(n)]
    np.testing.assert_allclose([r.command for r in steps], ep["command"], atol=1e-7)
    limit = limited[0].unwrapped.built.models.speed_limit
    ratio = np.abs([r.command_dot for r in steps]) / limit
    fd = _fd_speed(env, ep) / limit
    print(f"without the limit: max |d eta/dt| / limit = {ratio.max():.3g}, max "
          f"finite-difference speed / limit = {fd.max():.3g}")
    assert ratio.max() > 1.2
    assert fd.max() > 10
