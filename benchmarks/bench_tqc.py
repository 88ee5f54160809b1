"""``kgrl bench tqc``: one TQC gradient step, stock ``sb3_contrib.TQC.train`` vs FastTQC.

    kgrl bench tqc [--task narrow-passage] [--steps 32] [--repeats 7] [--threads 1]
                   [--set KEY=VALUE ...] [--json FILE]

Both models get the task's hyperparameters (``hyperparams/<task>.yml``, the ``kgrl``
section; ``--set`` overrides), the task env's observation and action spaces, the same
seed and the same replay buffer (random transitions inside the spaces). Their ``train``
calls alternate, ``--repeats`` times ``--steps`` gradient steps each, so load changes hit
both alike; the figures are medians over the repeats, wall clock and process CPU time.
In the same run:

- a 256×256 float32 matmul's rate on the same threads (the best of a probe before the
  repeats and one after each), and from it the compute limit of
  a step: its FLOPs (every Linear layer's forward and backward matmuls, counted from the
  networks; stock also computes the critics' weight gradients in the actor loss) over
  that rate;
- one update of each from identical parameters and batch: the largest difference of any
  parameter and of the logged losses (the equivalence the tests check to 1e-5).

JSON (``--json``): ``stock_ms_per_step``, ``project_ms_per_step`` (wall, median, at the
first thread count), ``speedup``, ``compute_limit_ms``, per thread count the full
figures, and ``load_average`` before and after.
"""
from __future__ import annotations

import json
import os
import platform
import statistics
import sys
import time

import numpy as np

from kgrl_drake.commands.args import ArgumentParser, path_arg
from kgrl_drake.commands.paths import writable_file


def parse_args(argv=None):
    p = ArgumentParser(prog="kgrl bench tqc", description=__doc__.splitlines()[0])
    p.add_argument("--task", default="narrow-passage", help="task name or module:factory (its spaces)")
    p.add_argument("--method", default="kgrl", help="hyperparameter section (default kgrl)")
    p.add_argument("--hyperparams", type=path_arg, default=None, help="YAML (default hyperparams/<task>.yml)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--steps", type=int, default=32, help="gradient steps per timed call (default 32)")
    p.add_argument("--repeats", type=int, default=7, help="timed calls per model (default 7)")
    p.add_argument("--threads", default="1", help="torch thread counts, comma-separated (default 1)")
    p.add_argument("--json", type=path_arg, default=None, help="write the figures here")
    args = p.parse_args(argv)
    for name in ("steps", "repeats"):
        if getattr(args, name) < 1:
            p.error(f"--{name} must be >= 1, got {getattr(args, name)}")
    try:
        args.threads = [int(t) for t in args.threads.split(",")]
    except ValueError:
        p.error(f"--threads must be comma-separated integers, got {args.threads!r}")
    if any(t < 1 for t in args.threads):
        p.error(f"--threads must be >= 1, got {args.threads}")
    if args.json is not None:
        args.json = writable_file(args.json, "--json", (".json",))
    return args


class SpacesEnv:
    """A gymnasium env with the task's spaces and no dynamics: the bench times updates only."""

    def __new__(cls, observation_space, action_space):
        import gymnasium as gym

        class _Env(gym.Env):
            def __init__(self):
                self.observation_space, self.action_space = observation_space, action_space

            def reset(self, *, seed=None, options=None):
                super().reset(seed=seed)
                return self.observation_space.sample(), {}

            def step(self, action):
                return self.observation_space.sample(), 0.0, False, False, {}

        return _Env()


def task_spaces(task, method, env_kwargs):
    from kgrl_drake.rl.envs import make_task_env

    env = make_task_env(task, method, seed=0, env_kwargs=env_kwargs)
    spaces = env.observation_space, env.action_space
    env.close()
    return spaces


def build(cls, hp, spaces, transitions, seed=0):
    from stable_baselines3.common.logger import configure

    from kgrl_drake.rl.algos import build_model, check_kwargs
    from kgrl_drake.rl.config import algo_kwargs

    kwargs = algo_kwargs(hp)
    check_kwargs(cls, kwargs, "hyperparams")
    model = build_model(cls, hp["policy"], SpacesEnv(*spaces), seed, kwargs, "hyperparams")
    model.set_logger(configure(None, []))
    obs, next_obs, actions, rewards, dones = transitions
    for i in range(len(obs)):
        model.replay_buffer.add(obs[i:i + 1], next_obs[i:i + 1], actions[i:i + 1], rewards[i:i + 1],
                                dones[i:i + 1], [{}])
    return model


def random_transitions(spaces, n, seed=0):
    """Observations N(0, 1) clipped to the space, uniform actions, rewards N(-1, 1), 1% dones."""
    obs_space, act_space = spaces
    rng = np.random.default_rng(seed)
    low = np.where(np.isfinite(obs_space.low), obs_space.low, -1e6)
    high = np.where(np.isfinite(obs_space.high), obs_space.high, 1e6)
    shape = (n, *obs_space.shape)
    obs = np.clip(rng.normal(size=shape), low, high).astype(obs_space.dtype)
    next_obs = np.clip(rng.normal(size=shape), low, high).astype(obs_space.dtype)
    actions = rng.uniform(act_space.low, act_space.high, size=(n, *act_space.shape)).astype(act_space.dtype)
    rewards = rng.normal(-1.0, 1.0, size=n).astype(np.float32)
    dones = (rng.uniform(size=n) < 0.01).astype(np.float32)
    return obs, next_obs, actions, rewards, dones


def step_flops(model, batch: int) -> dict:
    """Matmul FLOPs of one gradient step, from the Linear layers' shapes.

    Actor: forward on obs and on next obs, backward (weights and input) once. Critics:
    the target forward, the current forward and backward (weights and input), the actor
    loss's forward and its backward to the action (input only; stock also computes the
    weights' gradient there, which is thrown away).
    """
    from torch import nn

    def layer_flops(module):
        return sum(2 * batch * m.in_features * m.out_features for m in module.modules()
                   if isinstance(m, nn.Linear))

    actor, critics = layer_flops(model.actor), layer_flops(model.critic)
    fast = actor * (2 + 2) + critics * (1 + 3 + 2)
    return {"fast": fast, "stock": fast + critics}


def matmul_gflops(threads: int, n=256, reps=200) -> float:
    import torch

    torch.set_num_threads(threads)
    a, b = torch.randn(n, n), torch.randn(n, n)
    for _ in range(20):
        a @ b
    best = float("inf")
    for _ in range(5):
        started = time.perf_counter()
        for _ in range(reps):
            a @ b
        best = min(best, (time.perf_counter() - started) / reps)
    return 2 * n ** 3 / best / 1e9


def timed(model, steps, batch):
    wall, cpu = time.perf_counter(), time.process_time()
    model.train(gradient_steps=steps, batch_size=batch)
    return 1e3 * (time.perf_counter() - wall) / steps, 1e3 * (time.process_time() - cpu) / steps


def equivalence(hp, spaces, transitions) -> dict:
    """One update of stock and fast TQC from the same parameters, batch and RNG state."""
    import torch
    from sb3_contrib import TQC

    from kgrl_drake.rl.fast_tqc import FastTQC

    models = {}
    for name, cls in (("stock", TQC), ("fast", FastTQC)):
        model = build(cls, hp, spaces, transitions, seed=1)
        np.random.seed(2)  # the replay buffer's sampling
        torch.manual_seed(2)  # the actor's noise
        model.train(gradient_steps=1, batch_size=model.batch_size)
        models[name] = model
    stock, fast = models["stock"], models["fast"]
    params = max(float((p - q).detach().abs().max())
                 for p, q in zip(stock.policy.parameters(), fast.policy.parameters()))
    logged = {k: abs(float(stock.logger.name_to_value[k]) - float(fast.logger.name_to_value[k]))
              for k in ("train/critic_loss", "train/actor_loss", "train/ent_coef")}
    return {"max_param_diff": params, "max_loss_diff": max(logged.values()), "loss_diffs": logged}


def main(argv=None) -> int:
    args = parse_args(argv)
    import torch
    from sb3_contrib import TQC

    from kgrl_drake.rl.config import resolve_config
    from kgrl_drake.fileio import atomic_write_text
    from kgrl_drake.rl.fast_tqc import FastTQC

    load_before = os.getloadavg()
    hp = resolve_config(args.task, args.method, 0, hyperparams=args.hyperparams,
                        overrides=args.overrides)["hyperparams"]
    spaces = task_spaces(args.task, args.method, hp["env_kwargs"])
    batch = int(hp["batch_size"])
    transitions = random_transitions(spaces, max(4 * batch, 2000))
    print(f"TQC gradient step, {args.task} hyperparameters: batch {batch}, net_arch "
          f"{hp['policy_kwargs'].get('net_arch')}, obs {spaces[0].shape}, action {spaces[1].shape}; "
          f"{args.repeats} × {args.steps} steps per model, alternating; load {load_before[0]:.2f}",
          flush=True)
    per_threads = {}
    for threads in args.threads:
        rate = matmul_gflops(threads)
        torch.set_num_threads(threads)
        models = {"stock": build(TQC, hp, spaces, transitions), "fast": build(FastTQC, hp, spaces, transitions)}
        flops = step_flops(models["stock"], batch)
        for model in models.values():  # warm-up: allocator, Adam state, first-call paths
            model.train(gradient_steps=4, batch_size=batch)
        samples = {name: [] for name in models}
        rates = [rate]
        for _ in range(args.repeats):
            for name, model in models.items():
                samples[name].append(timed(model, args.steps, batch))
            # The machine's rate is its best: a probe that a busy moment slowed would
            # lower the limit and flatter the ratio, so probe between repeats too.
            rates.append(matmul_gflops(threads))
        rate = max(rates)
        fig = {name: {"wall_ms_per_step": statistics.median(s[0] for s in runs),
                      "cpu_ms_per_step": statistics.median(s[1] for s in runs),
                      "wall_ms_min": min(s[0] for s in runs)} for name, runs in samples.items()}
        limit_ms = flops["stock"] / (rate * 1e9) * 1e3
        per_threads[threads] = {
            **fig, "matmul_256_gflops": rate, "matmul_256_gflops_probes": rates,
            "step_gflop_stock": flops["stock"] / 1e9,
            "step_gflop_fast": flops["fast"] / 1e9, "compute_limit_ms": limit_ms,
            "speedup_wall": fig["stock"]["wall_ms_per_step"] / fig["fast"]["wall_ms_per_step"],
            "speedup_cpu": fig["stock"]["cpu_ms_per_step"] / fig["fast"]["cpu_ms_per_step"],
            "fast_over_limit": fig["fast"]["wall_ms_per_step"] / limit_ms,
            "load_average": os.getloadavg()}
        row = per_threads[threads]
        print(f"\n{threads} thread(s): 256x256 matmul {rate:.0f} GFLOP/s (best of {len(rates)} probes, "
              f"lowest {min(rates):.0f}); a step is "
              f"{row['step_gflop_stock']:.3f} GFLOP (stock), {row['step_gflop_fast']:.3f} (fast) "
              f"-> compute limit {limit_ms:.1f} ms")
        print("| | stock TQC.train | FastTQC.train | stock / fast |")
        print("|---|---|---|---|")
        print(f"| wall ms / step (median) | {fig['stock']['wall_ms_per_step']:.1f} | "
              f"{fig['fast']['wall_ms_per_step']:.1f} | {row['speedup_wall']:.2f}x |")
        print(f"| CPU ms / step (median) | {fig['stock']['cpu_ms_per_step']:.1f} | "
              f"{fig['fast']['cpu_ms_per_step']:.1f} | {row['speedup_cpu']:.2f}x |")
        print(f"| fast / compute limit | | {row['fast_over_limit']:.2f}x | |")
        print(f"load average {row['load_average'][0]:.2f}", flush=True)
    torch.set_num_threads(args.threads[0])
    eq = equivalence(hp, spaces, transitions)
    print(f"\none update from the same parameters and batch: max |Δparam| {eq['max_param_diff']:.2e}, "
          f"max |Δloss| {eq['max_loss_diff']:.2e}")
    first = per_threads[args.threads[0]]
    target = {"fast <= 2x compute limit": first["fast_over_limit"] <= 2.0,
              "fast >= 2x faster than stock": first["speedup_wall"] >= 2.0,
              "one update equal to 1e-5": eq["max_param_diff"] <= 1e-5 and eq["max_loss_diff"] <= 1e-5}
    for label, ok in target.items():
        print(f"{'PASS' if ok else 'FAIL'}  {label}")
    result = {
        "task": args.task, "batch_size": batch, "steps": args.steps, "repeats": args.repeats,
        "threads": args.threads[0], "stock_ms_per_step": first["stock"]["wall_ms_per_step"],
        "project_ms_per_step": first["fast"]["wall_ms_per_step"], "speedup": first["speedup_wall"],
        "compute_limit_ms": first["compute_limit_ms"],
        "per_threads": {str(k): v for k, v in per_threads.items()}, "equivalence": eq,
        "targets": target, "load_average": {"before": load_before, "after": os.getloadavg()},
        "host": platform.node(), "cpu_count": os.cpu_count(),
        "versions": {"torch": torch.__version__, "sb3_contrib": __import__("sb3_contrib").__version__},
    }
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(args.json, json.dumps(result, indent=1))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
