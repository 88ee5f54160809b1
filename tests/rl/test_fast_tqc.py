"""FastTQC learns what stock TQC learns: same loss, same update, same save files."""
from __future__ import annotations

import numpy as np
import pytest
import torch
from sb3_contrib import TQC
from sb3_contrib.common.utils import quantile_huber_loss as stock_quantile_huber_loss
from stable_baselines3.common.logger import configure

from kgrl_drake.rl.fast_tqc import (FastTQC, StackedCritics, quantile_huber_loss,
                                    quantile_huber_loss_and_grad, quantile_huber_loss_and_grad_tensors,
                                    threads_per_trial)
from toy_env import ToyPassageEnv

# The narrow passage's network and batch (hyperparams/narrow_passage.yml).
PAPER_KWARGS = dict(learning_rate=1e-3, tau=0.02, gamma=0.99, batch_size=256, buffer_size=5000,
                    learning_starts=0, top_quantiles_to_drop_per_net=2, device="cpu",
                    policy_kwargs=dict(net_arch=[256, 256], n_quantiles=25, n_critics=2))
SMALL_KWARGS = dict(PAPER_KWARGS, batch_size=64, policy_kwargs=dict(net_arch=[32, 32], n_quantiles=5))


@pytest.fixture(autouse=True)
def one_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def filled(cls, kwargs, seed=0, n=600, **extra):
    """A model with ``n`` random transitions of the toy env's spaces in its buffer."""
    model = cls("MlpPolicy", ToyPassageEnv(), seed=seed, **kwargs, **extra)
    model.set_logger(configure(None, []))
    rng = np.random.default_rng(seed)
    for _ in range(n):
        model.replay_buffer.add(rng.normal(size=(1, 3)).astype(np.float32),
                                rng.normal(size=(1, 3)).astype(np.float32),
                                rng.uniform(-1, 1, (1, 2)).astype(np.float32),
                                rng.normal(-1.0, 3.0, size=1), (rng.uniform(size=1) < 0.1), [{}])
    return model


def update(cls, kwargs, steps=1, **extra):
    model = filled(cls, kwargs, **extra)
    np.random.seed(7)  # the replay buffer samples with NumPy's global RNG
    torch.manual_seed(7)  # the actor's noise
    model.train(gradient_steps=steps, batch_size=model.batch_size)
    return model


def max_param_diff(a, b) -> float:
    diffs = [float((p - q).detach().abs().max()) for p, q in zip(a.policy.parameters(), b.policy.parameters())]
    if a.log_ent_coef is not None:
        diffs.append(float((a.log_ent_coef - b.log_ent_coef).detach().abs().max()))
    return max(diffs)


LOGGED = ("train/critic_loss", "train/actor_loss", "train/ent_coef", "train/ent_coef_loss", "train/n_updates")


@pytest.mark.parametrize("scale", [0.3, 3.0, 30.0])
def test_closed_form_loss_and_gradient_equal_sb3s_pairwise_loss(scale):
    gen = torch.Generator().manual_seed(int(scale * 10))
    current = (torch.randn(64, 2, 25, generator=gen) * scale).requires_grad_(True)
    target = torch.randn(64, 46, generator=gen) * scale
    target[:, 5] = current.detach()[:, 0, 3]      # ties at δ = 0 ...
    target[:, 6] = current.detach()[:, 1, 7] + 1  # ... and at |δ| = 1
    target = target[:, torch.randperm(46, generator=gen)]  # any order
    ref = stock_quantile_huber_loss(current, target.unsqueeze(1), sum_over_quantiles=False)
    ref.backward()
    loss, grad = quantile_huber_loss_and_grad(current.detach(), target)
    assert loss.dtype == torch.float32 and grad.shape == current.shape
    assert abs(float(loss) - float(ref.detach())) <= 1e-6 * max(1.0, abs(float(ref.detach())))
    assert float((grad - current.grad).abs().max()) <= 1e-6 * float(current.grad.abs().max())
    # As an autograd op: backward gives the same gradient.
    x = current.detach().clone().requires_grad_(True)
    (2.0 * quantile_huber_loss(x, target)).backward()
    torch.testing.assert_close(x.grad, 2.0 * grad)


@pytest.mark.parametrize("seed", range(6))
def test_compiled_loss_equals_the_tensor_version_bit_for_bit(seed):
    """The CPU kernel and the tensor formulas (other devices) round to the same gradient:
    a FastTQC run's updates do not depend on which one computed them."""
    gen = torch.Generator().manual_seed(100 + seed)
    scale = [0.05, 0.5, 2.0, 40.0][seed % 4]
    B, C, Q, T = [(256, 2, 25, 46), (64, 3, 5, 13), (7, 1, 1, 1)][seed % 3]
    current = torch.randn(B, C, Q, generator=gen) * scale
    target = torch.randn(B, T, generator=gen) * scale + seed
    if seed % 2:  # ties at δ = 0 and |δ| = 1, and repeated values
        current, target = torch.round(current * 2) / 2, torch.round(target)
    loss, grad = quantile_huber_loss_and_grad(current, target)
    loss_t, grad_t = quantile_huber_loss_and_grad_tensors(current, target)
    assert grad.dtype == grad_t.dtype == torch.float32
    assert torch.equal(grad, grad_t)
    assert abs(float(loss) - float(loss_t)) <= 1e-6 * max(1.0, abs(float(loss_t)))


def test_stacked_critics_equal_the_critic_modules():
    model = filled(FastTQC, PAPER_KWARGS, n=10)
    x = torch.randn(32, 5)
    stock = torch.stack([qf(x) for qf in model.critic.q_networks], dim=1)
    torch.testing.assert_close(StackedCritics(model.critic.q_networks)(x), stock, rtol=1e-5, atol=1e-6)


def test_stacked_critics_hand_each_module_its_gradient():
    """The modules' parameters become slices of the stacks (same values); a backward
    through the stacks gives each parameter the gradient stock autograd gives it."""
    model = filled(FastTQC, PAPER_KWARGS, n=10)
    params = [p for qf in model.critic.q_networks for p in qf.parameters()]
    x = torch.randn(32, 5)
    torch.stack([qf(x) for qf in model.critic.q_networks], dim=1).square().sum().backward()
    values, stock_grads = [p.detach().clone() for p in params], [p.grad.clone() for p in params]
    model.critic.zero_grad(set_to_none=True)
    stacked = StackedCritics(model.critic.q_networks)
    assert all(torch.equal(p, v) for p, v in zip(params, values))
    stacked(x).square().sum().backward()
    assert all(p.grad is None for p in params)  # the stacks' leaves hold it until shared
    stacked.share_grads()
    for p, g in zip(params, stock_grads):
        torch.testing.assert_close(p.grad, g, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("kwargs,steps,extra", [
    (PAPER_KWARGS, 1, {}),
    (SMALL_KWARGS, 3, {"target_update_interval": 2}),
    (SMALL_KWARGS, 2, {"ent_coef": 0.05}),
    (SMALL_KWARGS, 2, {"n_steps": 5}),  # n-step targets: the batch's own discounts
], ids=["paper-nets-one-update", "three-updates-target-interval-2", "fixed-ent-coef",
        "n-step-returns"])
def test_an_update_gives_stock_tqcs_losses_and_parameters(kwargs, steps, extra):
    stock, fast = update(TQC, kwargs, steps, **extra), update(FastTQC, kwargs, steps, **extra)
    assert max_param_diff(stock, fast) <= 1e-5
    # The update moved the parameters: an unchanged model would match trivially.
    assert max_param_diff(filled(TQC, kwargs, **extra), stock) > 1e-4
    for key in LOGGED:
        if key in stock.logger.name_to_value:
            assert abs(float(stock.logger.name_to_value[key]) - float(fast.logger.name_to_value[key])) <= 1e-5, key
    assert set(fast.logger.name_to_value) == set(stock.logger.name_to_value)


def test_same_seed_runs_are_reproducible_and_other_seeds_differ():
    a, b = update(FastTQC, SMALL_KWARGS, steps=4), update(FastTQC, SMALL_KWARGS, steps=4)
    assert max_param_diff(a, b) == 0.0
    torch.manual_seed(8)
    c = filled(FastTQC, SMALL_KWARGS)
    c.train(gradient_steps=4, batch_size=c.batch_size)
    assert max_param_diff(a, c) > 0.0


def test_unsupported_configurations_fall_back_to_stock_train():
    assert update(FastTQC, SMALL_KWARGS)._fast_path_reason() is None
    kwargs = dict(SMALL_KWARGS, policy_kwargs=dict(net_arch=[32, 32], n_quantiles=5, use_expln=True))
    stock, fast = update(TQC, kwargs, use_sde=True), update(FastTQC, kwargs, use_sde=True)
    assert fast._fast_path_reason() == "gSDE"
    assert max_param_diff(stock, fast) == 0.0


def test_save_files_load_both_ways(tmp_path):
    fast = update(FastTQC, SMALL_KWARGS, steps=2)
    fast.save(tmp_path / "fast.zip")
    as_stock = TQC.load(tmp_path / "fast.zip", device="cpu")
    assert max_param_diff(fast, as_stock) == 0.0
    stock = update(TQC, SMALL_KWARGS, steps=2)
    stock.save(tmp_path / "stock.zip")
    as_fast = FastTQC.load(tmp_path / "stock.zip", env=ToyPassageEnv(), device="cpu")
    assert isinstance(as_fast, FastTQC) and max_param_diff(stock, as_fast) == 0.0
    # The loaded optimizers and entropy coefficient carry on in the fast path.
    as_fast.set_logger(configure(None, []))
    as_fast.replay_buffer = filled(TQC, SMALL_KWARGS).replay_buffer
    as_fast.train(gradient_steps=2, batch_size=as_fast.batch_size)
    assert as_fast._n_updates == stock._n_updates + 2


def test_fast_tqc_learns_through_sb3s_learn():
    model = FastTQC("MlpPolicy", ToyPassageEnv(max_steps=20), seed=0, **dict(SMALL_KWARGS, learning_starts=40))
    model.learn(total_timesteps=120)
    assert model._n_updates == 120 - 40
    assert np.isfinite(model.logger.name_to_value["train/critic_loss"])


def test_threads_per_trial_splits_the_cpus():
    assert threads_per_trial(2, cpus=2) == 1
    assert threads_per_trial(1, cpus=16) == 16
    assert threads_per_trial(3, cpus=16) == 5
    assert threads_per_trial(4, cpus=2) == 1
    assert threads_per_trial(1) >= 1
    with pytest.raises(ValueError, match="trials_per_machine"):
        threads_per_trial(0)
