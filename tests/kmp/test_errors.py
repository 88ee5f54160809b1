"""Every error of the KMP API, with its message naming the field."""
import numpy as np
import pytest

from kgrl_drake.kmp import (InfeasibleConstraintsError, LcNsKmp, NonFiniteError,
                            NonIncreasingInputError, NonPsdCovarianceError,
                            RecedingHorizonStepper, ShapeError, XiSizeError, fit_gmm,
                            lcns_kmp_predict)

N, O = 8, 2
S = np.linspace(0, 1, N)
MU = np.column_stack([S, S ** 2])
SIG = np.tile(0.01 * np.eye(O), (N, 1, 1))


def test_all_errors_are_value_errors():
    for cls in (NonFiniteError, NonIncreasingInputError, NonPsdCovarianceError, ShapeError,
                XiSizeError, InfeasibleConstraintsError):
        assert issubclass(cls, ValueError)


@pytest.mark.parametrize("field,kwargs", [
    ("s", dict(s=np.r_[S[:3], np.nan, S[4:]])),
    ("mu", dict(mu=np.where(np.arange(N)[:, None] == 2, np.inf, MU))),
    ("sigma", dict(sigma=np.where(np.arange(N)[:, None, None] == 5, np.nan, SIG))),
    ("s_query", dict(s_query=[0.1, np.nan])),
])
def test_non_finite(field, kwargs):
    args = dict(s=S, mu=MU, sigma=SIG, s_query=S)
    args.update(kwargs)
    with pytest.raises(NonFiniteError, match=rf"^{field}: non-finite value at index"):
        lcns_kmp_predict(**args)


@pytest.mark.parametrize("field,kwargs,pattern", [
    ("mu", dict(mu=MU[:-1]), r"expected shape \(8, \?\), got \(7, 2\)"),
    ("sigma", dict(sigma=SIG[:, :1, :]), r"expected shape \(8, 2, 2\)"),
    ("s", dict(s=S[:, None, None]), r"expected a 1-D or 2-D array"),
    ("s_query", dict(s=np.column_stack([S, S ** 3])), r"expected shape \(Q, 2\) for the 2-D "
                                                       r"inputs of s, got \(8,\)"),
    ("s_query", dict(s=S[:, None]), r"expected shape \(Q, 1\)"),
    ("mu", dict(mu=MU[:, 0]), r"expected a 2-D array"),
])
def test_mis_shaped(field, kwargs, pattern):
    args = dict(s=S, mu=MU, sigma=SIG, s_query=S)
    args.update(kwargs)
    with pytest.raises(ShapeError, match=rf"^{field}: {pattern}"):
        lcns_kmp_predict(**args)


def test_constraint_shapes():
    with pytest.raises(ShapeError, match=r"^G: expected shape \(8, \?, 2\), got \(8, 1, 3\)"):
        lcns_kmp_predict(S, MU, SIG, S, G=np.ones((N, 1, 3)), c=np.ones((N, 1)))
    with pytest.raises(ShapeError, match=r"^c: expected shape \(8, 1\)"):
        lcns_kmp_predict(S, MU, SIG, S, G=np.ones((N, 1, 2)), c=np.ones((N, 2)))
    with pytest.raises(ShapeError, match=r"^c: G and c must be given together"):
        lcns_kmp_predict(S, MU, SIG, S, G=np.ones((N, 1, 2)))


def test_non_psd_covariance_names_the_point():
    bad = SIG.copy()
    bad[3] = np.array([[0.01, 0.0], [0.0, -0.02]])
    with pytest.raises(NonPsdCovarianceError, match=r"^sigma: covariance at n=3 is not positive "
                                                   r"semi-definite") as err:
        lcns_kmp_predict(S, MU, bad, S)
    assert err.value.index == 3
    asym = SIG.copy()
    asym[6, 0, 1] = 0.005
    with pytest.raises(NonPsdCovarianceError, match=r"^sigma: covariance at n=6 is not symmetric"):
        LcNsKmp(S, MU, asym)


def test_non_increasing_time():
    s = S.copy()
    s[4] = s[3]
    with pytest.raises(NonIncreasingInputError,
                       match=r"^s: must be strictly increasing; s\[4\]=0.428571 <= s\[3\]"):
        lcns_kmp_predict(s, MU, SIG, S)
    with pytest.raises(NonIncreasingInputError, match=r"^s: must be strictly increasing"):
        RecedingHorizonStepper(S[::-1], MU, SIG, horizon=3)


def test_xi_of_the_wrong_size():
    m = LcNsKmp(S, MU, SIG, beta=1.0)
    with pytest.raises(XiSizeError, match=r"^xi: expected shape \(1, 2\) to match s_xi"):
        m.predict(S, xi=np.ones((1, 3)), s_xi=[0.5])
    with pytest.raises(XiSizeError, match=r"^xi: expected shape \(2, 2\)"):
        m.predict(S, xi=np.ones((1, 2)), s_xi=[0.2, 0.5])
    with pytest.raises(XiSizeError, match=r"^s_xi: required when xi is given"):
        m.predict(S, xi=np.ones((1, 2)))
    for G in (None, [[1.0, 0.0]]):  # the unconstrained and the constrained path
        model = LcNsKmp(S, MU, SIG, beta=1.0, G=G, c=None if G is None else [-10.0])
        with pytest.raises(XiSizeError, match=r"^s_xi: has no points; for no null-space targets"):
            model.predict(S, xi=np.zeros(0), s_xi=np.zeros(0))
    st = RecedingHorizonStepper(S, MU, SIG, horizon=4)
    with pytest.raises(XiSizeError, match=r"^xi: expected 2 values \(one null-space action at "
                                          r"s_n\), got shape \(3,\)"):
        st.step(0, np.ones(3))
    with pytest.raises(ShapeError, match=r"^n: step index must be an int in \[0, 8\)"):
        st.step(8, np.ones(2))


def test_infeasible_constraints_say_where():
    G = np.zeros((N, 2, O))
    c = np.zeros((N, 2))
    G[:, 0, 0], c[:, 0] = 1.0, 0.0            # eta_0 >= 0 everywhere
    G[5, 1, 0], c[5, 1] = -1.0, 0.5           # and eta_0 <= -0.5 at n = 5: impossible
    with pytest.raises(InfeasibleConstraintsError,
                       match=r"^G: constraints are infeasible at reference point\(s\) n=5 "
                             r"\(s=0.714286\)") as err:
        lcns_kmp_predict(S, MU, SIG, S, G=G, c=c)
    assert err.value.points == (5,) and err.value.rows == (10, 11)
    with pytest.raises(InfeasibleConstraintsError, match="infeasible.*n=5"):
        RecedingHorizonStepper(S, MU, SIG, horizon=3, G=G, c=c)


def test_scalar_parameters_and_solver():
    with pytest.raises(ShapeError, match=r"^lam: must be > 0"):
        LcNsKmp(S, MU, SIG, lam=0.0)
    with pytest.raises(ShapeError, match=r"^beta: must be >= 0"):
        LcNsKmp(S, MU, SIG, beta=-1.0)
    with pytest.raises(ValueError, match=r"^solver: expected one of"):
        LcNsKmp(S, MU, SIG, solver="gurobi")
    with pytest.raises(ShapeError, match=r"^horizon: must be an int >= 1"):
        RecedingHorizonStepper(S, MU, SIG, horizon=0)
    with pytest.raises(ShapeError, match=r"^mu: with_velocity=True needs \[position; velocity\]"):
        LcNsKmp(S, np.ones((N, 3)), np.tile(np.eye(3), (N, 1, 1)), with_velocity=True)
    with pytest.raises(ShapeError, match=r"^n_components: must be a positive int"):
        fit_gmm(S, MU, n_components=0)


@pytest.mark.parametrize("solver", ["osqp", "clarabel"])
def test_jointly_infeasible_through_a_rank_one_kernel(solver):
    from _kmp_oracle import BumpKernel
    s = np.array([0.0, 0.5, 1.0])
    G = np.array([[[1.0]], [[-1.0]], [[0.0]]])       # eta(0) >= 1 and eta(0.5) <= -1, but
    c = np.array([[1.0], [1.0], [-1.0]])             # eta = w phi(s) with one bump phi > 0
    model = LcNsKmp(s, np.zeros((3, 1)), np.tile(0.1 * np.eye(1), (3, 1, 1)), G=G, c=c,
                    kernel=BumpKernel([0.5], 0.5), solver=solver)
    with pytest.raises(InfeasibleConstraintsError, match=r"^G: constraints are jointly "
                                                         r"infeasible .*points \[0, 1\]"):
        model.predict(s)


@pytest.mark.parametrize("cls, extra", [(LcNsKmp, {}), (RecedingHorizonStepper, {"horizon": 4})])
def test_both_models_reject_a_non_callable_kernel(cls, extra):
    with pytest.raises(ShapeError, match="kernel: must be callable"):
        cls(S, MU, SIG, kernel="squared-exponential", **extra)


def _nan_at_the_ends(a, b):
    k = np.exp(-0.5 * np.subtract.outer(a, b) ** 2)
    k[0, -1] = np.nan
    return k


@pytest.mark.parametrize("cls, extra", [(LcNsKmp, {}), (RecedingHorizonStepper, {"horizon": N}),
                                        (RecedingHorizonStepper, {"horizon": N, "G": None})])
def test_a_kernel_that_returns_nan_is_refused_naming_the_kernel(cls, extra):
    kwargs = {"G": [[1.0, 0.0]], "c": [-1.0], **extra}
    if kwargs["G"] is None:
        kwargs.pop("G"), kwargs.pop("c")
    with pytest.raises(NonFiniteError, match=r"^kernel: _nan_at_the_ends\(a, b\) returned nan "
                                             r"at a\[0\], b\[7\]"):
        model = cls(S, MU, SIG, kernel=_nan_at_the_ends, **kwargs)
        model.predict(S, xi=MU[:1], s_xi=S[:1]) if cls is LcNsKmp else model.step(0, MU[0])


def test_zero_covariance_is_named_as_the_cause_of_joint_infeasibility():
    # Sigma = 0 pins the output to the mean: the error says so, not only "the kernel".
    with pytest.raises(InfeasibleConstraintsError, match=r"sigma is zero at points \[0"):
        lcns_kmp_predict(S, MU, np.zeros_like(SIG), S, G=[[1.0, 0.0]], c=[0.2])


@pytest.mark.parametrize("value", [np.inf, np.nan, 2.5, True, "4"])
def test_counts_that_are_not_whole_numbers_are_named(value):
    with pytest.raises(ShapeError, match=r"^horizon: must be an int >= 1"):
        RecedingHorizonStepper(S, MU, SIG, horizon=value)
    with pytest.raises(ShapeError, match=r"^max_components: must be a positive int"):
        fit_gmm(S, MU, max_components=value)


def test_flags_must_be_booleans():
    # bool("no") is True: a string flag would switch the option on.
    with pytest.raises(ShapeError, match=r"^working_set: expected True, False or None, got 'no'"):
        LcNsKmp(S, MU, SIG, working_set="no")
    with pytest.raises(ShapeError, match=r"^with_velocity: expected True or False, got 'no'"):
        LcNsKmp(S, MU, SIG, with_velocity="no")


@pytest.mark.parametrize("gamma", [np.nan, -1.0, 0.0, "x", True])
def test_dual_qp_gamma_is_named(gamma):
    """NaN returned NaN matrices, -1 blamed sigma, 'x' was float()'s own error."""
    model = LcNsKmp(S, MU, SIG, G=np.array([[-1.0, 0.0]]), c=np.array([-0.5]))
    with pytest.raises(ValueError, match=r"^gamma: (must be finite|must be > 0|expected a number)"):
        model.dual_qp(gamma=gamma)
    assert model.dual_qp(gamma=2.0)[0].shape == (N, N)


def test_none_complex_and_flags_are_named_not_turned_into_numbers():
    """None became a NaN array, complex sigma lost its imaginary part with a warning, lam=True
    was 1.0, and a NaN step index was int()'s own error."""
    with pytest.raises(ShapeError, match=r"^s_query: expected an array, got None$"):
        lcns_kmp_predict(S, MU, SIG, None)
    with pytest.raises(ShapeError, match=r"^sigma: expected real numbers, got complex values$"):
        lcns_kmp_predict(S, MU, SIG + 0j, S)
    with pytest.raises(ShapeError, match=r"^lam: expected a number, got True$"):
        lcns_kmp_predict(S, MU, SIG, S, lam=True)
    with pytest.raises(ShapeError, match=r"^l: expected a number, got '2'$"):
        lcns_kmp_predict(S, MU, SIG, S, l="2")
    with pytest.raises(ShapeError, match=r"^mu: cannot be converted to a float array"):
        lcns_kmp_predict(S, [[1.0, 2.0]] * (len(S) - 1) + [[3.0]], SIG, S)
    stepper = RecedingHorizonStepper(S, MU, SIG, horizon=4)
    with pytest.raises(ShapeError, match=r"^xi: expected an array, got None$"):
        stepper.step(0, None)
    for n in (np.nan, "a", 2.5):
        with pytest.raises(ShapeError, match=r"^n: step index must be an int"):
            stepper.step(n, MU[0])
    assert stepper.step(np.int64(2), MU[2]).solved


def test_wrong_objects_and_seeds_are_named():
    """They were AttributeErrors and sklearn's InvalidParameterError."""
    from kgrl_drake.kmp import ReferenceTrajectory, gmr

    s = np.linspace(0, 1, 30)
    eta = np.column_stack([s, s ** 2])
    for seed in (-1, 1.5, "a", True):
        with pytest.raises(ShapeError, match=r"^seed: must be an integer in \[0, 4294967295\]"):
            fit_gmm(s, eta, 2, seed=seed)
    with pytest.raises(TypeError, match=r"^gmm: expected a GMM"):
        gmr(None, s)
    with pytest.raises(TypeError, match=r"^ref: expected a ReferenceTrajectory, got dict$"):
        LcNsKmp.from_reference({"s": s})
    with pytest.raises(TypeError, match=r"^demos: expected a Demonstrations, got str$"):
        ReferenceTrajectory.from_demonstrations("x")


def test_names_that_are_not_strings_and_a_kernel_length_that_is_not_a_number_are_named():
    from kgrl_drake.kmp import Demonstrations, SquaredExponential

    S2 = np.tile(S, (2, 1))
    with pytest.raises(ValueError, match=r"^names: expected strings, got \(1, 2\)$"):
        Demonstrations(S2, np.zeros((2, N, 2)), names=(1, 2))
    with pytest.raises(ValueError, match=r"^l: kernel length parameter must be a number"):
        SquaredExponential("a")
    assert Demonstrations(S2, np.zeros((2, N, 2)), names=np.array(["x", "y"])).names == ("x", "y")
