"""Paper Fig. 2: LC-NS-KMP properties on synthetic 2D time-driven demonstrations (Sec. III-C).

- (A1) the demonstrations and the learned GMM (ellipses: the components' x-y marginals at
  2 standard deviations) with the GMR mean;
- (A2) the modulations of the whole trajectory for several null-space actions xi applied at
  t = 3.2 s (LC-NS-KMP, Eq. 15/16, one xi at s_xi = 3.2), respecting a constraint rectangle
  (dashed red);
- (A3) a random xi ~ N(0, sigma_xi^2 I) at every step through the receding-horizon stepper
  (Algorithm 1 steps 8-12): the commands wander where the demonstrations vary and stay
  inside the rectangle.

The KMP input is s = t, the output eta = [x, y], kernel k = exp(-l (t_i - t_j)^2) with
l = 2 (as in the paper). The rectangle x_min <= x <= x_max, y_min <= y <= y_max is four
rows g^T eta >= c at every reference point:
g = [1, 0], [-1, 0], [0, 1], [0, -1] and c = [x_min, -x_max, y_min, -y_max].

Use :func:`compute_fig2` for the numbers (tests, notebooks) and :func:`make_fig2` for the
PNG files (``fig2_a1.png``, ``fig2_a2.png``, ``fig2_a3.png``).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

# Problem settings (the paper gives l = 2 and t_xi = 3.2 s; the rest is ours).
T_END = 5.0           # demonstrations span t in [0, T_END] s
N_DEMO_SAMPLES = 200  # samples per demonstration
N_DEMOS = 6
N_REF = 101           # GMR reference points (dt = 0.05 s)
L_KERNEL = 2.0
LAM = 1.0
BETA = 1.0
T_XI = 3.2            # where the (A2) null-space actions act
XI_RADIUS = 60.0      # |xi| of the (A2) fan of actions
A2_DIRECTIONS = 8
A3_HORIZON = 20       # stepper window (1 s)
A3_SIGMA_XI = 12.0    # std of the random xi in (A3)
A3_ROLLOUTS = 5
N_COMPONENTS = 6
# Constraint rectangle [x_min, x_max] x [y_min, y_max].
RECT = (-2.3, 2.6, -1.1, 1.3)


def rectangle_constraints(rect=RECT) -> tuple[np.ndarray, np.ndarray]:
    """Rows g (4, 2) and bounds c (4,) with g^T eta >= c for the box ``rect``."""
    x_min, x_max, y_min, y_max = rect
    g = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
    c = np.array([x_min, -x_max, y_min, -y_max])
    return g, c


def synthetic_demonstrations(seed: int = 0, n_demos: int = N_DEMOS,
                             n_samples: int = N_DEMO_SAMPLES, t_end: float = T_END):
    """2D time-driven demonstrations whose spread changes along time: tight at the start
    and the end, wide around t = 3 s (where Fig. 2's xi acts)."""
    from kgrl_drake.kmp import Demonstrations

    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, t_end, n_samples)
    x0 = 0.8 * (t - 0.5 * t_end) + 0.35 * np.sin(1.7 * t)
    y0 = 1.0 * np.sin(1.25 * t)
    bump_x = np.exp(-0.5 * ((t - 2.8) / 0.8) ** 2)
    bump_y = np.exp(-0.5 * ((t - 3.2) / 0.7) ** 2)
    eta = np.empty((n_demos, n_samples, 2))
    for m in range(n_demos):
        a, b = rng.normal(size=2)
        eta[m, :, 0] = x0 + 0.45 * a * bump_x + 0.01 * rng.normal(size=n_samples)
        eta[m, :, 1] = y0 + 0.35 * b * bump_y + 0.01 * rng.normal(size=n_samples)
    s = np.tile(t, (n_demos, 1))
    return Demonstrations(s, eta, names=("x", "y"))


@dataclass
class Fig2Data:
    """Everything Fig. 2 plots; trajectories are (N_REF, 2) at the reference inputs."""

    demos: object                    # Demonstrations
    gmm: object                      # GMM over [t, x, y]
    s: np.ndarray                    # (N,) reference inputs
    mu: np.ndarray                   # (N, 2) GMR means
    sigma: np.ndarray                # (N, 2, 2) GMR covariances
    G: np.ndarray                    # (4, 2) rectangle rows, shared by every point
    c: np.ndarray                    # (4,)
    rect: tuple
    lc_kmp: np.ndarray               # (N, 2) LC-NS-KMP with xi = 0 (no modulation)
    a2_xi: np.ndarray                # (K, 2) the actions of (A2)
    a2: np.ndarray                   # (K, N, 2) LC-NS-KMP with xi_k at t = T_XI
    a2_free: np.ndarray              # (K, N, 2) the same without constraints (NS-KMP)
    a3: np.ndarray                   # (R, N, 2) stepper commands with random xi
    a3_active_fraction: float        # steps with at least one active constraint
    a3_solved: bool                  # every stepper QP solved
    params: dict = field(default_factory=dict)


def compute_fig2(seed: int = 0, *, n_ref: int = N_REF, a3_rollouts: int = A3_ROLLOUTS,
                 solver: str = "osqp") -> Fig2Data:
    """Fit the GMM, run GMR, and compute the (A2) and (A3) trajectories.

    BLAS runs single-threaded here: the matrices are at most a few hundred wide, and on a
    shared 2-core machine OpenBLAS's threads made this 3x slower, not faster. (numpy and
    scipy each ship their own OpenBLAS; threadpoolctl only limits the libraries already
    loaded, hence the import first.)"""
    from threadpoolctl import threadpool_limits

    import kgrl_drake.kmp  # noqa: F401  (loads scipy's own OpenBLAS before limiting it)

    with threadpool_limits(limits=1, user_api="blas"):
        return _compute_fig2(seed, n_ref, a3_rollouts, solver)


def _compute_fig2(seed, n_ref, a3_rollouts, solver) -> Fig2Data:
    from kgrl_drake.kmp import LcNsKmp, RecedingHorizonStepper, fit_gmm, gmr

    demos = synthetic_demonstrations(seed)
    s_all, eta_all = demos.stacked()
    gmm = fit_gmm(s_all, eta_all, n_components=N_COMPONENTS, seed=seed)
    s = np.linspace(0.0, T_END, n_ref)
    mu, sigma = gmr(gmm, s)
    G, c = rectangle_constraints()

    # (A2): LC-NS-KMP over the whole reference, one xi at t = T_XI (Eq. 15/16).
    constrained = LcNsKmp(s, mu, sigma, l=L_KERNEL, lam=LAM, beta=BETA, G=G, c=c,
                          solver=solver)
    free = LcNsKmp(s, mu, sigma, l=L_KERNEL, lam=LAM, beta=BETA)
    angles = np.linspace(0.0, 2.0 * np.pi, A2_DIRECTIONS, endpoint=False)
    a2_xi = XI_RADIUS * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    a2 = np.stack([constrained.predict(s, xi=xi[None], s_xi=[T_XI]) for xi in a2_xi])
    a2_free = np.stack([free.predict(s, xi=xi[None], s_xi=[T_XI]) for xi in a2_xi])
    lc_kmp = constrained.predict(s, xi=np.zeros((1, 2)), s_xi=[T_XI])

    # (A3): Algorithm 1 with a random xi at every step.
    stepper = RecedingHorizonStepper(s, mu, sigma, horizon=A3_HORIZON, l=L_KERNEL, lam=LAM,
                                     beta=BETA, G=G, c=c, solver=solver)
    rng = np.random.default_rng(seed + 1)
    a3 = np.empty((a3_rollouts, n_ref, 2))
    active = 0
    solved = True
    for r in range(a3_rollouts):
        for n in range(n_ref):
            res = stepper.step(n, rng.normal(scale=A3_SIGMA_XI, size=2))
            a3[r, n] = res.command
            active += res.n_active > 0
            solved &= bool(res.solved)
    params = dict(l=L_KERNEL, lam=LAM, beta=BETA, t_xi=T_XI, xi_radius=XI_RADIUS,
                  horizon=A3_HORIZON, sigma_xi=A3_SIGMA_XI, n_components=N_COMPONENTS,
                  seed=seed)
    return Fig2Data(demos, gmm, s, mu, sigma, G, c, RECT, lc_kmp, a2_xi, a2, a2_free, a3,
                    active / (a3_rollouts * n_ref), solved, params)


def constraint_violation(traj: np.ndarray, G: np.ndarray, c: np.ndarray) -> float:
    """Largest violation max(0, c - g^T eta) over the points of ``traj`` (..., 2)."""
    vals = traj @ G.T - c
    return float(max(0.0, -vals.min()))


def _rect_patch(ax, rect):
    from matplotlib.patches import Rectangle

    x_min, x_max, y_min, y_max = rect
    ax.add_patch(Rectangle((x_min, y_min), x_max - x_min, y_max - y_min, fill=False,
                           ls="--", lw=1.5, ec="red", label="constraints"))


def _ellipse(ax, mean, cov, **kw):
    from matplotlib.patches import Ellipse

    vals, vecs = np.linalg.eigh(cov)
    angle = np.degrees(np.arctan2(vecs[1, 1], vecs[0, 1]))
    w, h = 2 * 2.0 * np.sqrt(np.maximum(vals[::-1], 0.0))
    ax.add_patch(Ellipse(mean, w, h, angle=angle, **kw))


def _finish(ax, rect, title):
    x_min, x_max, y_min, y_max = rect
    ax.set_xlim(x_min - 0.6, x_max + 0.6)
    ax.set_ylim(y_min - 0.6, y_max + 0.6)
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    ax.set_title(title)
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)


def plot_fig2(data: Fig2Data, out_dir) -> list[Path]:
    """Write ``fig2_a1.png``, ``fig2_a2.png``, ``fig2_a3.png`` into ``out_dir``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    i_xi = int(np.argmin(np.abs(data.s - T_XI)))

    # (A1) demonstrations and GMM.
    fig, ax = plt.subplots(figsize=(6, 4.5))
    for m in range(data.demos.n_demos):
        ax.plot(data.demos.eta[m, :, 0], data.demos.eta[m, :, 1], color="0.55", lw=0.8,
                label="demonstrations" if m == 0 else None)
    for k in range(data.gmm.n_components):
        _ellipse(ax, data.gmm.means[k, 1:], data.gmm.covariances[k, 1:, 1:], fc="tab:blue",
                 ec="tab:blue", alpha=0.25, label="GMM (2 std)" if k == 0 else None)
    ax.plot(data.mu[:, 0], data.mu[:, 1], color="k", lw=1.8, label="GMR mean")
    _finish(ax, data.rect, "(A1) demonstrations and GMM")
    ax.legend(loc="lower right", fontsize=8)
    paths.append(_save(fig, out / "fig2_a1.png"))

    # (A2) modulations at t = 3.2 s.
    fig, ax = plt.subplots(figsize=(6, 4.5))
    _rect_patch(ax, data.rect)
    cmap = plt.get_cmap("viridis")
    for k, traj in enumerate(data.a2):
        col = cmap(k / max(1, len(data.a2) - 1))
        ax.plot(data.a2_free[k, :, 0], data.a2_free[k, :, 1], color=col, lw=0.7, ls=":",
                label="unconstrained (NS-KMP)" if k == 0 else None)
        ax.plot(traj[:, 0], traj[:, 1], color=col, lw=1.4,
                label=r"LC-NS-KMP, $\xi$ at t=3.2 s" if k == 0 else None)
        ax.plot(*traj[i_xi], "o", color=col, ms=3)
    ax.plot(data.lc_kmp[:, 0], data.lc_kmp[:, 1], color="k", lw=1.8, label=r"$\xi = 0$")
    _finish(ax, data.rect, r"(A2) modulations by $\xi$ at t = 3.2 s")
    ax.legend(loc="upper right", fontsize=8)
    paths.append(_save(fig, out / "fig2_a2.png"))

    # (A3) random xi at every step (stepper): the x-y path, and x(t), y(t) against the
    # GMR mean +- 2 std, which shows that the exploration follows the demonstrations' spread.
    fig = plt.figure(figsize=(11, 4.5))
    ax = fig.add_subplot(1, 2, 1)
    _rect_patch(ax, data.rect)
    for r, traj in enumerate(data.a3):
        ax.plot(traj[:, 0], traj[:, 1], lw=0.8, alpha=0.8,
                label=r"random $\xi$ per step" if r == 0 else None)
    ax.plot(data.mu[:, 0], data.mu[:, 1], color="k", lw=1.2, ls="--", label="GMR mean")
    _finish(ax, data.rect, r"(A3) random $\xi$ at every step (receding horizon)")
    ax.legend(loc="upper right", fontsize=8)
    bounds = ((data.rect[0], data.rect[1]), (data.rect[2], data.rect[3]))
    for k, name in enumerate(("x", "y")):
        axk = fig.add_subplot(2, 2, 2 * (k + 1))
        sd = np.sqrt(data.sigma[:, k, k])
        axk.fill_between(data.s, data.mu[:, k] - 2 * sd, data.mu[:, k] + 2 * sd,
                         color="0.85", label=r"GMR $\pm$2 std")
        for traj in data.a3:
            axk.plot(data.s, traj[:, k], lw=0.8, alpha=0.8)
        axk.plot(data.s, data.mu[:, k], color="k", lw=1.0, ls="--")
        for b in bounds[k]:
            axk.axhline(b, color="red", ls="--", lw=1.2)
        axk.axvline(T_XI, color="0.6", lw=0.6)
        axk.set_ylabel(name)
        if k == 1:
            axk.set_xlabel("t [s]")
        axk.grid(alpha=0.3)
    paths.append(_save(fig, out / "fig2_a3.png"))
    return paths


def _save(fig, path: Path) -> Path:
    from kgrl_drake.rl.plot import save_png

    fig.tight_layout()
    return save_png(fig, path, dpi=110)


def make_fig2(out_dir, seed: int = 0) -> list[Path]:
    """Compute and save Fig. 2 (A1-A3) as PNGs in ``out_dir``; returns the paths."""
    return plot_fig2(compute_fig2(seed), out_dir)
