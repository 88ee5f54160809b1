"""``kgrl bench kmp``'s extended-precision reference: certified on the right support,
refused on a wrong one, and equal to ``lcns_kmp_predict`` on a family problem."""
import importlib.util

import numpy as np
import pytest

from kgrl_drake import resources
from kgrl_drake.kmp import LcNsKmp

_spec = importlib.util.spec_from_file_location("bench_kmp", resources.benchmark_path("kmp"))
bench = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bench)


def test_reference_is_certified_on_the_optimal_support_only():
    P = bench.family_problem(10.0, 0.5, N=80)
    lam = beta = 1.0
    model = LcNsKmp(P["s"], P["mu"], P["sigma"], l=bench.L_KERNEL, lam=lam, beta=beta,
                    G=P["g"], c=P["c"])
    ours = model.predict(P["s"], xi=P["xi"][None], s_xi=[P["s_xi"]])
    support = np.flatnonzero(model.alpha_)
    assert len(support) >= 3
    ref, info = bench.reference_solution(P, lam, beta, support)
    assert info["certified"], info
    assert bench.rel_err(ours, ref) <= 1e-8
    # One active row dropped: that constraint breaks (not certified).
    _, wrong = bench.reference_solution(P, lam, beta, support[1:])
    assert not wrong["certified"] and wrong["min_constraint_value"] < -1e-6


def test_peer_formulation_solved_exactly_is_the_same_problem():
    """On a well-conditioned family (inputs on [0, 10], lam = beta = 10) the peer's
    explicit-inverse QP, solved exactly, is the reference problem to rounding."""
    P = bench.family_problem(10.0, 0.5, N=60)
    model = LcNsKmp(P["s"], P["mu"], P["sigma"], l=bench.L_KERNEL, lam=10.0, beta=10.0,
                    G=P["g"], c=P["c"])
    model.predict(P["s"], xi=P["xi"][None], s_xi=[P["s_xi"]])
    ref, info = bench.reference_solution(P, 10.0, 10.0, np.flatnonzero(model.alpha_))
    assert info["certified"] and np.count_nonzero(model.alpha_) >= 2
    assert bench.rel_err(bench.peer_formulation_exact(P, 10.0, 10.0), ref) <= 1e-7


def test_reference_with_vector_inputs():
    """The same reference with s (N, 2) and the kernel exp(-l ||a - b||^2): certified on
    our support and equal to ``LcNsKmp``, refused on a wrong support, and equal to the
    peer's explicit-inverse QP solved exactly (a well-conditioned span)."""
    P = bench.vector_problem(10.0, N=64, seed=3)
    model = LcNsKmp(P["s"], P["mu"], P["sigma"], l=bench.L_KERNEL, lam=1.0, beta=1.0,
                    G=P["g"], c=P["c"])
    ours = model.predict(P["s"], xi=P["xi"][None], s_xi=P["s_xi"][None])
    support = np.flatnonzero(model.alpha_)
    assert len(support) >= 3
    ref, info = bench.reference_solution(P, 1.0, 1.0, support)
    assert info["certified"], info
    assert bench.rel_err(ours, ref) <= 1e-8
    _, wrong = bench.reference_solution(P, 1.0, 1.0, support[1:])
    assert not wrong["certified"]
    assert bench.rel_err(bench.peer_formulation_exact(P, 1.0, 1.0), ref) <= 1e-7


def test_reference_one_column_inputs_equal_scalar_inputs():
    """s as an (N, 1) matrix gives the scalar path's reference to rounding."""
    P = bench.family_problem(10.0, 0.5, N=50)
    model = LcNsKmp(P["s"], P["mu"], P["sigma"], l=bench.L_KERNEL, lam=1.0, beta=1.0,
                    G=P["g"], c=P["c"])
    model.predict(P["s"], xi=P["xi"][None], s_xi=[P["s_xi"]])
    support = np.flatnonzero(model.alpha_)
    ref1, _ = bench.reference_solution(P, 1.0, 1.0, support)
    P2 = dict(P, s=P["s"][:, None], s_xi=np.array([P["s_xi"]]))
    ref2, info = bench.reference_solution(P2, 1.0, 1.0, support)
    assert info["certified"] and bench.rel_err(ref2, ref1) <= 1e-14
    assert bench.rel_err(bench.peer_formulation_exact(P2, 1.0, 1.0),
                         bench.peer_formulation_exact(P, 1.0, 1.0)) <= 1e-12


def test_convention_check_sees_a_swapped_lambda_beta():
    peer = pytest.importorskip("lc_ns_kmp")
    P = bench.vector_problem(10.0, N=49, seed=1)
    conv = bench.convention_check(peer, P)
    assert max(conv["kmp_rel"], conv["null_space_inactive_rows_rel"]) <= 1e-9

    class Swapped:                                  # a peer with lambda and beta exchanged
        @staticmethod
        def LC_NS_KMP(D, N, lam, beta, l):
            return peer.LC_NS_KMP(D, N, beta, lam, l)

    bad = bench.convention_check(Swapped, P)
    assert bad["kmp_rel"] > 1e-3 and bad["null_space_inactive_rows_rel"] > 1e-3


def test_problems_option():
    assert bench.parse_args(["--problems", "vector"]).problems == ("vector",)
    assert bench.parse_args(["--problems", "state,vector"]).problems == ("vector", "state")
    assert "families" not in bench.parse_args(["--families", "none"]).problems
    assert bench.parse_args([]).problems == bench.PROBLEMS
    with pytest.raises(SystemExit):
        bench.parse_args(["--problems", "vectors"])
