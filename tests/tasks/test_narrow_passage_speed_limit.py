"""A speed limit on the narrow passage's KGRL commands: derivative rows |d eta/dt| <= 80 %
of the demonstrations' peak speed per axis, added to the task's stepper settings (the same
reference, horizon, kernel, x <= 0.6 rows and xi = mu_n + xi_scale * action as the KGRL
env), hold at every step of an episode of extreme actions, checked on each step's
commanded derivative. The task's diagram is unchanged: the commands of the time-driven
stepper depend only on the step and the action, so the episode is run on the stepper."""
import numpy as np

from kgrl_drake.kmp import RecedingHorizonStepper
from kgrl_drake.tasks.narrow_passage.builder import fit_models


def test_speed_limit_holds_in_every_step_of_a_kgrl_episode():
    models = fit_models()
    demos, ref, base = models.demonstrations, models.reference, models.stepper
    vel = np.stack([np.gradient(demos.eta[m], demos.s[m], axis=0)
                    for m in range(demos.n_demos)])
    vmax = 0.8 * np.abs(vel).max(axis=(0, 1))                 # per axis, (2,)
    G_v = np.vstack([-np.eye(2), np.eye(2)])
    c_v = -np.concatenate([vmax, vmax])
    stepper = RecedingHorizonStepper(ref.s, ref.mu, ref.sigma, horizon=base.horizon,
                                     l=base.l, lam=base.lam, beta=base.beta, G=base.G,
                                     c=base.c, solver=base.solver, G_v=G_v, c_v=c_v)
    rng = np.random.default_rng(0)
    prev, dots, cmds = None, [], []
    for n in range(stepper.n_steps):
        action = rng.choice([-1.0, 1.0], size=2)               # the action box's corners
        prev = stepper.step(n, ref.mu[n] + models.xi_scale * action, warm_start=prev)
        assert prev.solved, f"step {n}: fallback"
        dots.append(prev.command_dot)
        cmds.append(prev.command)
    dots, cmds = np.array(dots), np.array(cmds)
    assert (np.abs(dots) - vmax).max() <= 1e-6
    assert (np.einsum("fo,no->nf", base.G[0], cmds) - base.c[0]).min() >= -1e-7
    # The limit binds: with slack rows the same episode's commanded derivative exceeds it.
    loose = RecedingHorizonStepper(ref.s, ref.mu, ref.sigma, horizon=base.horizon, l=base.l,
                                   lam=base.lam, beta=base.beta, G=base.G, c=base.c,
                                   solver=base.solver, G_v=G_v, c_v=np.full(4, -1e6))
    rng = np.random.default_rng(0)
    free = np.array([loose.step(n, ref.mu[n] + models.xi_scale * rng.choice([-1.0, 1.0],
                                                                           size=2)).command_dot
                     for n in range(loose.n_steps)])
    assert (np.abs(free) / vmax).max() > 1.2
