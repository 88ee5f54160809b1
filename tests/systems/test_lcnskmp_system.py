"""LcNsKmpSystem: ports, one solve per period, state in the Context, reset, failure path."""
import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from kgrl_drake.kmp import RecedingHorizonStepper, StepResult
from kgrl_drake.systems.lcnskmp_system import STATUS_FIELDS, LcNsKmpSystem

PERIOD = 0.01


def _reference(n=40):
    s = np.arange(n) * PERIOD * 5
    mu = np.stack([np.sin(s), 0.5 * s], axis=1)
    var = 0.01 + 0.05 * np.exp(-((s - s.mean()) ** 2) / 0.1)
    sigma = np.einsum("n,ij->nij", var, np.eye(2))
    return s, mu, sigma


def _make_stepper():
    s, mu, sigma = _reference()
    n = len(s)
    G = np.tile(np.array([[[-1.0, 0.0]]]), (n, 1, 1))  # x <= 0.5
    c = np.full((n, 1), -0.5)
    return RecedingHorizonStepper(s, mu, sigma, horizon=8, l=2.0, lam=1.0, beta=1.0, G=G, c=c)


@pytest.fixture(scope="module")
def stepper():
    return _make_stepper()


def _simulator(system, xi, outputs=("command", "status")):
    """The system fed a constant xi, with its ``outputs`` exported under their names."""
    b = DiagramBuilder()
    sys_ = b.AddSystem(system)
    src = b.AddSystem(ConstantVectorSource(np.asarray(xi, float)))
    b.Connect(src.get_output_port(), sys_.get_xi_input_port())
    for name in outputs:
        b.ExportOutput(sys_.GetOutputPort(name), name)
    return Simulator(b.Build())


def _run(system, xi, steps, simulator=None):
    """Simulate with constant xi; return the command/status after each period."""
    if simulator is None:
        simulator = _simulator(system, xi)
    d = simulator.get_system()
    ctx = simulator.get_mutable_context()
    cmds, stats = [], []
    k0 = int(round(ctx.get_time() / PERIOD))
    for k in range(k0, k0 + steps):
        simulator.AdvanceTo((k + 1) * PERIOD)  # same rounding as Drake's k * period
        cmds.append(d.GetOutputPort("command").Eval(ctx).copy())
        stats.append(d.GetOutputPort("status").Eval(ctx).copy())
    return np.array(cmds), np.array(stats), simulator


def test_ports_and_no_feedthrough(stepper):
    sys_ = LcNsKmpSystem(stepper, PERIOD)
    assert sys_.get_xi_input_port().size() == stepper.xi_size
    assert sys_.get_command_output_port().size() == stepper.output_size
    assert sys_.get_status_output_port().size() == len(STATUS_FIELDS) == 3
    assert not sys_.HasAnyDirectFeedthrough()
    with pytest.raises(RuntimeError, match="time-driven"):
        sys_.get_measured_state_input_port()


def test_commands_match_stepper_and_respect_constraint(stepper):
    xi = np.array([40.0, -3.0])  # pushes x up against x <= 0.5
    sys_ = LcNsKmpSystem(stepper, PERIOD)
    cmds, stats, _ = _run(sys_, xi, 30)
    # update k (at t_k) uses reference index k; after AdvanceTo(t_{k+1}) we see command k
    for k in range(30):
        np.testing.assert_allclose(cmds[k], stepper.step(k, xi).command, atol=1e-12)
    assert np.all(cmds[:, 0] <= 0.5 + 1e-6)
    assert np.all(stats[:, 0] == 1) and np.all(stats[:, 1] == 0)
    assert stats[:, 2].max() >= 1, "the constraint should be active somewhere"
    unconstrained = np.array([stepper.step(k, np.zeros(2)).command[0] for k in range(30)])
    assert np.any(cmds[:, 0] > unconstrained + 1e-4), "xi must move the command"


def test_index_saturates_at_the_end(stepper):
    sys_ = LcNsKmpSystem(stepper, PERIOD)
    cmds, _, _ = _run(sys_, np.zeros(2), stepper.n_steps + 5)
    np.testing.assert_allclose(cmds[-1], stepper.step(stepper.n_steps - 1, np.zeros(2)).command)


def test_simulator_reset_restarts(stepper):
    sys_ = LcNsKmpSystem(stepper, PERIOD)
    first, _, sim = _run(sys_, np.array([5.0, 1.0]), 12)
    ctx = sim.get_mutable_context()
    ctx.SetTimeStateAndParametersFrom(sim.get_system().CreateDefaultContext())
    sim.Initialize()
    second, _, _ = _run(sys_, None, 12, simulator=sim)
    np.testing.assert_allclose(first, second, atol=0)
    # the default context holds the xi = 0 command at s_0 and index 0
    fresh = sys_.CreateDefaultContext()
    np.testing.assert_allclose(sys_.get_command_output_port().Eval(fresh),
                               stepper.step(0, np.zeros(2)).command)


def test_two_systems_on_one_stepper_advanced_in_turns_do_not_see_each_other():
    """State lives in the Context, and the stepper holds only caches of the reference: two
    systems on one stepper object (solver=None keeps the stepper's own), simulated in turns
    with different xi, each command what a stepper of their own gives."""
    shared = _make_stepper()
    sys_a = LcNsKmpSystem(shared, PERIOD, solver=None)
    sys_b = LcNsKmpSystem(shared, PERIOD, solver=None)
    xi_a, xi_b = np.array([40.0, -3.0]), np.array([-5.0, 2.0])
    sim_a, sim_b = _simulator(sys_a, xi_a), _simulator(sys_b, xi_b)
    got_a, got_b = [], []
    for _ in range(4):
        got_a.append(_run(None, None, 5, simulator=sim_a)[0])
        got_b.append(_run(None, None, 5, simulator=sim_b)[0])
    for got, xi in ((got_a, xi_a), (got_b, xi_b)):
        own = _make_stepper()
        want = np.array([own.step(k, xi).command for k in range(20)])
        np.testing.assert_array_equal(np.concatenate(got), want)
    assert np.abs(np.concatenate(got_a) - np.concatenate(got_b)).max() > 1e-3


class _FlakyStepper:
    """Wraps a real stepper; fails (solved=False, raises, or returns an unsafe command)
    at chosen indices."""

    def __init__(self, inner, fail=(), raise_at=(), unsafe_at=()):
        self.inner, self.fail, self.raise_at, self.unsafe_at = inner, fail, raise_at, unsafe_at
        self.n_steps, self.output_size, self.xi_size = inner.n_steps, inner.output_size, inner.xi_size
        self.G, self.c, self.s = inner.G, inner.c, inner.s

    def step(self, n, xi):
        r = self.inner.step(n, xi)
        if n in self.raise_at:
            raise RuntimeError("solver crashed")
        if n in self.fail:
            return StepResult(r.command + 1.0, False, 0, r.alpha)
        if n in self.unsafe_at:  # claims success but violates x <= 0.5
            return StepResult(np.array([0.9, r.command[1]]), True, 0, r.alpha)
        return r


def test_failure_holds_last_safe_command(stepper):
    flaky = _FlakyStepper(stepper, fail={5}, raise_at={6}, unsafe_at={7})
    sys_ = LcNsKmpSystem(flaky, PERIOD)
    xi = np.array([2.0, 0.0])
    cmds, stats, _ = _run(sys_, xi, 10)
    for k in (5, 6, 7):
        np.testing.assert_allclose(cmds[k], cmds[4])  # held
        assert stats[k, 0] == 0 and stats[k, 1] == 1
    np.testing.assert_allclose(cmds[8], stepper.step(8, xi).command)
    assert stats[8, 0] == 1 and stats[8, 1] == 0
    assert np.all(cmds[:, 0] <= 0.5 + 1e-6)


SPEED = 0.8  # |d eta_j/ds| <= SPEED on both outputs (xi = [40, -3] drives y faster)


@pytest.fixture(scope="module")
def rate_stepper(stepper):
    G_v = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    return RecedingHorizonStepper(stepper.s, stepper.mu, stepper.sigma, horizon=8, l=2.0,
                                  lam=1.0, beta=1.0, G=stepper.G, c=stepper.c, G_v=G_v,
                                  c_v=np.full(4, -SPEED))


def _run_rate(system, xi, steps):
    """Like :func:`_run`, with ``command_rate``: a dict of each output after each period."""
    names = ("command", "command_rate", "status")
    sim = _simulator(system, xi, names)
    d, ctx = sim.get_system(), sim.get_mutable_context()
    out = {name: [] for name in names}
    for k in range(steps):
        sim.AdvanceTo((k + 1) * PERIOD)
        for name, rows in out.items():
            rows.append(d.GetOutputPort(name).Eval(ctx).copy())
    return {name: np.array(rows) for name, rows in out.items()}


def test_command_rate_port_only_with_derivative_rows(stepper, rate_stepper):
    plain = LcNsKmpSystem(stepper, PERIOD)
    assert not plain.has_command_rate
    assert not plain.HasOutputPort("command_rate")
    with pytest.raises(RuntimeError, match="command_rate: .*no derivative rows"):
        plain.get_command_rate_output_port()
    sys_ = LcNsKmpSystem(rate_stepper, PERIOD)
    assert sys_.has_command_rate
    assert sys_.get_command_rate_output_port().size() == rate_stepper.output_size
    assert not sys_.HasAnyDirectFeedthrough()
    fresh = sys_.CreateDefaultContext()  # the zero-input rate at s_0, in the Context
    np.testing.assert_allclose(sys_.get_command_rate_output_port().Eval(fresh),
                               rate_stepper.step(0, np.zeros(2)).command_dot)


def test_command_rate_is_the_steppers_checked_derivative(rate_stepper):
    xi = np.array([40.0, -3.0])  # a push far from the reference: the limit binds
    out = _run_rate(LcNsKmpSystem(rate_stepper, PERIOD), xi, 30)
    for k in range(30):
        res = rate_stepper.step(k, xi)
        np.testing.assert_allclose(out["command"][k], res.command, atol=1e-12)
        np.testing.assert_allclose(out["command_rate"][k], res.command_dot, atol=1e-12)
    assert np.all(out["status"][:, 0] == 1)
    assert np.abs(out["command_rate"]).max() <= SPEED + 1e-6
    assert np.abs(out["command_rate"]).max() >= SPEED - 1e-6, "the limit should bind"


class _FastStepper(_FlakyStepper):
    """Claims success at ``fast_at`` with a derivative that breaks the speed limit."""

    def __init__(self, inner, fast_at=()):
        super().__init__(inner)
        self.fast_at, self.G_v, self.c_v = fast_at, inner.G_v, inner.c_v

    def step(self, n, xi):
        r = self.inner.step(n, xi)
        if n in self.fast_at:
            return StepResult(r.command, True, 0, r.alpha, r.window, r.command_dot + 2 * SPEED)
        return r


def test_a_command_whose_rate_breaks_the_limit_is_not_output(rate_stepper):
    xi = np.array([2.0, 0.0])
    out = _run_rate(LcNsKmpSystem(_FastStepper(rate_stepper, fast_at={6}), PERIOD), xi, 9)
    np.testing.assert_allclose(out["command"][6], out["command"][5])  # held, with its rate
    np.testing.assert_allclose(out["command_rate"][6], out["command_rate"][5])
    assert out["status"][6, 0] == 0 and out["status"][6, 1] == 1
    np.testing.assert_allclose(out["command_rate"][7], rate_stepper.step(7, xi).command_dot)
    assert np.abs(out["command_rate"]).max() <= SPEED + 1e-6


def test_measured_state_drives_the_index(stepper):
    sys_ = LcNsKmpSystem(stepper, PERIOD, phase_of_state=lambda x: x[0], measured_state_size=1)
    b = DiagramBuilder()
    s = b.AddSystem(sys_)
    xi = b.AddSystem(ConstantVectorSource(np.zeros(2)))
    phase = b.AddSystem(ConstantVectorSource(np.array([stepper.s[17] + 1e-3])))
    b.Connect(xi.get_output_port(), s.get_xi_input_port())
    b.Connect(phase.get_output_port(), s.get_measured_state_input_port())
    b.ExportOutput(s.get_command_output_port(), "command")
    b.ExportOutput(s.get_status_output_port(), "status")
    cmds, _, _ = _run(None, None, 3, simulator=Simulator(b.Build()))
    for c in cmds:  # the index follows the measured phase, not time
        np.testing.assert_allclose(c, stepper.step(17, np.zeros(2)).command)


def test_a_non_finite_measured_state_holds_the_command_and_flags_it(stepper):
    # A NaN from a sensor fails that update like a failed QP: the last safe command is
    # held and the status says so; the simulation goes on and recovers.
    sys_ = LcNsKmpSystem(stepper, PERIOD, phase_of_state=lambda x: x[0], measured_state_size=1)
    b = DiagramBuilder()
    s = b.AddSystem(sys_)
    xi = b.AddSystem(ConstantVectorSource(np.zeros(2)))
    phase = b.AddSystem(ConstantVectorSource(np.array([stepper.s[17]])))
    b.Connect(xi.get_output_port(), s.get_xi_input_port())
    b.Connect(phase.get_output_port(), s.get_measured_state_input_port())
    b.ExportOutput(s.get_command_output_port(), "command")
    b.ExportOutput(s.get_status_output_port(), "status")
    sim = Simulator(b.Build())
    good, _, sim = _run(None, None, 2, simulator=sim)
    source_context = phase.GetMyMutableContextFromRoot(sim.get_mutable_context())
    phase.get_mutable_source_value(source_context).SetFromVector([np.nan])
    held, stats, sim = _run(None, None, 3, simulator=sim)
    np.testing.assert_array_equal(held, np.repeat(good[-1:], 3, axis=0))
    assert np.all(stats[:, 0] == 0) and np.all(stats[:, 1] == 1)
    phase.get_mutable_source_value(source_context).SetFromVector([stepper.s[20]])
    after, stats, _ = _run(None, None, 1, simulator=sim)
    np.testing.assert_allclose(after[0], stepper.step(20, np.zeros(2)).command)
    assert stats[0, 0] == 1


def test_vector_measured_state_drives_a_state_driven_stepper():
    """s (N, 2): the index is the reference state nearest to the measured position."""
    rng = np.random.default_rng(0)
    s = rng.uniform(0.0, 1.0, size=(30, 2))
    mu = np.column_stack([1.0 - s[:, 0], -s[:, 1]])
    sigma = np.tile(0.01 * np.eye(2), (30, 1, 1))
    st = RecedingHorizonStepper(s, mu, sigma, horizon=6, G=[[-1.0, 0.0]], c=[-0.5])
    x = s[11] + np.array([0.004, -0.003])
    sys_ = LcNsKmpSystem(st, PERIOD, phase_of_state=lambda q: q[:2], measured_state_size=2,
                         xi_offset=mu)
    b = DiagramBuilder()
    k = b.AddSystem(sys_)
    xi = b.AddSystem(ConstantVectorSource(np.array([0.3, 0.0])))
    pos = b.AddSystem(ConstantVectorSource(x))
    b.Connect(xi.get_output_port(), k.get_xi_input_port())
    b.Connect(pos.get_output_port(), k.get_measured_state_input_port())
    b.ExportOutput(k.get_command_output_port(), "command")
    b.ExportOutput(k.get_status_output_port(), "status")
    cmds, _, _ = _run(None, None, 3, simulator=Simulator(b.Build()))
    n = st.nearest(x)
    assert n == 11
    for c in cmds:
        np.testing.assert_allclose(c, st.step_at(x, mu[n] + [0.3, 0.0]).command)


def test_bad_arguments(stepper):
    with pytest.raises(ValueError, match="period"):
        LcNsKmpSystem(stepper, 0.0)
    with pytest.raises(TypeError, match="stepper"):
        LcNsKmpSystem(object(), PERIOD)
    with pytest.raises(ValueError, match="phase_of_state"):
        LcNsKmpSystem(stepper, PERIOD, phase_of_state=lambda x: 0.0)


def test_xi_offset_shifts_the_target(stepper):
    offset = stepper.mu.copy()
    sys_ = LcNsKmpSystem(stepper, PERIOD, xi_offset=offset)
    cmds, _, _ = _run(sys_, np.array([1.5, 0.0]), 10)
    for k in range(10):
        np.testing.assert_allclose(cmds[k], stepper.step(k, offset[k] + [1.5, 0.0]).command)
    with pytest.raises(ValueError, match="xi_offset"):
        LcNsKmpSystem(stepper, PERIOD, xi_offset=offset[:3])


@pytest.mark.parametrize("solver", ["osqp", "clarabel", "active-set"])
def test_solver_is_selectable_and_answers_agree(stepper, solver):
    xi = np.array([40.0, -3.0])
    sys_ = LcNsKmpSystem(stepper, PERIOD, solver=solver)
    assert sys_.stepper.solver == solver
    cmds, stats, _ = _run(sys_, xi, 20)
    ref = np.array([stepper.step(k, xi).command for k in range(20)])
    np.testing.assert_allclose(cmds, ref, atol=1e-7)
    assert np.all(stats[:, 0] == 1)


def test_default_solver_is_drake_osqp(stepper):
    assert LcNsKmpSystem(stepper, PERIOD).stepper.solver == "osqp"
    with pytest.raises(ValueError, match="^solver: expected one of"):
        LcNsKmpSystem(stepper, PERIOD, solver="gurobi")


def test_ill_conditioned_reference_never_emits_a_violating_command():
    """sigma_x = 1e-12 (K + gamma Sigma near singular, cond ~ 1e18) with x <= 0.1 cutting
    through the mean: every emitted command meets x <= 0.1 to 1e-7."""
    n = 60
    s = np.linspace(0.0, 1.0, n)
    mu = np.column_stack([0.3 * np.sin(3 * s) + 0.05, 0.2 * s])
    sigma = np.tile(np.diag([1e-12, 1e-2]), (n, 1, 1))
    st_ = RecedingHorizonStepper(s, mu, sigma, horizon=40, G=[[-1.0, 0.0]], c=[-0.1])
    sys_ = LcNsKmpSystem(st_, PERIOD, xi_offset=mu)
    cmds, stats, _ = _run(sys_, np.array([0.3, -0.2]), n)
    assert cmds[:, 0].max() <= 0.1 + 1e-7
    assert stats[:, 0].mean() > 0.9


STEP = np.array([0.004, 0.006])  # |command_k - command_{k-1}| <= STEP per output


@pytest.fixture(scope="module")
def step_stepper(stepper):
    return RecedingHorizonStepper(stepper.s, stepper.mu, stepper.sigma, horizon=8, l=2.0,
                                  lam=1.0, beta=1.0, G=stepper.G, c=stepper.c, max_step=STEP)


def test_step_bound_passes_the_held_command_and_bounds_the_change(stepper, step_stepper):
    xi = np.array([40.0, -3.0])  # far from the reference: every step wants to jump
    sys_ = LcNsKmpSystem(step_stepper, PERIOD)
    np.testing.assert_array_equal(sys_.max_step, STEP)
    assert LcNsKmpSystem(stepper, PERIOD).max_step is None
    cmds, stats, _ = _run(sys_, xi, 30)
    assert np.all(stats[:, 0] == 1)
    # the same as the stepper fed the previous command (the Context's held one)
    prev = sys_.get_command_output_port().Eval(sys_.CreateDefaultContext())
    for k in range(30):
        np.testing.assert_allclose(cmds[k], step_stepper.step(
            k, xi, previous_command=prev).command, atol=1e-12)
        prev = cmds[k]
    change = np.abs(np.diff(np.vstack([step_stepper.step(0, np.zeros(2)).command, cmds]),
                            axis=0))
    assert np.all(change <= STEP + 1e-7)
    assert np.any(change >= STEP - 1e-7), "the bound should bind"
    assert np.all(cmds[:, 0] <= 0.5 + 1e-6)
    free, _, _ = _run(LcNsKmpSystem(stepper, PERIOD), xi, 30)
    assert np.abs(np.diff(free, axis=0)).max(axis=0) @ [1, 1] > 2 * STEP.sum()


class _JumpyStepper(_FlakyStepper):
    """Claims success at ``jump_at`` with a command farther than max_step from the last."""

    def __init__(self, inner, jump_at=()):
        super().__init__(inner)
        self.jump_at, self.max_step = jump_at, inner.max_step

    def step(self, n, xi, previous_command=None):
        r = self.inner.step(n, xi, previous_command=previous_command)
        if n in self.jump_at:
            return StepResult(r.command + np.array([0.0, 3 * STEP[1]]), True, 0, r.alpha)
        return r


def test_a_command_that_jumps_past_the_step_bound_is_not_output(step_stepper):
    xi = np.array([2.0, 0.0])
    cmds, stats, _ = _run(LcNsKmpSystem(_JumpyStepper(step_stepper, jump_at={6}), PERIOD),
                          xi, 9)
    np.testing.assert_allclose(cmds[6], cmds[5])
    assert stats[6, 0] == 0 and stats[6, 1] == 1
    assert stats[7, 0] == 1
    assert np.all(np.abs(np.diff(cmds, axis=0)) <= STEP + 1e-7)
