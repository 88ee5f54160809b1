"""Cells of notebooks/01_lc_ns_kmp.ipynb: LC-NS-KMP's APIs and paper Fig. 2 (see generate.py)."""

CELLS = [
    ('md', '''# LC-NS-KMP: the functional API, the class API, the stepper and Fig. 2

Linearly constrained null-space kernelized movement primitives (Padalkar et al., RA-L 2025,
Sec. III-B/C), implemented in `kgrl_drake.kmp`. The derivation and its check are in
`docs/lc-ns-kmp.md`; the one correction to the paper is
A = (K + γΣ)⁻¹ with γ = λ + β in Eq. (15).

Prediction (Eq. 15): E[η(s*)] = k*Aμ + k*AΣGα + (β/γ)(k̂* − k*AK̂)K̲⁻¹ξ, with α ≥ 0 from the
dual QP (Eq. 16) that enforces gᵀη(sₙ) ≥ c at every reference point.'''),
    ('code', '''import time
import numpy as np
import matplotlib.pyplot as plt
from IPython.display import Image, display
from threadpoolctl import threadpool_limits
threadpool_limits(1, user_api="blas")   # small matrices: single-threaded BLAS is faster

from kgrl_drake.kmp import (ReferenceTrajectory, LcNsKmp, RecedingHorizonStepper,
                            lcns_kmp_predict)
from kgrl_drake.figures.fig2 import synthetic_demonstrations, rectangle_constraints, RECT'''),
    ('md', '''## Demonstrations → GMM → GMR reference
Six synthetic 2D time-driven demonstrations (s = t, η = [x, y]) that agree at the start and
the end and spread out around t ≈ 3 s. `ReferenceTrajectory.from_demonstrations` fits a
full-covariance GMM (scikit-learn EM) and evaluates GMR on a grid.'''),
    ('code', '''demos = synthetic_demonstrations(seed=0)
s_query = np.linspace(0.0, 5.0, 101)
ref = ReferenceTrajectory.from_demonstrations(demos, n_components=6, s_query=s_query)
s, mu, sigma = ref.s, ref.mu, ref.sigma
print(demos.n_demos, "demos x", demos.n_samples, "samples; reference:", s.shape, mu.shape, sigma.shape)'''),
    ('md', '''## Functional API: `lcns_kmp_predict`
One call, stable signature. `G` (N, F, O) or (F, O) shared by every point, `c` likewise:
gᵀη(sₙ) ≥ cₙ. Here the rectangle x ∈ [−2.3, 2.6], y ∈ [−1.1, 1.3] as four rows.
With `G` and `xi` both `None` it is vanilla KMP.'''),
    ('code', '''G, c = rectangle_constraints()
kmp = lcns_kmp_predict(s, mu, sigma, s, l=2.0, lam=1.0)                       # KMP
xi = np.array([[0.0, -60.0]])                                                 # push down at t = 3.2 s
ns = lcns_kmp_predict(s, mu, sigma, s, l=2.0, lam=1.0, beta=1.0, xi=xi, s_xi=[3.2])   # NS-KMP
lcns = lcns_kmp_predict(s, mu, sigma, s, l=2.0, lam=1.0, beta=1.0, G=G, c=c, xi=xi, s_xi=[3.2])
for name, traj in (("KMP", kmp), ("NS-KMP", ns), ("LC-NS-KMP", lcns)):
    print(f"{name:10s} min y = {traj[:, 1].min():+.4f}   (y_min = {RECT[2]})")
assert (lcns @ G.T - c).min() >= -1e-6   # the constraints hold at the reference points'''),
    ('code', r'''fig, ax = plt.subplots(figsize=(7, 3))
ax.plot(s, kmp[:, 1], "k--", label="KMP")
ax.plot(s, ns[:, 1], ":", label=r"NS-KMP, $\xi$ at 3.2 s")
ax.plot(s, lcns[:, 1], label=r"LC-NS-KMP, $\xi$ at 3.2 s")
ax.axhline(RECT[2], color="red", ls="--", label="y_min")
ax.set_xlabel("t [s]"); ax.set_ylabel("y"); ax.legend(fontsize=8)
display(fig); plt.close(fig)'''),
    ('md', '''## Class API: fit once, predict many times
`LcNsKmp` factorises K + γΣ and builds the dual QP once; each `predict` only changes the
QP's linear term. `solver` is `"osqp"` (Drake, the default), `"clarabel"` or
`"active-set"` (the exact solver of `kgrl_drake.kmp.active_set`). `alpha_` holds the
multipliers: the active constraints are where α > 0.'''),
    ('code', '''model = LcNsKmp(s, mu, sigma, l=2.0, lam=1.0, beta=1.0, G=G, c=c, solver="active-set")
for xi_y in (-20.0, -60.0, -100.0):
    out = model.predict(s, xi=[[0.0, xi_y]], s_xi=[3.2])
    active = np.flatnonzero(model.alpha_ > 0)
    print(f"xi_y={xi_y:+6.0f}: min y {out[:, 1].min():+.4f}, active rows (n*F+f): {active.tolist()}")'''),
    ('md', '''## The dual QP solver on its own
`solve_nnqp(Q, q)` solves min ½αᵀQα + qᵀα, α ≥ 0, exactly (Lawson–Hanson active set with
a KKT check; singular Q from opposite rows g and −g is fine). It agrees with Drake's OSQP
(`NonNegativeQp`), which stays the reference path.'''),
    ('code', '''from kgrl_drake.kmp.active_set import solve_nnqp, kkt_residual
from kgrl_drake.kmp import NonNegativeQp
# A dual of the LC-NS-KMP shape: Q = G^T M G with a box (rows g and -g: Q is singular).
rng = np.random.default_rng(1)
t = np.linspace(0.0, 1.0, 10)
K = np.exp(-2.0 * (t[:, None] - t[None, :]) ** 2)
M = K @ np.linalg.solve(K + 0.1 * np.eye(10), 0.1 * np.eye(10))     # K A Sigma
Gbar = np.kron(np.eye(10), np.array([[1.0, -1.0]]))                  # eta >= -1, -eta >= -1
Q = Gbar.T @ M @ Gbar
m = 2.0 * np.sin(3.0 * t)                                            # leaves the box
q = Gbar.T @ m - np.tile([-1.0, -1.0], 10)
alpha, active = solve_nnqp(Q, q)
alpha_osqp = NonNegativeQp(len(q), "osqp").solve(Q, q).alpha
print("active rows:", np.flatnonzero(active).tolist(), " KKT residual:", kkt_residual(Q, q, alpha))
print("constrained eta in [", (m + M @ Gbar @ alpha).min().round(9), ",", (m + M @ Gbar @ alpha).max().round(9), "]")
print("|Q (alpha - alpha_osqp)|_inf =", np.abs(Q @ (alpha - alpha_osqp)).max())'''),
    ('md', '''## Receding-horizon stepper (Algorithm 1, steps 8–12)
A window of h reference points from the current index, that window's constraints, ξ at sₙ,
and the command is the prediction at sₙ. Everything that does not depend on ξ is built in
the constructor; a step is a matrix-vector product, a QP (usually none active), and
another product.'''),
    ('code', '''stepper = RecedingHorizonStepper(s, mu, sigma, horizon=20, l=2.0, lam=1.0, beta=1.0,
                                 G=G, c=c, solver="active-set")
rng = np.random.default_rng(0)
commands, n_active, times, prev = [], [], [], None
for n in range(stepper.n_steps):
    t0 = time.perf_counter()
    res = stepper.step(n, rng.normal(scale=12.0, size=2), warm_start=prev)
    times.append(time.perf_counter() - t0)
    commands.append(res.command); n_active.append(res.n_active); prev = res.alpha
commands = np.array(commands)
print(f"steps: {len(commands)}, with an active constraint: {np.mean(np.array(n_active) > 0):.0%}, "
      f"median step {1e3 * np.median(times):.3f} ms")
assert (commands @ G.T - c).min() >= -1e-6'''),
    ('md', '''## Vector inputs: a state-driven KMP
KMP's input can be any vector. Here s = the position (x, y) and the output is the
demonstrated velocity, so the KMP is a velocity field over the plane (Demonstrations
with inputs (M, N, 2); GMR conditions the joint GMM on the 2-D input). The kernel is
exp(−l‖a − b‖²) (`l` may also be one value per input dimension). The constraint
|v_y| ≤ 80 % of the reference's peak holds at every reference state, also with a large
ξ; the stepper's state-driven step picks the reference state nearest to the current
position and solves on the window of its h nearest neighbours.'''),
    ('code', '''from kgrl_drake.kmp import Demonstrations
vel = demos.with_derivatives().eta[:, :, 2:]                       # d[x, y]/dt of each demo
field = Demonstrations(demos.eta, vel, names=("vx", "vy"), input_name=("x", "y"))
states = demos.eta.mean(axis=0)[::4]                               # reference states (50, 2)
ref2 = ReferenceTrajectory.from_demonstrations(field, n_components=6, s_query=states)
vmax = 0.8 * np.abs(ref2.mu[:, 1]).max()
G2, c2 = np.array([[0.0, -1.0], [0.0, 1.0]]), np.array([-vmax, -vmax])   # |vy| <= vmax
n_xi = 12
xi2 = ref2.mu[n_xi:n_xi + 1] + [[0.0, -3.0]]                       # push vy down at one state
kmp2 = lcns_kmp_predict(ref2.s, ref2.mu, ref2.sigma, ref2.s, l=2.0, lam=1.0)
lcns2 = lcns_kmp_predict(ref2.s, ref2.mu, ref2.sigma, ref2.s, l=2.0, lam=1.0, beta=1.0,
                         G=G2, c=c2, xi=xi2, s_xi=ref2.s[n_xi:n_xi + 1])
print("reference:", ref2.s.shape, ref2.mu.shape, f"|vy| <= {vmax:.3f}")
print(f"KMP max |vy| = {np.abs(kmp2[:, 1]).max():.4f}, "
      f"LC-NS-KMP max |vy| = {np.abs(lcns2[:, 1]).max():.4f}")
assert (lcns2 @ G2.T - c2).min() >= -1e-6       # the constraints hold at every reference state
stepper2 = RecedingHorizonStepper.from_reference(ref2, horizon=10, beta=1.0, G=G2, c=c2)
rng = np.random.default_rng(0)
prev, worst = None, np.inf
for x in states + 0.05 * rng.normal(size=states.shape):            # positions near the path
    n = stepper2.nearest(x)
    prev = stepper2.step_at(x, ref2.mu[n] + rng.normal(scale=3.0, size=2), warm_start=prev)
    worst = min(worst, (G2 @ prev.command - c2).min())
print(f"state-driven stepper: worst constraint residual over {len(states)} steps {worst:.1e}")
assert worst >= -1e-6'''),
    ('code', r'''fig, ax = plt.subplots(figsize=(6, 4))
for m in range(demos.n_demos):
    ax.plot(demos.eta[m, :, 0], demos.eta[m, :, 1], color="0.8", lw=0.8)
ax.quiver(ref2.s[:, 0], ref2.s[:, 1], kmp2[:, 0], kmp2[:, 1], color="k", alpha=0.5,
          angles="xy", scale=45, width=0.004, label="KMP")
ax.quiver(ref2.s[:, 0], ref2.s[:, 1], lcns2[:, 0], lcns2[:, 1], color="C1", angles="xy",
          scale=45, width=0.004, label=r"LC-NS-KMP, $|v_y| \leq v_{max}$, $\xi$ at one state")
ax.plot(*ref2.s[n_xi], "rx")
ax.set_xlabel("x"); ax.set_ylabel("y"); ax.legend(fontsize=8, loc="lower left")
display(fig); plt.close(fig)'''),
    ('md', '''## Paper Fig. 2
(A1) demonstrations and GMM; (A2) modulations by several ξ applied at t = 3.2 s inside
the constraint rectangle (dashed red); (A3) a random ξ at every step through the stepper:
the exploration follows the demonstrations' variance and stays inside the rectangle.
`make_fig2(out_dir)` writes the three PNGs (`make run` calls it).'''),
    ('code', '''from kgrl_drake.figures.fig2 import make_fig2
for path in make_fig2("fig2", seed=0):
    display(Image(filename=str(path)))'''),
]
