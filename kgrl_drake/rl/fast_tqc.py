"""FastTQC: sb3-contrib's TQC with a faster gradient step that learns the same thing.

``FastTQC(policy, env, **tqc_kwargs)`` is a drop-in for ``sb3_contrib.TQC``: same
constructor, same networks, optimizers and save files (a FastTQC zip loads in stock TQC
and back). Only :meth:`FastTQC.train` differs, and one of its updates gives the same
losses and parameters as stock ``TQC.train`` on the same batch (to float32 rounding; the
tests check 1e-5). Where stock time went on the narrow passage's settings (2×256 nets,
batch 256, 25 quantiles, 2 critics, one thread; ``kgrl bench tqc`` measures both):

- **The quantile Huber loss** (Kuznetsov et al., 2020, as sb3-contrib computes it): stock builds the
  (batch, critics, quantiles, targets) = 256×2×25×46 pairwise tensor and makes about 25
  passes over it, forward and backward, most of them out of cache. Here the loss and its
  gradient come in closed form from the sorted targets' prefix sums: with t sorted,
  the pairs of one quantile x fall into four runs (t < x−1, x−1 ≤ t < x, x ≤ t ≤ x+1,
  t > x+1) whose Huber sums are polynomials in x of the run's count, Σt and Σt².
  On the CPU one compiled (Numba) pass per row merges the row's sorted quantiles with
  its sorted targets: O(B·(C·Q + T)), in float64 so that Σt² does not cancel; the same
  formulas as tensor ops (three ``searchsorted``) serve other devices.
- **The critics**: the n critics' MLPs run as batched matmuls, one ``baddbmm`` per layer
  (the first layer's shared input as an expanded view), so a forward is three matmuls
  instead of 3n. The actor loss needs the critics' gradient with respect
  to the action only, so it runs with detached critic weights: stock computes, and then
  throws away, the critics' weight gradients there.
- **The actor's squashed Gaussian** is sampled and scored without building
  ``torch.distributions`` objects (same noise draw, same formula as SB3's
  ``SquashedDiagGaussianDistribution``).
- **Adam** runs with ``fused=True`` (one kernel per parameter instead of about a dozen
  ops), the target update is one ``_foreach_lerp_``, and the logged values stay tensors
  until the end of ``train`` (no ``.item()`` per step).

``torch.compile`` is not used: once the loss is in closed form there is little
elementwise work left for it to fuse, and its per-process compile time on a small CPU
outweighs what it saves in short runs. The thread count is the caller's choice: :func:`threads_per_trial` gives the
cores per trial for a machine running several trials (torch's threads are global, so
the trainer sets them once, with ``torch.set_num_threads``).

Configurations outside the fast path (gSDE, critics that are not plain Linear+activation
MLPs, a features extractor with parameters, batch norm) fall back to stock ``train``.
"""
from __future__ import annotations

import functools
import math
import os

import numba
import numpy as np
import torch as th
from sb3_contrib import TQC
from stable_baselines3.common.torch_layers import FlattenExtractor
from torch import nn

# Elementwise activations the batched critic can apply to a (critics, batch, units) tensor.
_ELEMENTWISE = (nn.ReLU, nn.Tanh, nn.ELU, nn.LeakyReLU, nn.SiLU, nn.GELU, nn.Sigmoid,
                nn.Softplus, nn.Mish, nn.Identity)
_HALF_LOG_2PI = math.log(math.sqrt(2 * math.pi))


def threads_per_trial(trials_per_machine: int, cpus: int | None = None) -> int:
    """torch threads for one of ``trials_per_machine`` trials sharing this machine's CPUs.

    The usable CPUs (the process's affinity, or ``cpus``) split evenly, at least one
    each: two trials on two cores get one thread each, as two single-threaded trials
    beat one two-threaded one there (the step is matmul-bound and matmuls at batch 256
    scale poorly past one core).
    """
    if trials_per_machine < 1:
        raise ValueError(f"trials_per_machine must be >= 1, got {trials_per_machine}")
    if cpus is None:
        cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, int(cpus) // int(trials_per_machine))


def sorted_rows(x: th.Tensor) -> th.Tensor:
    """``th.sort(x, dim=-1).values`` of a tensor outside autograd; on the CPU through
    NumPy's vectorised sort, about 10x faster than torch's for 50-wide rows."""
    if x.device.type == "cpu" and not x.requires_grad:
        return th.from_numpy(np.sort(x.numpy(), axis=-1))
    return th.sort(x, dim=-1).values


def argsort_rows(x: th.Tensor) -> th.Tensor:
    """``th.argsort(x, dim=-1)`` of a tensor outside autograd (ties in any order); on the
    CPU through NumPy's vectorised sort."""
    if x.device.type == "cpu" and not x.requires_grad:
        return th.from_numpy(np.argsort(x.numpy(), axis=-1))
    return th.argsort(x, dim=-1)


def quantile_huber_loss_and_grad(current: th.Tensor, target: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
    """Stock TQC's critic loss and its gradient, without the pairwise tensor.

    ``current`` (B, C, Q) are the critics' quantiles at τ_i = (i + ½)/Q, ``target``
    (B, T) the truncated target quantiles (any order). Returns the mean over (B, C, Q, T)
    of |τ_i − 1(δ < 0)|·huber(δ), δ = t_j − x_i, huber(δ) = ½δ² if |δ| ≤ 1 else |δ| − ½
    (``sb3_contrib.common.utils.quantile_huber_loss(..., sum_over_quantiles=False)``),
    and d loss / d current, both in ``current``'s dtype. On the CPU the per-quantile
    sums run in one compiled pass (:func:`_quantile_huber_rows`); elsewhere as tensor ops
    (:func:`quantile_huber_loss_and_grad_tensors`). Both give the same gradient bit for bit.
    """
    if current.device.type != "cpu":
        return quantile_huber_loss_and_grad_tensors(current, target)
    B, C, Q = current.shape
    x = current.detach().reshape(B, C * Q).contiguous().numpy()
    t = np.sort(target.detach().reshape(B, -1).numpy().astype(np.float64), axis=-1)
    grad = np.empty_like(x)
    loss = _quantile_huber_rows(x, np.argsort(x, axis=-1), t, _quantile_levels(C, Q), grad)
    return th.tensor(loss, dtype=th.float64).to(current.dtype), th.from_numpy(grad).reshape(B, C, Q)


@functools.lru_cache(maxsize=8)
def _quantile_levels(n_critics: int, n_quantiles: int) -> np.ndarray:
    """τ_i = (i + ½)/Q per critic, computed in float32 as sb3-contrib does, as float64."""
    tau = (th.arange(n_quantiles, dtype=th.float32) + 0.5) / n_quantiles
    return tau.double().repeat(n_critics).numpy()


def _compiled(func):
    """``numba.njit``, cached on disk where numba finds a writable place (the package's
    folder, else the user's cache folder); compiled once per process where it finds none."""
    try:
        return numba.njit(cache=True, nogil=True)(func)
    except RuntimeError:  # numba's "no locator available": a read-only install, no home
        return numba.njit(nogil=True)(func)


# By hand in Numba because no library offers this loss: sorted targets' prefix sums and
# one merge with each row's sorted quantiles (O(C·Q + T) per row) replace the 40-odd
# (B, C·Q) tensor passes of the tensor version, which cost more than the critics'
# forward on the CPU. The expressions and their evaluation order are those of
# quantile_huber_loss_and_grad_tensors, so the float64 values, and the gradient rounded
# to float32, are the same (tests check it bit for bit).
@_compiled
def _quantile_huber_rows(x, order, t, tau, grad):  # pragma: no cover - compiled
    B, M = x.shape
    T = t.shape[1]
    n = B * M * T
    p1 = np.empty(T + 1)
    p2 = np.empty(T + 1)
    loss = 0.0
    for b in range(B):
        p1[0] = 0.0
        p2[0] = 0.0
        for k in range(T):  # sequential, as torch's cumsum
            p1[k + 1] = p1[k] + t[b, k]
            p2[k + 1] = p2[k] + t[b, k] * t[b, k]
        total = p1[T]
        ilo = 0
        imid = 0
        ihi = 0
        for j in range(M):  # the row's quantiles in ascending order: the run ends only advance
            m = order[b, j]
            xv = np.float64(x[b, m])
            while ilo < T and t[b, ilo] < xv - 1.0:
                ilo += 1
            while imid < T and t[b, imid] < xv:
                imid += 1
            while ihi < T and t[b, ihi] <= xv + 1.0:
                ihi += 1
            lo = np.float64(ilo)
            mid = np.float64(imid)
            hi = np.float64(ihi)
            s1_lo, s1_mid, s1_hi = p1[ilo], p1[imid], p1[ihi]
            s2_lo, s2_mid, s2_hi = p2[ilo], p2[imid], p2[ihi]
            neg = (lo * (xv - 0.5) - s1_lo
                   + 0.5 * ((s2_mid - s2_lo) - 2 * xv * (s1_mid - s1_lo) + xv * xv * (mid - lo)))
            pos = (0.5 * ((s2_hi - s2_mid) - 2 * xv * (s1_hi - s1_mid) + xv * xv * (hi - mid))
                   + (total - s1_hi) - (T - hi) * (xv + 0.5))
            slope_neg = -lo + (s1_mid - s1_lo) - xv * (mid - lo)
            slope_pos = (s1_hi - s1_mid) - xv * (hi - mid) + (T - hi)
            w = tau[m]
            loss += (1 - w) * neg + w * pos
            grad[b, m] = ((1 - w) * slope_neg + w * slope_pos) * (-1.0 / n)
    return loss / n


def quantile_huber_loss_and_grad_tensors(current: th.Tensor, target: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
    """:func:`quantile_huber_loss_and_grad` as tensor ops, on any device.

    With t sorted, the pairs of one quantile x fall into four runs (t < x−1,
    x−1 ≤ t < x, x ≤ t ≤ x+1, t > x+1) whose Huber sums are polynomials in x of the
    run's count, Σt and Σt² (prefix sums of the sorted targets), in float64 so that Σt²
    does not cancel.
    """
    B, C, Q = current.shape
    T = target.shape[-1]
    t = sorted_rows(target.detach().reshape(B, T).double())
    zero = t.new_zeros(B, 1)
    p1 = th.cat([zero, t.cumsum(-1)], dim=-1)      # p1[b, k] = Σ_{j<k} t_j (sorted)
    p2 = th.cat([zero, (t * t).cumsum(-1)], dim=-1)
    x = current.detach().double().reshape(B, C * Q)
    tau = ((th.arange(Q, dtype=th.float32, device=current.device) + 0.5) / Q).double().repeat(C)
    # Work on each row's quantiles in ascending order (the sums do not depend on it): the
    # binary searches below then run over monotone keys, about 2.5x faster on the CPU.
    order = argsort_rows(x)
    x, tau = x.gather(1, order), tau[order]
    # Run boundaries: lo = #{t < x-1}, mid = #{t < x}, hi = #{t <= x+1}. At a boundary the
    # two neighbouring pieces agree (huber and its slope are continuous; the weight jumps
    # at δ = 0 where huber and its slope vanish), so ties may go either way.
    idx = th.cat([th.searchsorted(t, x - 1.0), th.searchsorted(t, x),
                  th.searchsorted(t, x + 1.0, right=True)], dim=-1)
    s1_lo, s1_mid, s1_hi = p1.gather(1, idx).split(C * Q, dim=-1)
    s2_lo, s2_mid, s2_hi = p2.gather(1, idx).split(C * Q, dim=-1)
    lo, mid, hi = idx.double().split(C * Q, dim=-1)
    total = p1[:, -1:]
    # δ < 0 (weight 1 − τ): linear Σ(x − t − ½) below x−1, quadratic ½Σ(t − x)² up to x.
    neg = lo * (x - 0.5) - s1_lo + 0.5 * ((s2_mid - s2_lo) - 2 * x * (s1_mid - s1_lo) + x * x * (mid - lo))
    # δ ≥ 0 (weight τ): quadratic up to x+1, linear Σ(t − x − ½) above.
    pos = (0.5 * ((s2_hi - s2_mid) - 2 * x * (s1_hi - s1_mid) + x * x * (hi - mid))
           + (total - s1_hi) - (T - hi) * (x + 0.5))
    # Σ_j w·clamp(δ, −1, 1) per quantile; d loss / dx = −that / N.
    slope_neg = -lo + (s1_mid - s1_lo) - x * (mid - lo)
    slope_pos = (s1_hi - s1_mid) - x * (hi - mid) + (T - hi)
    n = B * C * Q * T
    loss = ((1 - tau) * neg + tau * pos).sum() / n
    grad_sorted = ((1 - tau) * slope_neg + tau * slope_pos) * (-1.0 / n)
    grad = th.empty_like(grad_sorted).scatter_(1, order, grad_sorted)
    return loss.to(current.dtype), grad.reshape(B, C, Q).to(current.dtype)


class _QuantileHuberLoss(th.autograd.Function):
    """:func:`quantile_huber_loss_and_grad` as an autograd op: the gradient is computed
    with the loss, so backward is one multiply."""

    @staticmethod
    def forward(ctx, current: th.Tensor, target: th.Tensor) -> th.Tensor:
        loss, grad = quantile_huber_loss_and_grad(current, target)
        ctx.save_for_backward(grad)
        return loss

    @staticmethod
    def backward(ctx, grad_output: th.Tensor):
        (grad,) = ctx.saved_tensors
        return grad * grad_output, None


def quantile_huber_loss(current: th.Tensor, target: th.Tensor) -> th.Tensor:
    """Differentiable (in ``current``) closed-form TQC critic loss; see
    :func:`quantile_huber_loss_and_grad`."""
    return _QuantileHuberLoss.apply(current, target)


class StackedCritics:
    """The critics' ``q_networks`` (n identical Linear/activation MLPs) as batched matmuls.

    Each layer of the n critics is one ``baddbmm`` over (critics, batch, units). At
    construction the n modules' weights (and biases) of a layer move into one stacked
    tensor, and each module's parameter becomes a slice of it (``param.data``), so the
    optimizers and save files keep owning the same parameters while a forward reads the
    stack without copying it. A forward that needs weight gradients runs on a leaf that
    shares the stack's memory; :meth:`share_grads` hands its gradient's slices to the
    modules' parameters. Same operations on the same values as stacking per call: the
    update is bitwise the same, minus two copies of every weight per forward.
    """

    def __init__(self, q_networks):
        self.check(q_networks)
        nets = [list(net) for net in q_networks]
        self.n = len(nets)
        # Per position: (weight stack (n, out, in), bias stack (n, 1, out), the n Linear
        # modules), or the activation module (stateless).
        self.layers = []
        for k, module in enumerate(nets[0]):
            if not isinstance(module, nn.Linear):
                self.layers.append(module)
                continue
            linears = [net[k] for net in nets]
            weights = th.stack([m.weight.detach() for m in linears])
            biases = th.stack([m.bias.detach() for m in linears]).unsqueeze(1)
            for i, m in enumerate(linears):
                m.weight.data, m.bias.data = weights[i], biases[i, 0]
            self.layers.append((weights, biases, linears))
        self._leaves: list[tuple[th.Tensor, th.Tensor, list]] = []

    @staticmethod
    def check(q_networks) -> None:
        """Raise TypeError unless the critics can run batched."""
        nets = [list(net) for net in q_networks]
        first = nets[0]
        if not first or not isinstance(first[-1], nn.Linear):
            raise TypeError("a critic must end with a Linear layer")
        for net in nets:
            kinds = [(type(m), getattr(m, "weight", th.empty(0)).shape) for m in net]
            if kinds != [(type(m), getattr(m, "weight", th.empty(0)).shape) for m in first]:
                raise TypeError("the critics differ in structure")
            for m in net:
                if not isinstance(m, (nn.Linear, *_ELEMENTWISE)):
                    raise TypeError(f"unsupported critic layer {type(m).__name__}")
                if isinstance(m, nn.Linear) and m.bias is None:
                    raise TypeError("critic Linear layers must have a bias")

    def __call__(self, x: th.Tensor, detach_weights: bool = False) -> th.Tensor:
        """(B, in) → (B, n, out), as ``th.stack([qf(x) for qf in q_networks], dim=1)``."""
        if not detach_weights:
            self._leaves = []
        h = None
        for layer in self.layers:
            if not isinstance(layer, tuple):
                # ReLU in place: the matmul's fresh output is still in cache, and a new
                # buffer would not be (the matmul's backward does not need its output).
                h = h.relu_() if type(layer) is nn.ReLU else layer(h)
                continue
            weights, biases, linears = layer
            if not detach_weights:
                weights, biases = weights.detach().requires_grad_(), biases.detach().requires_grad_()
                self._leaves.append((weights, biases, linears))
            # The first layer sees the same input in every critic (an expanded view, no copy).
            inputs = x.expand(self.n, *x.shape) if h is None else h
            h = th.baddbmm(biases, inputs, weights.transpose(1, 2))
        return h.transpose(0, 1)

    def share_grads(self) -> None:
        """After ``backward``: each module parameter's gradient is its slice of the stack's."""
        for weights, biases, linears in self._leaves:
            for i, m in enumerate(linears):
                m.weight.grad, m.bias.grad = weights.grad[i], biases.grad[i, 0]
        self._leaves = []


def _squashed_gaussian_sample(actor, obs: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
    """``actor.action_log_prob(obs)`` without distribution objects: same noise draw
    (one ``normal_`` of the mean's shape), same formula as SB3's
    ``SquashedDiagGaussianDistribution``; log_prob as (B, 1)."""
    mean, log_std, _ = actor.get_action_dist_params(obs)
    std = log_std.exp()
    gaussian = mean + th.empty_like(mean).normal_() * std
    actions = th.tanh(gaussian)
    log_prob = (-((gaussian - mean) ** 2) / (2 * std ** 2) - std.log() - _HALF_LOG_2PI).sum(dim=1)
    log_prob = log_prob - th.log(1 - actions ** 2 + actor.action_dist.epsilon).sum(dim=1)
    return actions, log_prob.reshape(-1, 1)


def _use_fused_adam(optimizers) -> None:
    """Switch Adam param groups to the fused kernel (same update rule, fewer ops)."""
    for opt in optimizers:
        if type(opt) is not th.optim.Adam:
            continue
        for group in opt.param_groups:
            if not group.get("fused") and not group.get("differentiable") and not group.get("capturable"):
                group["fused"], group["foreach"] = True, False


class FastTQC(TQC):
    """``sb3_contrib.TQC`` with a faster :meth:`train`; see the module docstring."""

    def _fast_path_reason(self) -> str | None:
        """Why this configuration must use stock ``train`` (None: it need not)."""
        if self.use_sde:
            return "gSDE"
        if self.batch_norm_stats:
            return "batch norm in the critics"
        for module in (self.actor.features_extractor, self.critic.features_extractor):
            if not isinstance(module, FlattenExtractor) or any(True for _ in module.parameters()):
                return "a features extractor with parameters"
        try:
            StackedCritics.check(self.critic.q_networks)
        except TypeError as err:
            return str(err)
        return None

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        if self._fast_path_reason() is not None:
            return super().train(gradient_steps, batch_size)
        self.policy.set_training_mode(True)
        optimizers = [self.actor.optimizer, self.critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers.append(self.ent_coef_optimizer)
        self._update_learning_rate(optimizers)
        _use_fused_adam(optimizers)

        critics = StackedCritics(self.critic.q_networks)
        targets = StackedCritics(self.critic_target.q_networks)
        critic_params = list(self.critic.parameters())
        target_params = list(self.critic_target.parameters())
        n_target = self.critic.quantiles_total - self.top_quantiles_to_drop_per_net * self.critic.n_critics
        log_ent = self.log_ent_coef if self.ent_coef_optimizer is not None else None
        # Per step: critic loss, actor loss, ent_coef, ent_coef loss (tensors until the end).
        logged: list[th.Tensor] = []

        def critic_input(obs, actions):
            return th.cat([self.critic.extract_features(obs, self.critic.features_extractor), actions], dim=1)

        for gradient_step in range(gradient_steps):
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr]
            discounts = data.discounts if data.discounts is not None else self.gamma
            actions_pi, log_prob = _squashed_gaussian_sample(self.actor, data.observations)

            if log_ent is not None:
                ent_coef = th.exp(log_ent.detach())
                entropy_gap = (log_prob + self.target_entropy).detach()
                ent_coef_loss = -(log_ent.detach() * entropy_gap).mean()
                # The loss is linear in log α, so its gradient is written out rather than
                # run through autograd (a graph and a backward for one scalar). These are
                # the operations autograd runs for -(log α · gap).mean(): the mean's
                # backward spreads -1/B, the product's multiplies by gap, and the broadcast
                # reduces over the batch (sum_to_size), so the gradient is the same bit for bit.
                log_ent.grad = (entropy_gap * (-1.0 / entropy_gap.numel())).sum(0, keepdim=True).view_as(log_ent)
                self.ent_coef_optimizer.step()
            else:
                ent_coef = self.ent_coef_tensor
                ent_coef_loss = th.zeros((), device=self.device)

            with th.no_grad():
                next_actions, next_log_prob = _squashed_gaussian_sample(self.actor, data.next_observations)
                next_quantiles = targets(critic_input(data.next_observations, next_actions))
                # TQC's truncation: sort the critics' pooled quantiles, drop the top ones.
                next_quantiles = sorted_rows(next_quantiles.reshape(batch_size, -1))[:, :n_target]
                target_quantiles = next_quantiles - ent_coef * next_log_prob
                target_quantiles = data.rewards + (1 - data.dones) * discounts * target_quantiles

            current_quantiles = critics(critic_input(data.observations, data.actions))
            critic_loss = quantile_huber_loss(current_quantiles, target_quantiles)
            self.critic.optimizer.zero_grad()
            critic_loss.backward()
            critics.share_grads()
            self.critic.optimizer.step()

            # The actor's loss differentiates the critics in the action only.
            qf_pi = critics(critic_input(data.observations, actions_pi), detach_weights=True)
            qf_pi = qf_pi.mean(dim=2).mean(dim=1, keepdim=True)
            actor_loss = (ent_coef * log_prob - qf_pi).mean()
            self.actor.optimizer.zero_grad()
            actor_loss.backward()
            self.actor.optimizer.step()

            if gradient_step % self.target_update_interval == 0:
                with th.no_grad():  # Polyak averaging, as stable_baselines3's polyak_update
                    th._foreach_lerp_(target_params, critic_params, self.tau)
            logged.append(th.stack([critic_loss.detach(), actor_loss.detach(),
                                    ent_coef.detach().reshape(()), ent_coef_loss.detach()]))

        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        if logged:
            means = th.stack(logged).mean(dim=0).tolist()
            self.logger.record("train/ent_coef", means[2])
            self.logger.record("train/actor_loss", means[1])
            self.logger.record("train/critic_loss", means[0])
            if log_ent is not None:
                self.logger.record("train/ent_coef_loss", means[3])
