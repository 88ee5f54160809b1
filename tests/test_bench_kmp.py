"""``kgrl bench kmp``'s extended-precision reference: certified on the right support,
refused on a wrong one, and equal to ``lcns_kmp_predict`` on a family problem."""
import importlib.util

import numpy as np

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
