"""KGRL's learning-from-demonstration part on the BNC task (paper §IV-B, Eq. 17 and 21).

    demonstrations (5 x 400 samples of p = [x y z a_z a_y a_x], each in its last frame)
      -> GMM/GMR reference {s_n, mu_n, Sigma_n} on the policy grid s_n = n * period (s = t)
      -> RecedingHorizonStepper (Algorithm 1) with the Eq. 21 box |x|, |y| <= xy_limit
         (or, with ``constraints.source: learned``, bounds learned from the demonstrations)
      -> the null-space action xi_n = mu_n + diag(xi_scale) a, a in [-1, 1]^6 (Eq. 17)

The KMP works in normalised outputs eta / output_unit (1 mm for x, y, z; 1 rad for the
angles): the kernel's prior amplitude is one unit per output, so a positional covariance of
(1 mm)² weighs like the kernel and (0.01 mm)² does not. (In metres every demonstrated
covariance, ~1e-6 m², is negligible against the unit kernel and the null space vanishes
on every output; the angles, whose mean reaches −90°, stay in radians so that the KMP's
zero-mean prior does not shrink the turn.) The GMM is fitted in mm and degrees, where EM's
covariance floor (1e-6) is negligible on every output, and its GMR moments are converted.

``xi_scale`` is one fixed number per output, in the output's units (m, rad). The command's
deviation at point n is then (beta/gamma)(k̂* − k* A K̂) diag(xi_scale) a: its size follows
the demonstrations' covariance at n (large where they vary, ~0 where they agree), capped
by the Eq. 21 box on x, y. ``exploration_envelope`` measures that reach, the paper's
Fig. 4 for this task.

The "LfD alone" baseline is the paper's *vanilla* KMP learned from the same
demonstrations (no constraints, no null space: (K + lam Sigma)^-1), ``kmp_mean``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from kgrl_drake.kmp import Demonstrations, RecedingHorizonStepper, ReferenceTrajectory, lcns_kmp_predict
from kgrl_drake.kmp.constraints import demonstration_envelope
from kgrl_drake.tasks.bnc.scenario import BncScenario, KgrlSettings

#: Units of the GMM fit: mm and degrees keep every output's spread well above EM's floor.
FIT_UNIT = np.array([1e-3, 1e-3, 1e-3, math.pi / 180.0, math.pi / 180.0, math.pi / 180.0])


def box_constraints(n_points: int, xy_limit: float):
    """Eq. 21: g = ±e_x, ±e_y (6D, zero on z and the angles), c = −xy_limit, every point."""
    g = np.zeros((4, 6))
    g[0, 0], g[1, 0], g[2, 1], g[3, 1] = 1.0, -1.0, 1.0, -1.0
    return np.tile(g[None], (n_points, 1, 1)), np.full((n_points, 4), -float(xy_limit))


@dataclass(frozen=True)
class BncKgrlModels:
    """Everything learned from the demonstrations.

    ``reference`` and ``stepper`` work in normalised outputs (eta / ``unit``);
    ``mean_command`` (N, 6): the KGRL mean, the command at a = 0 (xi_n = mu_n), in m, rad;
    ``kmp_mean`` (N, 6): the vanilla KMP (the "LfD alone" baseline), in m, rad;
    ``xi_scale`` (6,): xi_n = mu_n + diag(xi_scale) a, in m, rad.
    """

    demonstrations: Demonstrations
    reference: ReferenceTrajectory
    stepper: RecedingHorizonStepper
    settings: KgrlSettings
    mean_command: np.ndarray
    kmp_mean: np.ndarray

    @property
    def n_steps(self) -> int:
        return self.reference.n_points

    @property
    def period(self) -> float:
        return float(self.settings.policy_period)

    @property
    def xi_scale(self) -> np.ndarray:
        return np.asarray(self.settings.xi_scale, dtype=float)

    @property
    def unit(self) -> np.ndarray:
        return np.asarray(self.settings.output_unit, dtype=float)

    def xi(self, n: int, action) -> np.ndarray:
        """xi_n = mu_n + diag(xi_scale) a (Eq. 17's null-space action), normalised."""
        n = min(int(n), self.n_steps - 1)
        return self.reference.mu[n] + self.xi_scale / self.unit * np.asarray(action, float)

    def command(self, n: int, action) -> np.ndarray:
        """The KGRL command (m, rad) at s_n for action a."""
        return self.stepper.step(min(int(n), self.n_steps - 1), self.xi(n, action)).command * self.unit


def kgrl_constraints(settings: KgrlSettings, demonstrations: Demonstrations,
                     ref: ReferenceTrajectory, unit: np.ndarray):
    """(G, c) for the stepper, which works in normalised outputs eta / ``unit``: the Eq. 21
    box (``constraints.source: manual``), or the bounds learned from ``demonstrations``
    (m, rad) at the points of ``ref`` (normalised). The learned rows are built in SI units,
    g^T p >= c, and mapped to g'^T eta >= c with g' = unit * g (p = unit * eta)."""
    if not settings.constraints.learned:
        G, c = box_constraints(ref.n_points, 1.0)
        return G, c * (settings.xy_limit / unit[[0, 0, 1, 1]])  # |x| <= xy_limit in units of x
    in_si = ReferenceTrajectory(ref.s, ref.mu * unit, ref.sigma * unit[:, None] * unit[None, :])
    G, c = settings.constraints.learn(demonstrations, in_si, path="bnc.kgrl.constraints")
    return G * unit[None, None, :], c


def learned_xy_box(models: BncKgrlModels) -> dict:
    """The XY box extracted from the demonstrations next to the paper's Eq. 21 box (mm).

    The demonstrations' envelope (:func:`kgrl_drake.kmp.constraints.demonstration_envelope`:
    each demonstration interpolated at the policy grid s_n, counted within its own
    duration) on x and y: ``x_mm``/``y_mm`` the smallest and largest bound over the whole
    trajectory, ``start_*``/``end_*`` the box at the first and last reference point,
    ``width_*_mm`` the per-point width (min, median, max), ``inside_paper_box`` the share
    of points whose learned box lies inside +-xy_limit, ``mean_margin_mm`` the margin the
    GMR mean needs to lie inside the envelope at every point; ``paper_mm`` = xy_limit.
    """
    demos, ref = models.demonstrations, models.reference
    lo, hi, _ = demonstration_envelope(demos, ref.s)
    mu = ref.mu * models.unit
    limit = float(models.settings.xy_limit)
    out = {"paper_mm": 1e3 * limit, "points": int(ref.n_points)}
    inside = np.ones(ref.n_points, dtype=bool)
    need = 0.0
    for j, name in enumerate(("x", "y")):
        out[f"{name}_mm"] = [1e3 * float(lo[:, j].min()), 1e3 * float(hi[:, j].max())]
        out[f"start_{name}_mm"] = [1e3 * float(lo[0, j]), 1e3 * float(hi[0, j])]
        out[f"end_{name}_mm"] = [1e3 * float(lo[-1, j]), 1e3 * float(hi[-1, j])]
        width = 1e3 * (hi[:, j] - lo[:, j])
        out[f"width_{name}_mm"] = [float(width.min()), float(np.median(width)), float(width.max())]
        inside &= (lo[:, j] >= -limit) & (hi[:, j] <= limit)
        need = max(need, float(np.maximum(lo[:, j] - mu[:, j], mu[:, j] - hi[:, j]).max()))
    out["inside_paper_box"] = float(inside.mean())
    out["mean_margin_mm"] = 1e3 * max(need, 0.0)
    return out


def fit_bnc_kgrl(settings: KgrlSettings, demonstrations: Demonstrations) -> BncKgrlModels:
    """Demonstrations -> GMR on the policy grid -> the stepper with the Eq. 21 box (or the
    learned constraints, :func:`kgrl_constraints`)."""
    from threadpoolctl import threadpool_limits

    period = float(settings.policy_period)
    unit = np.asarray(settings.output_unit, dtype=float)
    t_end = float(np.mean(demonstrations.s[:, -1]))
    grid = np.arange(0.0, t_end + 1e-9, period)
    in_fit_units = Demonstrations(demonstrations.s, demonstrations.eta / FIT_UNIT,
                                  demonstrations.names, demonstrations.input_name)
    with threadpool_limits(1):  # small matrices: BLAS threads only oversubscribe the cores
        fit = ReferenceTrajectory.from_demonstrations(
            in_fit_units, n_components=settings.n_components, s_query=grid,
            seed=int(settings.demonstrations.seed))
        d = FIT_UNIT / unit  # fit units -> KMP units
        ref = ReferenceTrajectory(fit.s, fit.mu * d, fit.sigma * d[:, None] * d[None, :])
        G, c = kgrl_constraints(settings, demonstrations, ref, unit)
        kw = dict(l=float(settings.l), lam=float(settings.lam))
        stepper = RecedingHorizonStepper(ref.s, ref.mu, ref.sigma, horizon=int(settings.horizon),
                                         beta=float(settings.beta), G=G, c=c,
                                         solver=settings.solver, **kw)
        mean_cmd = np.array([stepper.step(n, ref.mu[n]).command for n in range(ref.n_points)])
        kmp_mean = np.asarray(lcns_kmp_predict(ref.s, ref.mu, ref.sigma, ref.s, **kw))
    return BncKgrlModels(demonstrations, ref, stepper, settings, mean_cmd * unit, kmp_mean * unit)


def exploration_envelope(models: BncKgrlModels) -> dict[str, np.ndarray]:
    """The reach of a = ±1 per output along the trajectory (paper Fig. 4), beside the GMR
    standard deviation: ``reach_plus``/``reach_minus`` (N, 6) are the command's deviation
    from the KGRL mean at a = +e_j / −e_j (output j only), ``sigma`` (N, 6) is
    sqrt(diag Sigma_n), ``s`` (N,) the inputs."""
    ref = models.reference
    N = ref.n_points
    plus, minus = np.zeros((N, 6)), np.zeros((N, 6))
    for n in range(N):
        for j in range(6):
            a = np.zeros(6)
            a[j] = 1.0
            plus[n, j] = models.command(n, a)[j] - models.mean_command[n, j]
            minus[n, j] = models.command(n, -a)[j] - models.mean_command[n, j]
    sigma = np.sqrt(np.maximum(np.einsum("njj->nj", ref.sigma), 0.0)) * models.unit
    return {"s": ref.s.copy(), "reach_plus": plus, "reach_minus": minus, "sigma": sigma,
            "mean": models.mean_command.copy()}


_FITTED: dict[str, BncKgrlModels] = {}


def fit_from_scenario(scenario: BncScenario,
                      demonstrations: Demonstrations | None = None) -> BncKgrlModels:
    """``fit_bnc_kgrl`` on the scenario's settings and either ``demonstrations`` or the
    recorded ones it names (``kgrl.demonstrations``; cached on disk, and the fit in this
    process, by ``world_fingerprint`` and the settings)."""
    from kgrl_drake.tasks.bnc.demonstrations import bnc_demonstrations, world_fingerprint

    settings = scenario.kgrl
    if demonstrations is not None:
        return fit_bnc_kgrl(settings, demonstrations)
    key = f"{world_fingerprint(scenario)}:{settings!r}"
    if key not in _FITTED:
        d = settings.demonstrations
        demos = bnc_demonstrations(d.seed, d.n, d.samples, scenario=scenario)
        _FITTED[key] = fit_bnc_kgrl(settings, demos)
    return _FITTED[key]
