"""The stepper's step bound ``max_step``: |eta_j(s_n) - previous_j| <= max_step_j as extra
position rows at the window's first point. The command equals the functional LC-NS-KMP
of the window with those rows added (position-only and with derivative rows), meets them
on the output, is bit-identical to a stepper without the option when no previous command
is given, fails cleanly (not solved) when the rows cannot hold, and bad input names its
field."""
import numpy as np
import pytest

from kgrl_drake.kmp import (LcNsKmp, NonFiniteError, RecedingHorizonStepper, ShapeError,
                            lcns_kmp_predict)

TOL = 1e-7


def _ref(N=40, O=2):
    s = np.linspace(0, 4, N)
    mu = np.column_stack([np.sin(s), 0.5 * s, np.cos(s)])[:, :O]
    var = 0.005 + 0.1 * np.exp(-4 * (s - 2.0) ** 2)
    return s, mu, var[:, None, None] * np.eye(O)[None]


def _x_cap(N, cap):
    """x <= cap at every point: g = [-1, 0], c = -cap."""
    return np.tile(np.array([[-1.0, 0.0]]), (N, 1, 1)), np.full((N, 1), -cap)


def _with_step_rows(G, c, n, e, prev, m):
    """The window n..e-1's rows plus the step rows at its first point (zero rows, which
    always hold, pad the other points)."""
    O = len(prev)
    F = 0 if G is None else G.shape[1]
    Ga = np.zeros((e - n, F + 2 * O, O))
    ca = np.full((e - n, F + 2 * O), -1.0)
    if F:
        Ga[:, :F], ca[:, :F] = G[n:e], c[n:e]
    for j in range(O):
        Ga[0, F + 2 * j, j], ca[0, F + 2 * j] = 1.0, prev[j] - m[j]
        Ga[0, F + 2 * j + 1, j], ca[0, F + 2 * j + 1] = -1.0, -prev[j] - m[j]
    return Ga, ca


@pytest.mark.parametrize("solver", ["active-set", "osqp"])
@pytest.mark.parametrize("with_cap", [True, False])
def test_step_rows_match_the_functional_kmp_and_hold_on_the_command(solver, with_cap):
    N, O, h = 40, 2, 8
    s, mu, sigma = _ref(N, O)
    G, c = _x_cap(N, 0.8) if with_cap else (None, None)
    m = np.array([0.02, 0.03])
    st = RecedingHorizonStepper(s, mu, sigma, horizon=h, G=G, c=c, max_step=m, solver=solver)
    rng = np.random.default_rng(1)
    prev, bound, res = mu[0].copy(), 0, None
    for n in range(N):
        xi = mu[n] + rng.normal(0, 1, O)
        res = st.step(n, xi, warm_start=res, previous_command=prev)
        assert res.solved and res.alpha_step.shape == (2 * O,)
        e = min(n + h, N)
        Ga, ca = _with_step_rows(G, c, n, e, prev, m)
        want = lcns_kmp_predict(s[n:e], mu[n:e], sigma[n:e], [s[n]], beta=1.0, G=Ga, c=ca,
                                xi=xi[None], s_xi=[s[n]])[0]
        np.testing.assert_allclose(res.command, want, atol=1e-6)
        assert np.all(np.abs(res.command - prev) <= m + TOL)
        if with_cap:
            assert res.command[0] <= 0.8 + TOL
        bound += bool(np.any(res.alpha_step > 0))
        prev = res.command
    assert bound >= N // 2, "the test needs binding step rows"


def test_step_rows_with_derivative_rows():
    N, O, h = 30, 2, 6
    s, mu, sigma = _ref(N, O)
    G, c = _x_cap(N, 0.8)
    vmax = 0.6
    G_v = np.broadcast_to(np.vstack([np.eye(O), -np.eye(O)]), (N, 2 * O, O)).copy()
    c_v = np.full((N, 2 * O), -vmax)
    m = np.array([0.05, 0.02])
    st = RecedingHorizonStepper(s, mu, sigma, horizon=h, G=G, c=c, G_v=G_v, c_v=c_v,
                                max_step=m, solver="active-set")
    rng = np.random.default_rng(2)
    prev, bound = mu[0].copy(), 0
    for n in range(N):
        xi = mu[n] + rng.normal(0, 1, O)
        res = st.step(n, xi, previous_command=prev)
        assert res.solved
        e = min(n + h, N)
        Ga, ca = _with_step_rows(G, c, n, e, prev, m)
        kmp = LcNsKmp(s[n:e], mu[n:e], sigma[n:e], beta=1.0, G=Ga, c=ca, G_v=G_v[n:e],
                      c_v=c_v[n:e], solver="clarabel")
        eta, eta_dot = kmp.predict_with_derivative([s[n]], xi[None], [s[n]])
        np.testing.assert_allclose(res.command, eta[0], atol=1e-6)
        np.testing.assert_allclose(res.command_dot, eta_dot[0], atol=1e-6)
        assert np.all(np.abs(res.command - prev) <= m + TOL)
        assert np.all(np.abs(res.command_dot) <= vmax + TOL)
        bound += bool(np.any(res.alpha_step > 0))
        prev = res.command
    assert bound >= N // 3


@pytest.mark.parametrize("derivative", [False, True])
def test_without_a_previous_command_the_steps_are_bit_identical(derivative):
    N, O, h = 30, 2, 6
    s, mu, sigma = _ref(N, O)
    G, c = _x_cap(N, 0.6)
    kw = dict(horizon=h, G=G, c=c, solver="osqp")
    if derivative:
        kw.update(G_v=np.broadcast_to(np.vstack([np.eye(O), -np.eye(O)]), (N, 2 * O, O)),
                  c_v=np.full((N, 2 * O), -0.5))
    plain = RecedingHorizonStepper(s, mu, sigma, **kw)
    bounded = RecedingHorizonStepper(s, mu, sigma, max_step=np.full(O, 0.01), **kw)
    rng = np.random.default_rng(3)
    ra = rb = None
    for n in range(N):
        xi = mu[n] + rng.normal(0, 1, O)
        ra, rb = plain.step(n, xi, warm_start=ra), bounded.step(n, xi, warm_start=rb)
        assert np.array_equal(ra.command, rb.command) and np.array_equal(ra.alpha, rb.alpha)
        assert ra.solved == rb.solved and rb.alpha_step is None
        if derivative:
            assert np.array_equal(ra.command_dot, rb.command_dot)


def test_infeasible_step_rows_fail_cleanly():
    """A previous command at x = 2 with max_step 0.1 asks for x >= 1.9 next to x <= 0.8:
    not solved, and the returned command is the window's checked fallback (x <= 0.8), not
    a command that breaks a row it reports as met."""
    N, O, h = 20, 2, 5
    s, mu, sigma = _ref(N, O)
    G, c = _x_cap(N, 0.8)
    st = RecedingHorizonStepper(s, mu, sigma, horizon=h, G=G, c=c,
                                max_step=np.array([0.1, 0.1]), solver="osqp")
    plain = RecedingHorizonStepper(s, mu, sigma, horizon=h, G=G, c=c, solver="osqp")
    prev = np.array([2.0, mu[5, 1]])
    res = st.step(5, mu[5], previous_command=prev)
    assert not res.solved
    assert res.command[0] <= 0.8 + TOL
    assert np.abs(res.command - prev).max() > 0.1
    # the stepper is not left broken: the same window without the rows is as before
    np.testing.assert_allclose(st.step(5, mu[5]).command, plain.step(5, mu[5]).command,
                               atol=TOL)
    # and a reachable previous command solves again
    ok = st.step(5, mu[5], previous_command=plain.step(4, mu[4]).command)
    assert ok.solved


def test_inf_leaves_an_output_unbounded():
    N, O, h = 20, 2, 5
    s, mu, sigma = _ref(N, O)
    st = RecedingHorizonStepper(s, mu, sigma, horizon=h, max_step=np.array([0.01, np.inf]),
                                solver="active-set")
    free = RecedingHorizonStepper(s, mu, sigma, horizon=h)
    prev = mu[3] - 0.5
    res = st.step(4, mu[4], previous_command=prev)
    assert res.solved and res.alpha_step.shape == (2,)
    assert abs(res.command[0] - prev[0]) <= 0.01 + TOL
    assert abs(res.command[1] - prev[1]) > 0.1          # y moves freely
    assert not np.allclose(res.command, free.step(4, mu[4]).command)


def test_bad_step_bound_input_names_the_field():
    N, O = 10, 2
    s, mu, sigma = _ref(N, O)
    for bad in ([0.1], [0.1, 0.0], [0.1, -1.0], [np.nan, 0.1], [np.inf, np.inf]):
        with pytest.raises((ShapeError, NonFiniteError), match="max_step"):
            RecedingHorizonStepper(s, mu, sigma, horizon=3, max_step=bad)
    plain = RecedingHorizonStepper(s, mu, sigma, horizon=3)
    with pytest.raises(ShapeError, match="previous_command"):
        plain.step(0, mu[0], previous_command=mu[0])
    st = RecedingHorizonStepper(s, mu, sigma, horizon=3, max_step=[0.1, 0.1])
    for bad in ([0.0], [0.0, np.nan], [[0.0, 0.0]]):
        with pytest.raises((ShapeError, NonFiniteError), match="previous_command"):
            st.step(0, mu[0], previous_command=bad)
