"""``kgrl bench kmp``: this project's LC-NS-KMP against the authors' ``lc-ns-kmp`` (PyPI).

    kgrl bench kmp [--quick] [--json out/bench/kmp.json] [--repeats R] [--episodes E]
                   [--problems full,families,windows,vector,state]

Measured in one run, on the same problems, for both libraries:

1. ``full``: a whole trajectory, N = 500 reference points, O = 2, F = 2, one xi at
   t = 3.2 s. Ours: ``lcns_kmp_predict`` (functional API, Drake OSQP, everything built
   per call, as the peer does) and ``LcNsKmp(..., solver="active-set")`` built once and
   re-predicted with a new xi. Peer: ``LC_NS_KMP.predict_LCNS``.
2. ``window25`` / ``window50``: one receding-horizon step, O = 6, F = 4: the prediction at
   s_n from the window n .. n+h-1 with xi at s_n. Ours: ``RecedingHorizonStepper.step``
   (solver ``active-set``, windows precomputed) and, for reference, the one-shot
   ``lcns_kmp_predict`` on the window. Peer: ``predict_LCNS`` on the same window.
3. ``episode25`` / ``episode50``: the stepper's per-step time over whole episodes with
   xi ~ N(0, sigma^2 I); sigma is calibrated first so that a constraint is active in at
   least 30 % of the steps (the fraction is reported). The Drake OSQP stepper is timed on
   the same episodes as the reference path.
4. Agreement: max |ours - peer| / max |peer| on every problem above (for the episodes: at
   the steps where the peer was timed, all with full windows).
5. ``families``: whole trajectories, N = 500, O = 2, F = 2 (x <= upper, y >= lower at
   every point), over these problem families: inputs on [0, 1] (the
   authors' convention; with l = 2 the kernel matrix is near singular) and [0, 10];
   lambda, beta from 0.1 to 10 (and the authors' defaults lambda = beta = 6 on [0, 1]);
   bounds placed so that the unconstrained prediction breaks them at 10 %, 30 % or 50 %
   of the points. Ours: ``lcns_kmp_predict`` (default ``solver="osqp"``, everything
   built per call; at N F = 1000 > 100 rows it solves on a working set whose small QPs
   go to the active-set solver) and ``solver="active-set"``; peer: ``predict_LCNS``.
   Reported per family: times, speed ratio, agreement, the fraction of points where the
   constrained output sits on a bound, and both sides' worst violation; the worst family
   decides the targets (>= 30x, agreement <= 1e-6). The output check is never skipped:
   every ``lcns_kmp_predict`` output is verified on the constraints inside the library.
   Where the two disagree by more than 1e-6, both answers are scored by the dual
   objective of Eq. (16) (``dual_gap``), which the exact optimum minimises.
6. ``reference``: both libraries against an extended-precision solution of each family
   (``reference_solution``: 80-bit residuals, certified by the KKT conditions of
   Eq. (16) in that precision), so that agreement compares like with like where the
   peer itself is inaccurate. Its Python binding exposes no solver settings (PIQP at its
   built-in defaults), so it cannot be run more tightly; where the two disagree, the
   peer's own float64 QP is also solved exactly (``peer_formulation_exact``) to tell its
   formulation error from its solver's.
7. ``vector``: vector inputs, I = 2 (a state-driven KMP: s_n is a point of the plane), N =
   200, O = 2, F = 2, one xi at a reference state, on two spans of the plane. Ours:
   ``lcns_kmp_predict`` (Drake OSQP, everything built per call) and
   ``solver="active-set"``; peer: ``predict_LCNS`` with s as an (N, 2) matrix (its kernel
   is exp(-l ||a - b||^2), as ours). Targets: agreement <= 1e-6, >= 10x faster. Each
   span also gets the diagnostics of 6 (the extended-precision reference with vector
   inputs, and where the libraries disagree the peer's own QP solved exactly), so the
   agreement figure is read next to whose answer is off.
8. ``state25``: the state-driven receding-horizon stepper, I = 2, h = 25, O = 6, F = 4:
   400 reference states along a planar path, episodes of states near the path;
   ``RecedingHorizonStepper.step_at`` finds the nearest reference point and solves on
   the window of its 25 nearest neighbours (windows precomputed). xi ~ N(0, sigma^2 I)
   with sigma calibrated as in 3. Peer: ``predict_LCNS`` on the same window. Targets:
   median <= 0.25 ms, p99 <= 1 ms, agreement <= 1e-6.

Conventions matched to the peer (its source, ``src/lc-ns-kmp.cpp``): it enforces
g^T eta >= c (whatever its docstring says), uses the same F rows at every point, puts one
xi at ``s_hat`` with K_ = k(s_hat, s_hat) I = I, and A = (K + gamma Sigma)^{-1}.

Timing: ``time.perf_counter`` around each call; median and p99 per call. Both sides run
single-threaded by default: our BLAS through threadpoolctl (``--blas-threads``), the peer's
OpenMP through ``OMP_NUM_THREADS`` (``--peer-threads``, 0 = leave the environment alone).
On this shared 2-core machine, threads that spin while other engineers' jobs hold the cores
made both libraries up to 100x slower. The load average is recorded before and after.
"""
from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from kgrl_drake.commands.args import ArgumentParser, path_arg, seed_arg
from kgrl_drake.commands.paths import writable_file
from kgrl_drake.fileio import atomic_write_text

T_XI = 3.2
L_KERNEL = 2.0
LAM = 1.0
BETA = 1.0
EP_T_END = 10.0          # 6D episode: 400 steps over 10 s (dt = 25 ms)
EP_STEPS = 400
ACTIVE_TARGET = 0.30

TARGETS = {
    "agreement_rel": 1e-6,
    "full_speedup": 10.0,
    "family_speedup": 30.0,
    "stepper25_median_ms": 0.25,
    "stepper25_p99_ms": 1.0,
    "stepper50_median_ms": 1.0,
    "vector_speedup": 10.0,
}
VECTOR_SPANS = (3.0, 10.0)
PROBLEMS = ("full", "families", "windows", "vector", "state")   # --problems, run in this order


def parse_args(argv=None):
    p = ArgumentParser(prog="kgrl bench kmp", description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true",
                   help="fewer repeats and episodes (a smoke run, about a minute)")
    p.add_argument("--json", type=path_arg, default=Path("out/bench/kmp.json"),
                   help="where to write the results (default out/bench/kmp.json)")
    p.add_argument("--repeats", type=int, default=None,
                   help="repeats of each one-shot call (default 7, quick 2)")
    p.add_argument("--episodes", type=int, default=None,
                   help="timed stepper episodes per horizon (default 5, quick 1)")
    p.add_argument("--peer-steps", type=int, default=None,
                   help="peer calls per episode horizon (default 40, quick 8)")
    p.add_argument("--seed", type=seed_arg, default=0)
    p.add_argument("--families", choices=("all", "none"), default="all",
                   help="time the N = 500 problem families (default all; quick: a subset)")
    p.add_argument("--problems", default="all",
                   help="comma-separated subset of " + ",".join(PROBLEMS) + " (default all; "
                        "--families none drops families)")
    p.add_argument("--blas-threads", type=int, default=1,
                   help="BLAS threads for our side (default 1)")
    p.add_argument("--peer-threads", type=int, default=1,
                   help="OMP_NUM_THREADS for the peer (default 1, like our side; 0 leaves "
                        "the environment as it is)")
    args = p.parse_args(argv)
    for name in ("repeats", "episodes", "peer_steps"):
        val = getattr(args, name)
        if val is not None and val < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1, got {val}")
    if args.blas_threads < 1:
        p.error(f"--blas-threads must be >= 1, got {args.blas_threads}")
    if args.peer_threads < 0:
        p.error(f"--peer-threads must be >= 0, got {args.peer_threads}")
    args.peer_threads = args.peer_threads or None
    picked = PROBLEMS if args.problems == "all" else tuple(
        x.strip() for x in args.problems.split(",") if x.strip())
    bad = [x for x in picked if x not in PROBLEMS]
    if bad or not picked:
        p.error(f"--problems: expected a comma-separated subset of {','.join(PROBLEMS)}, "
                f"got {args.problems!r}")
    args.problems = tuple(x for x in PROBLEMS if x in picked
                          and not (x == "families" and args.families == "none"))
    args.repeats = args.repeats or (2 if args.quick else 7)
    args.episodes = args.episodes or (1 if args.quick else 5)
    args.peer_steps = args.peer_steps or (8 if args.quick else 40)
    args.json = writable_file(args.json, "--json", (".json",))  # before the minutes of timing
    return args


def import_peer():
    """Import ``lc_ns_kmp``; pip-install it into this interpreter if it is missing."""
    try:
        import lc_ns_kmp
        return lc_ns_kmp
    except ImportError:
        pass
    print(f"kgrl bench kmp: the peer library lc-ns-kmp is not importable; installing it "
          f"for this benchmark: {sys.executable} -m pip install lc-ns-kmp", flush=True)
    proc = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "lc-ns-kmp"])
    if proc.returncode != 0:
        print("kgrl bench kmp: error: could not install lc-ns-kmp (PyPI). Install it by "
              f"hand: {sys.executable} -m pip install lc-ns-kmp", file=sys.stderr)
        raise SystemExit(2)
    import importlib

    importlib.invalidate_caches()
    import lc_ns_kmp
    return lc_ns_kmp


# ---- problems --------------------------------------------------------------------------
def full_problem(seed: int):
    """N = 500, O = 2, F = 2: the Fig. 2 demonstrations' GMR on 500 points, rows
    y >= -1.1 and x <= 2.6, and a xi at t = 3.2 s that pushes y below -1.1."""
    from kgrl_drake.figures.fig2 import synthetic_demonstrations
    from kgrl_drake.kmp import ReferenceTrajectory

    demos = synthetic_demonstrations(seed)
    s = np.linspace(0.0, 5.0, 500)
    ref = ReferenceTrajectory.from_demonstrations(demos, n_components=6, s_query=s, seed=seed)
    g = np.array([[0.0, 1.0], [-1.0, 0.0]])
    c = np.array([-1.1, -2.6])
    xi = np.array([0.0, -300.0])
    return dict(s=ref.s, mu=ref.mu, sigma=ref.sigma, g=g, c=c, xi=xi, s_xi=T_XI)


def pose_reference(seed: int, n_steps: int = EP_STEPS, t_end: float = EP_T_END):
    from kgrl_drake.kmp import synthetic

    return synthetic.pose_reference(seed, n_steps, t_end)


# (name, input span, lambda, beta, fraction of points the unconstrained prediction breaks)
FAMILIES = [("authors' defaults [0,1]", 1.0, 6.0, 6.0, 0.3)] + [
    (f"[0,{span:g}] lam={lam:g} beta={beta:g} {frac:.0%}", span, lam, beta, frac)
    for span in (1.0, 10.0)
    for lam, beta in ((0.1, 0.1), (1.0, 1.0), (10.0, 10.0), (0.1, 10.0), (10.0, 0.1))
    for frac in (0.1, 0.5)]
QUICK_FAMILIES = [0, 1, 4, 12, 19]


def family_problem(span: float, frac: float, N: int = 500):
    """A smooth 2D reference on N points over [0, span] with a variance bump, rows
    x <= upper and y >= lower set at the (1 - frac) and frac quantiles of the mean, and one
    xi at 32 % of the span that pushes against both."""
    s = np.linspace(0.0, span, N)
    t = s / span
    mu = np.column_stack([np.sin(2 * np.pi * t) + 0.3 * t, np.cos(3 * np.pi * t)])
    var = 1e-3 * (1.0 + 5.0 * np.exp(-(t - 0.4) ** 2 / 0.02))
    sigma = var[:, None, None] * np.eye(2)[None]
    g = np.array([[-1.0, 0.0], [0.0, 1.0]])
    c = np.array([-np.quantile(mu[:, 0], 1.0 - frac), np.quantile(mu[:, 1], frac)])
    return dict(s=s, mu=mu, sigma=sigma, g=g, c=c, xi=np.array([0.3, -0.3]),
                s_xi=0.32 * span)


def dual_gap(P, lam, beta, ours_out, peer_out):
    """Which answer is better where they disagree: both outputs written as eta = m + P
    alpha with alpha >= 0 (ours exactly; the peer's by nonnegative least squares, whose
    relative residual is returned too), then the dual objective 1/2 a^T Q a + q^T a of
    Eq. (16), which the optimum minimises. Uses LcNsKmp's internal maps (a diagnostic).
    Returns (f_ours, f_peer, fit residual of the peer's alpha)."""
    from scipy.optimize import nnls

    from kgrl_drake.kmp import LcNsKmp

    s, mu, sigma, g, c, xi, s_xi = (P[k] for k in ("s", "mu", "sigma", "g", "c", "xi", "s_xi"))
    model = LcNsKmp(s, mu, sigma, l=L_KERNEL, lam=lam, beta=beta, G=g, c=c,
                    working_set=False, solver="active-set")
    eta = model.predict(s, xi=xi[None], s_xi=np.reshape(s_xi, (1,) + np.shape(s_xi)))
    fit = model._fit(lam + beta)
    nf = model.alpha_.size
    Pm, Q = model._P(fit, range(nf)), model._full_Q(fit)
    m = eta.reshape(-1) - Pm @ model.alpha_
    q = model._Gt(m) - model._C
    d = peer_out.reshape(-1) - m
    a_peer, resid = nnls(Pm, d, maxiter=50 * nf)

    def f(a):
        return float(0.5 * a @ Q @ a + q @ a)

    return f(model.alpha_), f(a_peer), float(resid / max(np.linalg.norm(d), 1e-300))


def sq_dist(a, b):
    """||a_i - b_j||^2 for scalar inputs (P,), (Q,) or vector inputs (P, I), (Q, I), in
    the inputs' own dtype (longdouble stays longdouble): (P, Q). The kernel of both
    libraries is exp(-l ||a - b||^2) (the peer's ``kernel_function``: exp(-l diff^T diff))."""
    a, b = np.asarray(a), np.asarray(b)
    if a.ndim == 1 and b.ndim == 1:
        return (a[:, None] - b[None, :]) ** 2
    a, b = a.reshape(len(a), -1), b.reshape(len(b), -1)
    return ((a[:, None, :] - b[None, :, :]) ** 2).sum(axis=-1)


def reference_solution(P, lam, beta, support):
    """An extended-precision reference for a family problem, independent of both libraries'
    solve paths: the kernel, A = (K + gamma Sigma)^{-1} (by iterative refinement with the
    residuals in 80-bit ``np.longdouble``, eps 1.1e-19), m, the columns of P = K A Sigma G
    on the candidate ``support`` (rows n*F + f), and alpha from the equality system
    Q_SS alpha_S = -q_S (refined the same way). Certified when the KKT conditions of
    Eq. (16) hold in extended precision: alpha_S > 0 and every constraint value
    g^T eta - c >= -1e-12 (a convex QP: then eta is the optimum).
    Returns (eta (N, D) float64, info dict)."""
    from scipy.linalg import cho_factor, cho_solve, lu_factor, lu_solve

    ld = np.longdouble
    s, mu, sigma, g, c, xi, s_xi = (P[k] for k in ("s", "mu", "sigma", "g", "c", "xi", "s_xi"))
    N, D = mu.shape
    F = len(c)
    gamma = ld(lam) + ld(beta)
    sl = s.astype(ld)
    k = np.exp(-ld(L_KERNEL) * sq_dist(sl, sl))
    Sig = sigma.astype(ld)

    def sig_apply(X):
        return np.einsum("nde,ner->ndr", Sig, X.reshape(N, D, -1)).reshape(N * D, -1)

    def M_apply(X):                                   # (K + gamma Sigma) X, K = k kron I
        return (k @ X.reshape(N, -1)).reshape(N * D, -1) + gamma * sig_apply(X)

    M64 = np.kron(k.astype(float), np.eye(D))
    M64.reshape(N, D, N, D)[np.arange(N), :, np.arange(N), :] += float(gamma) * sigma
    fac = cho_factor(M64, lower=True)

    def refine(apply, solve64, B, steps=8):
        X = solve64(B.astype(float)).astype(ld)
        for _ in range(steps):
            dX = solve64((B - apply(X)).astype(float))
            X = X + dX
            if np.abs(dX).max() <= 1e-18 * max(float(np.abs(X).max()), 1e-300):
                break
        return X

    def A_apply(B):
        return refine(M_apply, lambda b: cho_solve(fac, b), B.reshape(N * D, -1))

    mu_f = mu.astype(ld).reshape(N * D, 1)
    s_xi_l = np.asarray(s_xi, dtype=ld).reshape((1,) + sl.shape[1:])
    kxi = np.exp(-ld(L_KERNEL) * sq_dist(sl, s_xi_l))[:, 0]      # k(s_n, s_xi); K_ = I
    Khat_z = (kxi[:, None] * xi.astype(ld)[None, :]).reshape(N * D, 1)
    m = mu_f - gamma * sig_apply(A_apply(mu_f)) + ld(beta) * sig_apply(A_apply(Khat_z))
    S = np.asarray(support, dtype=int)
    n_s, f_s = np.divmod(S, F)
    SG = np.zeros((N, D, len(S)), dtype=ld)
    SG[n_s, :, np.arange(len(S))] = np.einsum("nde,ne->nd", Sig[n_s], g[f_s].astype(ld))
    SG = SG.reshape(N * D, len(S))
    PS = SG - gamma * sig_apply(A_apply(SG)) if len(S) else SG

    def Gt(X):                                                    # G_bar^T X on all rows
        return np.einsum("fd,ndr->nfr", g.astype(ld), X.reshape(N, D, -1)).reshape(N * F, -1)

    q = Gt(m)[:, 0] - np.tile(c.astype(ld), N)
    if len(S):
        QSS = Gt(PS)[S]
        lu = lu_factor(QSS.astype(float))
        alpha = refine(lambda X: QSS @ X, lambda b: lu_solve(lu, b), -q[S][:, None])[:, 0]
        eta = m[:, 0] + PS @ alpha
    else:
        alpha = np.zeros(0, dtype=ld)
        eta = m[:, 0]
    r = (eta.reshape(N, D) @ g.T.astype(ld) - c.astype(ld)).reshape(-1)
    min_alpha = float(alpha.min()) if len(S) else float("inf")
    info = {"certified": bool(min_alpha > 0 and float(r.min()) >= -1e-12),
            "support_size": int(len(S)), "min_alpha": min_alpha,
            "min_constraint_value": float(r.min()),
            "max_abs_constraint_value_on_support": float(np.abs(r[S]).max()) if len(S)
            else 0.0}
    return eta.astype(float).reshape(N, D), info


def peer_formulation_exact(P, lam, beta):
    """The peer's own dual QP, built as its ``predict_LCNS`` builds it (``src/lc-ns-kmp.cpp``:
    explicit (K + gamma Sigma)^{-1} and Sigma^{-1}, A_quad = -1/2 A (K Sigma^{-1} K +
    gamma K) A, B1, B2, B3), in float64, but solved exactly (our active-set solver to
    1e-12) instead of by PIQP; its output at the reference points (N, D). Separates the
    peer's formulation error from its solver's tolerance."""
    from kgrl_drake.kmp.active_set import solve_nnqp

    s, mu, sigma, g, c, xi, s_xi = (P[k] for k in ("s", "mu", "sigma", "g", "c", "xi", "s_xi"))
    N, D = mu.shape
    F = len(c)
    gamma = lam + beta
    K = np.kron(np.exp(-L_KERNEL * sq_dist(s, s)), np.eye(D))
    Sig, Sinv = np.zeros((N * D, N * D)), np.zeros((N * D, N * D))
    Gb = np.zeros((N * D, N * F))
    for n in range(N):
        b = slice(n * D, (n + 1) * D)
        Sig[b, b], Sinv[b, b] = sigma[n], np.linalg.inv(sigma[n])
        Gb[b, n * F:(n + 1) * F] = g.T
    Cb = np.tile(c, N)
    A = np.linalg.inv(K + gamma * Sig)
    A_quad = -0.5 * A @ (K @ Sinv @ K + gamma * K) @ A
    Khat = np.kron(np.exp(-L_KERNEL * sq_dist(np.reshape(s_xi, (1,) + s.shape[1:]), s)),
                   np.eye(D))
    mu_f = mu.reshape(-1)
    B1 = Gb.T @ Sig @ A_quad @ Sig @ Gb
    B2 = 2 * mu_f @ A_quad @ Sig @ Gb + Cb
    B3 = -beta * xi @ Khat @ A @ Sig @ Gb
    Pq = -B1 - B1.T
    alpha, _ = solve_nnqp(0.5 * (Pq + Pq.T), -(B2 + B3), tol=1e-12)
    eta = K @ (A @ (mu_f + Sig @ Gb @ alpha)) + (beta / gamma) * (Khat.T @ xi
                                                                  - K @ A @ Khat.T @ xi)
    return eta.reshape(N, D)


def compare_solvers(entry: dict, ours, peer_out, P, lam, beta, repeats) -> dict:
    """Time ``ours(solver)`` for both solvers against the peer's answer into ``entry``
    (``ours_<solver>``, ``speedup_``, ``agreement_rel_``, ``max_violation_``; on OSQP the
    on-bound fraction and, where the libraries disagree, both dual objectives); returns the
    outputs by solver. A solver that raises is recorded under ``errors`` (a failed target)."""
    g, c = P["g"], P["c"]
    outs = {}
    for solver in ("osqp", "active-set"):
        key = solver.replace("-", "_")
        try:
            ours_out, ours_t = timed(ours(solver), repeats)
        except Exception as err:          # recorded and shown as a failed target
            entry["errors"][f"ours_{key}"] = f"{type(err).__name__}: {err}"
            entry[f"ours_{key}"] = None
            continue
        entry[f"ours_{key}"] = stats_ms(ours_t)
        entry[f"speedup_{key}"] = entry["peer"]["median_ms"] / entry[f"ours_{key}"]["median_ms"]
        entry[f"agreement_rel_{key}"] = rel_err(ours_out, peer_out)
        entry[f"max_violation_{key}"] = float(max(0.0, -(ours_out @ g.T - c).min()))
        outs[solver] = ours_out
        if solver == "osqp":
            entry["on_bound_fraction"] = float(
                (np.abs(ours_out @ g.T - c) <= 1e-6).any(axis=1).mean())
            if entry["agreement_rel_osqp"] > TARGETS["agreement_rel"]:
                f_o, f_p, fit_res = dual_gap(P, lam, beta, ours_out, peer_out)
                entry["dual_objective"] = {"ours": f_o, "peer": f_p,
                                           "peer_alpha_fit_residual": fit_res}
    return outs


def reference_diagnostics(entry: dict, P, lam, beta, outs: dict, peer_out) -> None:
    """Both libraries against the extended-precision reference (``reference_solution``), on
    the support of our answer (a candidate only: the reference is certified by its own KKT
    check, so a wrong support fails it), into ``entry["reference"]``: ``ours_<solver>_rel``,
    ``peer_rel``, and, where ours (OSQP) and the peer disagree by more than the target, the
    peer's own float64 QP solved exactly (``peer_formulation_exact``) against the reference
    (``peer_formulation_solved_exactly_rel``) and against the peer's answer
    (``peer_formulation_exact_vs_peer_rel``): the first is the peer's formulation error,
    the second its solver's. Scalar or vector inputs. A failure is recorded under
    ``errors`` (a failed target)."""
    from kgrl_drake.kmp import LcNsKmp

    s, mu, sigma, g, c, xi, s_xi = (P[k] for k in ("s", "mu", "sigma", "g", "c", "xi", "s_xi"))
    try:
        model = LcNsKmp(s, mu, sigma, l=L_KERNEL, lam=lam, beta=beta, G=g, c=c)
        model.predict(s, xi=xi[None], s_xi=np.reshape(s_xi, (1,) + np.shape(s_xi)))
        ref, info = reference_solution(P, lam, beta, np.flatnonzero(model.alpha_))
        info["peer_rel"] = rel_err(peer_out, ref)
        if rel_err(outs.get("osqp", ref), peer_out) > TARGETS["agreement_rel"]:
            exact = peer_formulation_exact(P, lam, beta)
            info["peer_formulation_solved_exactly_rel"] = rel_err(exact, ref)
            info["peer_formulation_exact_vs_peer_rel"] = rel_err(exact, peer_out)
        for solver, o in outs.items():
            info[f"ours_{solver.replace('-', '_')}_rel"] = rel_err(o, ref)
        entry["reference"] = info
    except Exception as err:              # recorded and shown as a failed target
        entry["errors"]["reference"] = f"{type(err).__name__}: {err}"


def bench_families(peer_mod, args, res):
    from kgrl_drake.kmp import lcns_kmp_predict

    picks = QUICK_FAMILIES if args.quick else range(len(FAMILIES))
    out = []
    for i in picks:
        name, span, lam, beta, frac = FAMILIES[i]
        P = family_problem(span, frac)
        s, mu, sigma, g, c, xi, s_xi = (P[k] for k in ("s", "mu", "sigma", "g", "c", "xi",
                                                        "s_xi"))
        N = len(s)
        print(f"[bench kmp] family {name}", flush=True)

        def peer_call():
            k = peer_mod.LC_NS_KMP(2, N, lam, beta, L_KERNEL)
            k.add_constraints(g, c)
            return k.predict_LCNS(s[:, None], xi, np.array([s_xi]), s[:, None], mu, sigma)

        def ours(solver):
            return lambda: lcns_kmp_predict(s, mu, sigma, s, l=L_KERNEL, lam=lam, beta=beta,
                                            G=g, c=c, xi=xi[None], s_xi=[s_xi], solver=solver)

        peer_out, peer_t = timed(peer_call, 1)
        entry = {"family": name, "span": span, "lam": lam, "beta": beta,
                 "unconstrained_break_fraction": frac, "peer": stats_ms(peer_t),
                 "max_violation_peer": float(max(0.0, -(peer_out @ g.T - c).min())),
                 "errors": {}}
        outs = compare_solvers(entry, ours, peer_out, P, lam, beta, args.repeats)
        reference_diagnostics(entry, P, lam, beta, outs, peer_out)
        out.append(entry)
    res["families"] = out


# ---- vector inputs (I = 2) ---------------------------------------------------------------
def vector_problem(span: float, N: int = 200, seed: int = 0):
    """N = 200 states on a jittered grid of [0, span]^2, a smooth 2-D output field with a
    variance bump, rows x <= upper and y >= lower at the 70 % / 30 % quantiles of the mean,
    and one xi at a reference state near the bump that pushes against both."""
    rng = np.random.default_rng(seed)
    side = int(np.ceil(np.sqrt(N)))
    grid = np.stack(np.meshgrid(np.arange(side), np.arange(side)), axis=-1).reshape(-1, 2)
    s = (grid[:N] + 0.5 + 0.3 * rng.uniform(-1, 1, size=(N, 2))) * (span / side)
    u = s / span
    mu = np.column_stack([np.sin(2 * np.pi * u[:, 0]) + 0.3 * u[:, 1],
                          np.cos(3 * np.pi * u[:, 1]) * (0.5 + u[:, 0])])
    var = 1e-3 * (1.0 + 5.0 * np.exp(-((u - 0.4) ** 2).sum(axis=1) / 0.02))
    sigma = var[:, None, None] * np.eye(2)[None]
    g = np.array([[-1.0, 0.0], [0.0, 1.0]])
    c = np.array([-np.quantile(mu[:, 0], 0.7), np.quantile(mu[:, 1], 0.3)])
    n_xi = int(np.argmin(((u - 0.4) ** 2).sum(axis=1)))
    return dict(s=s, mu=mu, sigma=sigma, g=g, c=c, xi=np.array([0.3, -0.3]), s_xi=s[n_xi])


def bench_vector(peer_mod, args, res):
    from kgrl_drake.kmp import lcns_kmp_predict

    out = []
    for span in VECTOR_SPANS:
        P = vector_problem(span, seed=args.seed)
        s, mu, sigma, g, c, xi, s_xi = (P[k] for k in ("s", "mu", "sigma", "g", "c", "xi",
                                                        "s_xi"))
        N = len(s)
        print(f"[bench kmp] vector inputs I=2 N={N} on [0,{span:g}]^2", flush=True)

        def peer_call():
            k = peer_mod.LC_NS_KMP(2, N, LAM, BETA, L_KERNEL)
            k.add_constraints(g, c)
            return k.predict_LCNS(s, xi, s_xi, s, mu, sigma)

        def ours(solver):
            return lambda: lcns_kmp_predict(s, mu, sigma, s, l=L_KERNEL, lam=LAM, beta=BETA,
                                            G=g, c=c, xi=xi[None], s_xi=s_xi[None],
                                            solver=solver)

        peer_out, peer_t = timed(peer_call, max(1, min(args.repeats, 3)))
        entry = {"problem": {"I": 2, "N": N, "O": 2, "F": 2, "span": span},
                 "peer": stats_ms(peer_t),
                 "max_violation_peer": float(max(0.0, -(peer_out @ g.T - c).min())),
                 "errors": {}}
        outs = compare_solvers(entry, ours, peer_out, P, LAM, BETA, args.repeats)
        reference_diagnostics(entry, P, LAM, BETA, outs, peer_out)
        try:
            entry["conventions"] = convention_check(peer_mod, P)
        except Exception as err:          # recorded and shown as a failed target
            entry["errors"]["conventions"] = f"{type(err).__name__}: {err}"
        out.append(entry)
    res["vector"] = out


def convention_check(peer_mod, P, lam: float = 0.5, beta: float = 2.0) -> dict:
    """Kernel and lambda / beta conventions of the two libraries on P's inputs, without the
    dual QP (so without either solver's tolerance): vanilla KMP (``predict``: k* (K + lambda
    Sigma)^{-1} mu) and the null-space prediction with both rows far from the outputs
    (``predict_LCNS``: gamma = lambda + beta and beta / gamma enter), at lambda != beta so
    that a swap of the two would show. Returns the relative differences ours vs peer."""
    from kgrl_drake.kmp import lcns_kmp_predict

    s, mu, sigma, g, xi, s_xi = (P[k] for k in ("s", "mu", "sigma", "g", "xi", "s_xi"))
    N, D = mu.shape
    s_hat = np.reshape(s_xi, (1,) + np.shape(s_xi))
    k = peer_mod.LC_NS_KMP(D, N, lam, beta, L_KERNEL)
    peer_kmp = k.predict(s, s, mu, sigma)
    ours_kmp = lcns_kmp_predict(s, mu, sigma, s, l=L_KERNEL, lam=lam)
    far = -1e3 * np.ones(len(g))                       # g^T eta >= -1000: never active
    k = peer_mod.LC_NS_KMP(D, N, lam, beta, L_KERNEL)
    k.add_constraints(g, far)
    peer_ns = k.predict_LCNS(s, xi, s_hat[0], s, mu, sigma)
    ours_ns = lcns_kmp_predict(s, mu, sigma, s, l=L_KERNEL, lam=lam, beta=beta, xi=xi[None],
                               s_xi=s_hat)
    return {"lam": lam, "beta": beta, "kmp_rel": rel_err(ours_kmp, peer_kmp),
            "null_space_inactive_rows_rel": rel_err(ours_ns, peer_ns)}


def state_reference(seed: int):
    """The 6D pose reference of the episodes, indexed by a 2-D state instead of time: the
    states s_n = (t_n, 0.5 sin(0.6 t_n)) follow a planar path with the time grid's
    spacing."""
    P = pose_reference(seed)
    t = P["s"]
    P["s"] = np.column_stack([t, 0.5 * np.sin(0.6 * t)])
    return P


def bench_state_stepper(peer_mod, args, res, h: int = 25):
    from kgrl_drake.kmp import RecedingHorizonStepper

    P = state_reference(args.seed)
    s, mu, sigma, g, c = P["s"], P["mu"], P["sigma"], P["g"], P["c"]
    t0 = time.perf_counter()
    st_as = RecedingHorizonStepper(s, mu, sigma, horizon=h, l=L_KERNEL, lam=LAM, beta=BETA,
                                   G=g, c=c, solver="active-set")
    build_s = time.perf_counter() - t0
    st_osqp = st_as.with_solver("osqp")
    print(f"[bench kmp] state-driven stepper I=2 h={h}: calibrating sigma_xi", flush=True)
    sig, calib_frac = calibrate_sigma(st_as, args.seed)
    print(f"[bench kmp] state-driven h={h}: sigma_xi={sig:.3g} ({calib_frac:.0%} active); "
          f"timing {args.episodes} episode(s)", flush=True)

    def episodes(stepper):
        times, cmds, xis, ns, active, solved, cpu = [], [], [], [], [], [], []
        for e in range(args.episodes):
            rng = np.random.default_rng(args.seed + e)
            prev = None
            for n in range(len(s)):
                x = s[n] + rng.normal(scale=0.004, size=2)     # a state near the path
                xi = rng.normal(scale=sig, size=6)
                c0 = time.thread_time()
                t0 = time.perf_counter()
                r = stepper.step_at(x, xi, warm_start=prev)
                times.append(time.perf_counter() - t0)
                cpu.append(time.thread_time() - c0)
                prev = r
                cmds.append(r.command)
                xis.append(xi)
                ns.append(stepper.nearest(x))
                active.append(r.n_active)
                solved.append(r.solved)
        episodes.cpu = np.array(cpu)             # thread CPU time: wall minus preemption
        return (np.array(times), np.array(cmds), np.array(xis), np.array(ns),
                np.array(active), np.array(solved))

    times, cmds, xis, ns, active, solved = episodes(st_as)
    cpu = episodes.cpu
    t_osqp, cmds_osqp, _, _, _, solved_osqp = episodes(st_osqp)
    rng = np.random.default_rng(321)
    pick = sorted(rng.choice(len(times), size=min(args.peer_steps, len(times)),
                             replace=False).tolist())
    peer = peer_mod.LC_NS_KMP(6, h, LAM, BETA, L_KERNEL)
    peer.add_constraints(g, c)
    peer_t, peer_cmd = [], []
    for k in pick:
        idx = st_as.window_indices(int(ns[k]))
        sw = s[idx]
        t0 = time.perf_counter()
        out = peer.predict_LCNS(sw[:1], xis[k], sw[0], sw, mu[idx], sigma[idx])
        peer_t.append(time.perf_counter() - t0)
        peer_cmd.append(out[0])
    viol = max(float(max(0.0, -(g @ cmds[k] - c).min())) for k in range(len(cmds)))
    res[f"state{h}"] = {
        "problem": {"I": 2, "N": h, "O": 6, "F": 4, "reference_points": len(s),
                    "episodes": args.episodes, "sigma_xi": sig,
                    "calibration_active_fraction": calib_frac,
                    "steps_compared_with_peer": len(pick)},
        "active_fraction": float(np.mean(active > 0)),
        "all_solved": bool(solved.all()),
        "ours_stepper_active_set": stats_ms(times),
        "ours_stepper_active_set_thread_cpu": stats_ms(cpu),
        "ours_stepper_osqp": stats_ms(t_osqp),
        "osqp_unsolved_steps": int((~solved_osqp).sum()),
        "osqp_vs_active_set_rel_where_solved": rel_err(cmds[solved_osqp],
                                                       cmds_osqp[solved_osqp])
        if solved_osqp.any() else None,
        "peer": stats_ms(peer_t),
        "agreement_rel": rel_err(cmds[pick], np.array(peer_cmd)),
        "max_violation": viol,
        "build_s": build_s,
    }


# ---- timing helpers --------------------------------------------------------------------
def stats_ms(samples):
    a = np.asarray(samples, float) * 1e3
    return {"median_ms": float(np.median(a)), "p99_ms": float(np.percentile(a, 99)),
            "mean_ms": float(a.mean()), "n": int(a.size)}


def timed(fn, repeats):
    out, times = None, []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return out, times


def rel_err(ours, peer):
    ours, peer = np.asarray(ours, float), np.asarray(peer, float)
    return float(np.abs(ours - peer).max() / max(np.abs(peer).max(), 1e-300))


# ---- the measurements ------------------------------------------------------------------
def bench_full(peer_mod, args, res):
    from kgrl_drake.kmp import LcNsKmp, lcns_kmp_predict

    P = full_problem(args.seed)
    s, mu, sigma, g, c, xi = P["s"], P["mu"], P["sigma"], P["g"], P["c"], P["xi"]
    N = len(s)

    def peer_call():
        k = peer_mod.LC_NS_KMP(2, N, LAM, BETA, L_KERNEL)
        k.add_constraints(g, c)
        return k.predict_LCNS(s[:, None], xi, np.array([T_XI]), s[:, None], mu, sigma)

    def ours_call():
        return lcns_kmp_predict(s, mu, sigma, s, l=L_KERNEL, lam=LAM, beta=BETA, G=g, c=c,
                                xi=xi[None], s_xi=[T_XI])

    peer_out, peer_t = timed(peer_call, max(1, min(args.repeats, 3)))
    entry = {"problem": {"N": N, "O": 2, "F": 2, "xi": xi.tolist(), "s_xi": T_XI},
             "peer": stats_ms(peer_t),
             "max_violation_peer": float(max(0.0, -(peer_out @ g.T - c).min())),
             "errors": {}}
    res["full"] = entry
    try:
        ours_out, ours_t = timed(ours_call, args.repeats)
        entry["ours_functional_osqp"] = stats_ms(ours_t)
        entry["agreement_rel"] = rel_err(ours_out, peer_out)
        entry["max_violation_ours"] = float(max(0.0, -(ours_out @ g.T - c).min()))
        entry["speedup"] = entry["peer"]["median_ms"] / entry["ours_functional_osqp"]["median_ms"]
    except Exception as err:                  # recorded and shown as a failed target
        entry["errors"]["ours_functional_osqp"] = f"{type(err).__name__}: {err}"
        entry["ours_functional_osqp"] = None
    try:
        model = LcNsKmp(s, mu, sigma, l=L_KERNEL, lam=LAM, beta=BETA, G=g, c=c,
                        solver="active-set")
        model.predict(s, xi=0.5 * xi[None], s_xi=[T_XI])      # build the fit once
        cls_out, cls_t = timed(lambda: model.predict(s, xi=xi[None], s_xi=[T_XI]),
                               args.repeats)
        entry["ours_class_active_set_repredict"] = stats_ms(cls_t)
        entry["agreement_rel_class"] = rel_err(cls_out, peer_out)
        entry["problem"]["n_active"] = int(np.count_nonzero(model.alpha_))
    except Exception as err:
        entry["errors"]["ours_class_active_set_repredict"] = f"{type(err).__name__}: {err}"
        entry["ours_class_active_set_repredict"] = None


def active_fraction(stepper, sig, seed, stride=1):
    rng = np.random.default_rng(10_000 + seed)
    act = []
    for n in range(stepper.n_steps):
        xi = rng.normal(scale=sig, size=6)
        if n % stride:
            continue
        r = stepper.step(n, xi)
        act.append(r.n_active > 0)
    return float(np.mean(act))


def calibrate_sigma(stepper, seed):
    """Smallest sigma (to a factor 10^(1/4)) with a constraint active in >= 35 % of the
    steps of a calibration episode (a margin over the 30 % asked for). xi acts through
    Sigma (Eq. 15), so the scale that reaches the constraints grows as the
    demonstrations' covariance shrinks: a decade grid first (every 4th step), then
    quarter decades below the first decade that passes."""
    want = ACTIVE_TARGET + 0.05
    hi = None
    for k in range(-2, 7):
        if active_fraction(stepper, 10.0 ** k, seed, stride=4) >= want:
            hi = k
            break
    if hi is None:
        print(f"kgrl bench kmp: error: no sigma up to 1e6 makes constraints active in "
              f"{ACTIVE_TARGET:.0%} of the steps", file=sys.stderr)
        raise SystemExit(2)
    for k in (hi - 0.75, hi - 0.5, hi - 0.25, hi):
        frac = active_fraction(stepper, 10.0 ** k, seed)
        if frac >= want:
            return float(10.0 ** k), frac
    return float(10.0 ** hi), frac


def run_episodes(stepper, sigma_xi, episodes, seed, warm=True):
    """Per-step times, commands, xis and active counts over ``episodes`` episodes."""
    times, cmds, xis, active, solved, cpu = [], [], [], [], [], []
    for e in range(episodes):
        rng = np.random.default_rng(seed + e)
        prev = None
        for n in range(stepper.n_steps):
            xi = rng.normal(scale=sigma_xi, size=6)
            c0 = time.thread_time()
            t0 = time.perf_counter()
            r = stepper.step(n, xi, warm_start=prev if warm else None)
            times.append(time.perf_counter() - t0)
            cpu.append(time.thread_time() - c0)
            prev = r.alpha
            cmds.append(r.command)
            xis.append(xi)
            active.append(r.n_active)
            solved.append(r.solved)
    run_episodes.last_cpu = np.array(cpu)      # thread CPU time: wall minus preemption
    return (np.array(times), np.array(cmds), np.array(xis), np.array(active),
            np.array(solved))


def bench_windows(peer_mod, args, res):
    from kgrl_drake.kmp import RecedingHorizonStepper, lcns_kmp_predict

    P = pose_reference(args.seed)
    s, mu, sigma, g, c = P["s"], P["mu"], P["sigma"], P["g"], P["c"]
    n_steps = len(s)
    for h in (25, 50):
        t0 = time.perf_counter()
        st_as = RecedingHorizonStepper(s, mu, sigma, horizon=h, l=L_KERNEL, lam=LAM,
                                       beta=BETA, G=g, c=c, solver="active-set")
        build_as = time.perf_counter() - t0
        t0 = time.perf_counter()
        st_osqp = RecedingHorizonStepper(s, mu, sigma, horizon=h, l=L_KERNEL, lam=LAM,
                                         beta=BETA, G=g, c=c, solver="osqp")
        build_osqp = time.perf_counter() - t0
        print(f"[bench kmp] window/episode h={h}: calibrating sigma_xi", flush=True)
        sig, calib_frac = calibrate_sigma(st_as, args.seed)
        print(f"[bench kmp] h={h}: sigma_xi={sig:.3g} ({calib_frac:.0%} active); timing "
              f"{args.episodes} episode(s)", flush=True)
        times, cmds, xis, active, solved = run_episodes(st_as, sig, args.episodes, args.seed)
        cpu = run_episodes.last_cpu
        t_osqp, cmds_osqp, _, _, solved_osqp = run_episodes(st_osqp, sig, args.episodes,
                                                            args.seed)
        cpu_osqp = run_episodes.last_cpu
        # -- the peer on a spread of full windows of the first episode, and agreement.
        full_idx = np.arange(n_steps - h + 1)
        rng = np.random.default_rng(123 + h)
        act_idx = [i for i in full_idx if active[i] > 0]
        pick = sorted(set(rng.choice(full_idx, size=min(args.peer_steps // 2, len(full_idx)),
                                     replace=False).tolist()) |
                      set(rng.choice(act_idx, size=min(args.peer_steps - args.peer_steps // 2,
                                                       len(act_idx)),
                                     replace=False).tolist() if act_idx else []))
        peer_t, peer_cmd, ours_cmd, oneshot_t, oneshot_cmd = [], [], [], [], []
        oneshot_peer, oneshot_fail = [], []
        peer = peer_mod.LC_NS_KMP(6, h, LAM, BETA, L_KERNEL)
        peer.add_constraints(g, c)
        for n in pick:
            w = slice(n, n + h)
            sw = s[w][:, None]
            t0 = time.perf_counter()
            out = peer.predict_LCNS(sw[:1], xis[n], sw[0], sw, mu[w], sigma[w])
            peer_t.append(time.perf_counter() - t0)
            peer_cmd.append(out[0])
            ours_cmd.append(cmds[n])
            t0 = time.perf_counter()
            try:
                one = lcns_kmp_predict(s[w], mu[w], sigma[w], s[w][:1], l=L_KERNEL, lam=LAM,
                                       beta=BETA, G=g, c=c, xi=xis[n][None], s_xi=s[w][:1])
            except Exception as err:          # recorded, not hidden: see the JSON
                oneshot_fail.append({"n": int(n), "error": f"{type(err).__name__}: {err}"})
                continue
            oneshot_t.append(time.perf_counter() - t0)
            oneshot_cmd.append(one[0])
            oneshot_peer.append(out[0])
        peer_cmd, ours_cmd = np.array(peer_cmd), np.array(ours_cmd)
        viol = float(max(0.0, -(cmds @ g.T - c).min()))
        active_steps = times[active > 0]
        res[f"window{h}"] = {
            "problem": {"N": h, "O": 6, "F": 4, "steps_compared": len(pick),
                        "active_steps_compared": int(sum(active[n] > 0 for n in pick))},
            "peer": stats_ms(peer_t),
            "ours_stepper_active_set": stats_ms(times[pick]),
            "ours_oneshot_functional_osqp": stats_ms(oneshot_t) if oneshot_t else None,
            "agreement_rel": rel_err(ours_cmd, peer_cmd),
            "agreement_rel_oneshot": rel_err(np.array(oneshot_cmd), np.array(oneshot_peer))
            if oneshot_cmd else None,
            "oneshot_failures": oneshot_fail,
        }
        res[f"episode{h}"] = {
            "problem": {"steps_per_episode": n_steps, "episodes": args.episodes, "horizon": h,
                        "sigma_xi": sig, "calibration_active_fraction": calib_frac},
            "active_fraction": float(np.mean(active > 0)),
            "mean_active_constraints": float(active.mean()),
            "all_solved": bool(solved.all()),
            "ours_stepper_active_set": stats_ms(times),
            "ours_stepper_active_set_active_steps": stats_ms(active_steps)
            if active_steps.size else None,
            "ours_stepper_active_set_thread_cpu": stats_ms(cpu),
            "ours_stepper_osqp": stats_ms(t_osqp),
            "ours_stepper_osqp_active_steps": stats_ms(t_osqp[active > 0])
            if active_steps.size else None,
            "ours_stepper_osqp_thread_cpu": stats_ms(cpu_osqp),
            # The OSQP stepper returns solved=False (the unmodulated fallback) where no
            # verified answer was found; compare it with the active set where it solved.
            "osqp_unsolved_steps": int((~solved_osqp).sum()),
            "max_violation_osqp": float(max(0.0, -(cmds_osqp @ g.T - c).min())),
            "osqp_vs_active_set_rel_where_solved": rel_err(cmds[solved_osqp],
                                                           cmds_osqp[solved_osqp])
            if solved_osqp.any() else None,
            "build_s": {"active_set": build_as, "osqp": build_osqp},
            "max_violation": viol,
        }


def table(res) -> str:
    rows = [("problem", "ours", "median ms", "p99 ms", "peer median ms", "peer p99 ms",
             "speedup", "agreement", "vs reference: ours / peer")]

    def row(name, key, ours, peer=None, agree=None):
        o = res[key].get(ours)
        if o is None:
            rows.append((name, ours, "error", "", "", "", "", "", ""))
            return
        p = res[key][peer] if peer else None
        a = res[key].get(agree) if agree else None
        rows.append((name, ours, f"{o['median_ms']:.4g}", f"{o['p99_ms']:.4g}",
                     f"{p['median_ms']:.4g}" if p else "", f"{p['p99_ms']:.4g}" if p else "",
                     f"{p['median_ms'] / o['median_ms']:.1f}x" if p else "",
                     f"{a:.1e}" if a is not None else "", ""))

    def solver_rows(name, e):
        """One row per solver of a family / vector entry, with both sides' distance to the
        extended-precision reference where it was computed."""
        r = e.get("reference")
        for solver in ("osqp", "active_set"):
            o = e.get(f"ours_{solver}")
            if o is None:
                rows.append((name, solver, "error", "", "", "", "", "", ""))
                continue
            vs_ref = (f"{r.get(f'ours_{solver}_rel', float('nan')):.1e} / "
                      f"{r['peer_rel']:.1e}") if r else ""
            rows.append((name, f"lcns_kmp_predict {solver}", f"{o['median_ms']:.4g}",
                         f"{o['p99_ms']:.4g}", f"{e['peer']['median_ms']:.4g}",
                         f"{e['peer']['p99_ms']:.4g}", f"{e[f'speedup_{solver}']:.1f}x",
                         f"{e[f'agreement_rel_{solver}']:.1e}", vs_ref))

    if "full" in res:
        row("full N=500 O=2 F=2", "full", "ours_functional_osqp", "peer", "agreement_rel")
        row("full N=500 (re-predict)", "full", "ours_class_active_set_repredict", "peer",
            "agreement_rel_class")
    for h in ((25, 50) if "window25" in res else ()):
        row(f"window N={h} O=6 F=4", f"window{h}", "ours_stepper_active_set", "peer",
            "agreement_rel")
        fails = len(res[f"window{h}"]["oneshot_failures"])
        row(f"window N={h} (one-shot{f', {fails} failed' if fails else ''})", f"window{h}",
            "ours_oneshot_functional_osqp", "peer", "agreement_rel_oneshot")
        e = res[f"episode{h}"]
        row(f"episode h={h}, {e['active_fraction']:.0%} active", f"episode{h}",
            "ours_stepper_active_set")
        if e["ours_stepper_active_set_active_steps"]:
            row(f"episode h={h}, active steps", f"episode{h}",
                "ours_stepper_active_set_active_steps")
        row(f"episode h={h}, thread CPU time", f"episode{h}",
            "ours_stepper_active_set_thread_cpu")
        row(f"episode h={h}, Drake OSQP", f"episode{h}", "ours_stepper_osqp")
        if e["ours_stepper_osqp_active_steps"]:
            row(f"episode h={h}, Drake OSQP, active steps", f"episode{h}",
                "ours_stepper_osqp_active_steps")
        row(f"episode h={h}, Drake OSQP, thread CPU time", f"episode{h}",
            "ours_stepper_osqp_thread_cpu")
    for e in res.get("vector", []):
        solver_rows(f"vector I=2 N={e['problem']['N']} [0,{e['problem']['span']:g}]^2", e)
    if "state25" in res:
        e = res["state25"]
        row(f"state-driven I=2 h=25 O=6 F=4, {e['active_fraction']:.0%} active", "state25",
            "ours_stepper_active_set", "peer", "agreement_rel")
        row("state-driven I=2 h=25, thread CPU time", "state25",
            "ours_stepper_active_set_thread_cpu")
        row("state-driven I=2 h=25, Drake OSQP", "state25", "ours_stepper_osqp")
    for e in res.get("families", []):
        solver_rows(f"family {e['family']} ({e.get('on_bound_fraction', 0):.0%} on a bound)", e)
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(r, widths)) for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def window_checks(res) -> dict:
    """The stepper targets of the window / episode problems."""
    e25, e50 = res["episode25"]["ours_stepper_active_set"], \
        res["episode50"]["ours_stepper_active_set"]
    o25 = res["episode25"]["ours_stepper_osqp"]
    act = min(res["episode25"]["active_fraction"], res["episode50"]["active_fraction"])
    return {
        "stepper N=25 median <= 0.25 ms": (e25["median_ms"],
                                           e25["median_ms"] <= TARGETS["stepper25_median_ms"]),
        "stepper N=25 p99 <= 1 ms": (e25["p99_ms"], e25["p99_ms"] <= TARGETS["stepper25_p99_ms"]),
        "OSQP stepper N=25 median <= 0.25 ms": (
            o25["median_ms"], o25["median_ms"] <= TARGETS["stepper25_median_ms"]),
        "OSQP stepper N=25 p99 <= 1 ms": (o25["p99_ms"],
                                          o25["p99_ms"] <= TARGETS["stepper25_p99_ms"]),
        "window N=50 <= 1 ms per step (median)": (
            e50["median_ms"], e50["median_ms"] <= TARGETS["stepper50_median_ms"]),
        "constraints active >= 30% of steps (h=25, h=50)": (act, act >= ACTIVE_TARGET),
    }


def reference_checks(label: str, every: str, entries) -> dict:
    """The extended-precision reference's checks over ``entries`` (families or vector
    spans, each with its ``reference`` from ``reference_diagnostics``): certified on every
    entry, ours within the agreement target of it, and the peer's distance to it (a target
    of the peer's, reported next to the agreement with the peer, which stays as measured).
    Empty when an entry has no reference (its error is reported and the agreement fails)."""
    nan = float("nan")
    refs = [e.get("reference") for e in entries]
    if any(r is None for r in refs):
        return {}
    cert = all(r["certified"] for r in refs)
    worst_ref = max(max(r.get("ours_osqp_rel", nan), r.get("ours_active_set_rel", nan))
                    for r in refs)
    peer_ref = max(r["peer_rel"] for r in refs)
    return {
        f"{label}: extended-precision reference certified (KKT) {every}": (
            float(sum(r["certified"] for r in refs)), cert),
        f"{label}: worst agreement of ours with the reference <= 1e-6 relative": (
            worst_ref, cert and worst_ref <= TARGETS["agreement_rel"]),
        f"{label}: worst agreement of the peer with the reference <= 1e-6 (peer)": (
            peer_ref, cert and peer_ref <= TARGETS["agreement_rel"]),
    }


def check_targets(res) -> dict:
    nan = float("nan")
    checks = {}
    if "full" in res:
        speedup = res["full"].get("speedup", nan)
        checks["full trajectory >= 10x faster"] = (speedup, speedup >= TARGETS["full_speedup"])
    if "window25" in res:
        agrees = [res["full"].get("agreement_rel") if "full" in res else 0.0,
                  res["window25"]["agreement_rel"], res["window50"]["agreement_rel"]]
        agree = nan if None in agrees else max(agrees)
        checks["agreement <= 1e-6 relative"] = (agree, agree <= TARGETS["agreement_rel"])
        checks.update(window_checks(res))
    vec = res.get("vector", [])
    if vec:
        ok = [e for e in vec if e.get("ours_osqp") is not None]
        full = len(ok) == len(vec)
        worst = min(e["speedup_osqp"] for e in ok) if full else nan
        agree_v = max(e["agreement_rel_osqp"] for e in ok) if full else nan
        viol = max(max(e["max_violation_osqp"], e.get("max_violation_active_set", 0.0))
                   for e in ok) if full else nan
        checks["vector I=2 N=200: agreement <= 1e-6 relative"] = (
            agree_v, agree_v <= TARGETS["agreement_rel"])
        checks["vector I=2 N=200: lcns_kmp_predict >= 10x faster"] = (
            worst, worst >= TARGETS["vector_speedup"])
        checks["vector I=2: max violation of our outputs <= 1e-7"] = (viol, viol <= 1e-7)
        if full:
            checks.update(reference_checks("vector I=2", "on every span", vec))
        conv = [e.get("conventions") for e in vec]
        worst_conv = max(max(v["kmp_rel"], v["null_space_inactive_rows_rel"]) for v in conv) \
            if all(conv) else nan
        checks["vector I=2: kernel / lambda / beta conventions match the peer (no QP) <= 1e-9"] = (
            worst_conv, worst_conv <= 1e-9)
    if "state25" in res:
        e = res["state25"]
        med, p99 = e["ours_stepper_active_set"]["median_ms"], e["ours_stepper_active_set"]["p99_ms"]
        checks["state-driven stepper I=2 h=25 median <= 0.25 ms"] = (
            med, med <= TARGETS["stepper25_median_ms"])
        checks["state-driven stepper I=2 h=25 p99 <= 1 ms"] = (
            p99, p99 <= TARGETS["stepper25_p99_ms"])
        checks["state-driven stepper agreement <= 1e-6 relative"] = (
            e["agreement_rel"], e["agreement_rel"] <= TARGETS["agreement_rel"])
        checks["state-driven stepper: max violation <= 1e-7, all solved"] = (
            e["max_violation"], e["max_violation"] <= 1e-7 and e["all_solved"])
    fams = res.get("families", [])
    if fams:
        ok = [e for e in fams if e.get("ours_osqp") is not None]
        worst = min((e["speedup_osqp"] for e in ok), default=nan) if len(ok) == len(fams) \
            else nan
        agree_f = max((e["agreement_rel_osqp"] for e in ok), default=nan) \
            if len(ok) == len(fams) else nan
        checks["families: worst lcns_kmp_predict speed ratio >= 30x"] = (
            worst, worst >= TARGETS["family_speedup"])
        checks["families: worst agreement <= 1e-6 relative"] = (
            agree_f, agree_f <= TARGETS["agreement_rel"])
        viol = max((max(e["max_violation_osqp"], e.get("max_violation_active_set", 0.0))
                    for e in ok), default=nan)
        checks["families: max violation of our outputs <= 1e-7"] = (viol, viol <= 1e-7)
        if len(ok) == len(fams):
            checks.update(reference_checks("families", "on every family", fams))
    return {k: {"value": float(v), "pass": bool(ok)} for k, (v, ok) in checks.items()}


def reference_line(name: str, r: dict) -> str:
    """One printed line of ``reference_diagnostics``: whose answer is off, and, where the
    libraries disagree, whether the peer's formulation or its solver is."""
    return (f"{name}: extended-precision reference "
            f"{'certified' if r['certified'] else 'NOT certified'} (support "
            f"{r['support_size']}, min alpha {r['min_alpha']:.3g}, min constraint value "
            f"{r['min_constraint_value']:.1e}); max rel. error: ours OSQP "
            f"{r.get('ours_osqp_rel', float('nan')):.1e}, ours active set "
            f"{r.get('ours_active_set_rel', float('nan')):.1e}, peer {r['peer_rel']:.1e}"
            + (f"; the peer's own float64 QP solved exactly: "
               f"{r['peer_formulation_solved_exactly_rel']:.1e} from the reference, "
               f"{r['peer_formulation_exact_vs_peer_rel']:.1e} from the peer"
               if "peer_formulation_solved_exactly_rel" in r else ""))


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.peer_threads is not None:
        # libgomp reads this when it loads, i.e. at the peer's import.
        os.environ["OMP_NUM_THREADS"] = str(args.peer_threads)
    from threadpoolctl import threadpool_info, threadpool_limits

    # numpy and scipy each bundle an OpenBLAS; threadpoolctl limits only loaded ones.
    import scipy.linalg  # noqa: F401

    import kgrl_drake.kmp  # noqa: F401
    peer_mod = import_peer()
    import importlib.metadata as md

    load_before = os.getloadavg()
    started = time.perf_counter()
    res: dict = {}
    with threadpool_limits(limits=args.blas_threads, user_api="blas"):
        pools = [{k: d.get(k) for k in ("internal_api", "num_threads", "filepath")}
                 for d in threadpool_info()]
        if "full" in args.problems:
            print("[bench kmp] full trajectory N=500", flush=True)
            bench_full(peer_mod, args, res)
        if "families" in args.problems:
            bench_families(peer_mod, args, res)
        if "windows" in args.problems:
            bench_windows(peer_mod, args, res)
        if "vector" in args.problems:
            bench_vector(peer_mod, args, res)
        if "state" in args.problems:
            bench_state_stepper(peer_mod, args, res)
    res["targets"] = check_targets(res)
    res["meta"] = {
        "command": "kgrl bench kmp " + " ".join(argv if argv is not None else sys.argv[1:]),
        "load_before": load_before, "load_after": os.getloadavg(),
        "wall_s": time.perf_counter() - started, "cpus": os.cpu_count(),
        "python": platform.python_version(), "numpy": np.__version__,
        "drake": md.version("drake"), "lc_ns_kmp": md.version("lc-ns-kmp"),
        "blas_threads_ours": args.blas_threads,
        "omp_num_threads_env": os.environ.get("OMP_NUM_THREADS"),
        "threadpools_during_run": pools,
        "quick": args.quick, "repeats": args.repeats, "episodes": args.episodes,
        "problems": list(args.problems),
        "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    print(table(res))
    print()
    for name, t in res["targets"].items():
        print(f"{'PASS' if t['pass'] else 'FAIL'}  {name}: {t['value']:.4g}")
    for key in [k for k in ("full", "window25", "window50") if k in res]:
        for what, msg in res[key].get("errors", {}).items():
            print(f"ERROR {key}/{what}: {msg}")
        for f in res[key].get("oneshot_failures", [])[:3]:
            print(f"ERROR {key}/one-shot at n={f['n']}: {f['error'][:160]}")
    def diagnostics(label, e):
        """An entry's errors, its reference line and, where the libraries disagree, both
        dual objectives."""
        for what, msg in e["errors"].items():
            print(f"ERROR {label}/{what}: {msg[:200]}")
        if "reference" in e:
            print(reference_line(label, e["reference"]))
        if "conventions" in e:
            v = e["conventions"]
            print(f"{label}: conventions without the QP (lambda={v['lam']:g}, "
                  f"beta={v['beta']:g}): vanilla KMP ours vs peer {v['kmp_rel']:.1e}, null "
                  f"space with inactive rows {v['null_space_inactive_rows_rel']:.1e}")
        if "dual_objective" in e:
            d = e["dual_objective"]
            print(f"{label}: agreement {e['agreement_rel_osqp']:.1e}; dual objective (Eq. 16, "
                  f"lower is better) ours {d['ours']:.10g}, peer {d['peer']:.10g} (its alpha "
                  f"fitted to {d['peer_alpha_fit_residual']:.1e})")

    for e in res.get("vector", []):
        diagnostics(f"vector [0,{e['problem']['span']:g}]^2", e)
    for e in res.get("families", []):
        diagnostics(f"family {e['family']}", e)
    for h in ((25, 50) if "episode25" in res else ()):
        e = res[f"episode{h}"]
        print(f"episode h={h}: sigma_xi={e['problem']['sigma_xi']:.3g}, active in "
              f"{e['active_fraction']:.0%} of {e['problem']['steps_per_episode'] * e['problem']['episodes']} "
              f"steps, all solved: {e['all_solved']}, max violation {e['max_violation']:.1e}; "
              f"Drake OSQP stepper: {e['osqp_unsolved_steps']} of "
              f"{e['problem']['steps_per_episode'] * e['problem']['episodes']} steps unsolved "
              f"(fallback), max violation {e['max_violation_osqp']:.1e}, elsewhere rel. diff "
              f"{e['osqp_vs_active_set_rel_where_solved'] or 0:.1e}")
    m = res["meta"]
    print(f"load average {m['load_before'][0]:.2f} before, {m['load_after'][0]:.2f} after; "
          f"{m['wall_s']:.0f} s")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.json, json.dumps(res, indent=2))
    print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
