"""The narrow passage's speed limit, end to end: ``make_env("narrow-passage", "kgrl",
constraints={"speed_limit": 0.8})`` adds derivative rows |d eta_j/dt| <= 0.8 x the
demonstrations' peak speed along axis j to the KGRL stepper, and the env's diagram exports
the checked derivative as ``command_rate``.

"Measured on the commanded trajectory" means here: at every env step, the derivative
d eta/dt at s_n of the LC-NS-KMP prediction whose value at s_n is the command sent to the
robot (the diagram's ``command_rate`` output, the same solution as ``command``). That is
what the QP constrains, and it holds to solver precision in every step of an episode of
extreme actions (random corners of the action box).

It is not the speed of the sequence of commands. Each step solves a new window with a new
xi, so the commands of consecutive steps come from different predictions; their finite-
difference speed (command_{n+1} - command_n) / period is not bounded by the limit. Measured
in this test's episode (seed 0, 275 steps to the goal): max |d eta/dt| / limit = 1.000000
with the limit, 3.13 without; the finite-difference speed of the commands reaches 23.4x
the limit with it (36.9x without). Even a constant zero action (the LfD mean) gives 1.27x
(1.51x without): the GMR mean itself moves at up to 1.46x the limit (faster than 0.8 of
the demonstrations' peak), so the limit slows each window's prediction and the next
window, anchored to the mean further on, catches up.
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
    (when exported) and the KMP status, read after the step."""
    u = env.unwrapped
    env.reset(seed=0)
    d, ctx = u.diagram, u.context
    out = {"command": [], "command_rate": [], "kmp_status": []}
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        for name, rows in out.items():
            if d.HasOutputPort(name):
                rows.append(d.GetOutputPort(name).Eval(ctx).copy())
        if term or trunc:
            break
    return {name: np.array(rows) for name, rows in out.items()}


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
    n = len(ep["command"])
    assert n >= 100 and ep["command_rate"].shape == (n, 2)
    assert np.all(ep["kmp_status"][:, 0] == 1), "every step solved (no held command)"
    ratio = np.abs(ep["command_rate"]) / limit
    assert (np.abs(ep["command_rate"]) - limit).max() <= TOL
    assert ratio.max() >= 1 - TOL, "the extreme actions should drive the command to the limit"
    assert ep["command"][:, 0].max() <= 0.6 + 1e-7  # the position rows x <= 0.6 still hold
    fd = np.abs(np.diff(ep["command"], axis=0)) / env.unwrapped.scenario.policy_period
    print(f"max |command_rate| / limit = {ratio.max():.6f}; finite-difference speed of the "
          f"commands / limit = {(fd / limit).max():.3g}")
    # Not a bound on the step-to-step speed (module docstring): switching corners moves the
    # null-space target by up to 0.2 per axis between steps.
    assert (fd / limit).max() > 1


def test_the_limit_binds(limited, unlimited, corners):
    """Without the limit, the same actions drive the commanded derivative more than 20 %
    past it: the derivative of the unlimited env's commands is read from the same stepper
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
    ratio = np.abs([r.command_dot for r in steps]) / limited[0].unwrapped.built.models.speed_limit
    print(f"without the limit: max |d eta/dt| / limit = {ratio.max():.3g}")
    assert ratio.max() > 1.2
