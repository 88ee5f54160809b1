"""Exploration envelope along the trajectory (the paper's Fig. 4, for both tasks).

For each output, the KGRL mean (the command at a = 0) with the band the command can reach
at |a_j| = 1 (``reach_minus`` .. ``reach_plus``, output j alone), beside the GMR mean ± one
standard deviation of the demonstrations. KGRL explores in proportion to the
demonstrations' variance: the reach band is wide where the demonstrations disagree and
collapses where they agree, and the constraints cap it.

    from kgrl_drake.figures.exploration import make_fig4
    make_fig4("out/fig4")   # fig4_narrow_passage.png, fig4_bnc.png
"""
from __future__ import annotations

from pathlib import Path

import numpy as np


def narrow_passage_envelope(models) -> dict[str, np.ndarray]:
    """The reach of a = ±1 per output of the narrow passage's KGRL wiring
    (ξ_n = μ_n + xi_scale·a into the receding-horizon stepper), and the GMR std."""
    ref, stepper, scale = models.reference, models.stepper, float(models.xi_scale)
    N, O = ref.mu.shape
    mean = np.array([stepper.step(n, ref.mu[n]).command[:O] for n in range(N)])
    plus, minus = np.zeros((N, O)), np.zeros((N, O))
    for n in range(N):
        for j in range(O):
            e = np.zeros(O)
            e[j] = scale
            plus[n, j] = stepper.step(n, ref.mu[n] + e).command[j] - mean[n, j]
            minus[n, j] = stepper.step(n, ref.mu[n] - e).command[j] - mean[n, j]
    sigma = np.sqrt(np.maximum(np.einsum("njj->nj", ref.sigma), 0.0))
    return {"s": ref.s.copy(), "mean": mean, "reach_plus": plus, "reach_minus": minus,
            "sigma": sigma, "mu": ref.mu.copy()}


def plot_envelope(envelope: dict[str, np.ndarray], names, units, scales, path, title: str) -> Path:
    """One panel per output: the GMR mean ± std and the KGRL mean with its reach band.
    ``scales`` convert each output to the plotted ``units`` (e.g. 1e3 for m -> mm)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from kgrl_drake.rl.plot import save_png

    s = envelope["s"]
    n = len(names)
    ncols = min(3, n)
    nrows = int(np.ceil(n / ncols))
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.6 * ncols, 3.0 * nrows), squeeze=False)
    mu = envelope.get("mu", envelope["mean"])
    for j, ax in enumerate(axes.flat[:n]):
        k = scales[j]
        m, sd = mu[:, j] * k, envelope["sigma"][:, j] * k
        ax.fill_between(s, m - sd, m + sd, color="tab:blue", alpha=0.2, lw=0,
                        label="demonstrations: GMR mean ± std")
        c = envelope["mean"][:, j] * k
        ax.fill_between(s, c + envelope["reach_minus"][:, j] * k, c + envelope["reach_plus"][:, j] * k,
                        color="tab:green", alpha=0.35, lw=0, label="KGRL reach at |a| = 1")
        ax.plot(s, c, color="tab:green", lw=1.5, label="KGRL mean (a = 0)")
        ax.set_xlabel("s = t (s)")
        ax.set_ylabel(f"{names[j]} ({units[j]})")
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[n:]:
        ax.set_visible(False)
    axes.flat[0].legend(loc="best", fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    return save_png(fig, path, dpi=110)


def make_fig4(out_dir: str | Path) -> list[Path]:
    """Write ``fig4_narrow_passage.png`` and ``fig4_bnc.png`` into ``out_dir``."""
    import math

    from kgrl_drake.tasks.bnc import load_scenario
    from kgrl_drake.tasks.bnc.kgrl import exploration_envelope, fit_from_scenario
    from kgrl_drake.tasks.narrow_passage.builder import fit_models

    out_dir = Path(out_dir)
    paths = [plot_envelope(narrow_passage_envelope(fit_models()), ["x", "y"], ["-", "-"],
                           [1.0, 1.0], out_dir / "fig4_narrow_passage.png",
                           "Narrow passage: KGRL's reach follows the demonstrations' spread "
                           "(and stops at x = 0.6)")]
    bnc = exploration_envelope(fit_from_scenario(load_scenario()))
    deg = 180.0 / math.pi
    paths.append(plot_envelope(bnc, ["x", "y", "z", "a_z", "a_y", "a_x"],
                               ["mm", "mm", "mm", "deg", "deg", "deg"],
                               [1e3, 1e3, 1e3, deg, deg, deg], out_dir / "fig4_bnc.png",
                               "BNC: reach of a = ±1 vs the demonstrations' spread "
                               "(|x|, |y| <= 2 mm, Eq. 21)"))
    return paths
