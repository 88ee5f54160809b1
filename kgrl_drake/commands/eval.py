"""``kgrl eval DIR``: evaluate a training run's latest policy on fresh episodes.

Writes ``DIR/eval.json`` and ``DIR/eval_episodes.csv`` and prints the summary.
"""
from __future__ import annotations

from pathlib import Path


def add_arguments(parser) -> None:
    parser.add_argument("run_dir", type=Path, metavar="DIR", help="a `kgrl train` run folder")
    parser.add_argument("--episodes", type=int, default=10, help="evaluation episodes (default 10)")
    parser.add_argument("--deterministic", action="store_true",
                        help="act with the policy's mean action instead of sampling")
    parser.add_argument("--seed", type=int, default=None,
                        help="env seed (default: the training seed + 100000)")


def main(args) -> int:
    from kgrl_drake.rl.evaluate import evaluate

    result = evaluate(args.run_dir, episodes=args.episodes, deterministic=args.deterministic,
                      seed=args.seed)
    s = result["summary"]
    mode = "deterministic" if args.deterministic else "stochastic"
    print(f"kgrl eval: {result['method']} on {result['task']}, {result['model']}, "
          f"{s['episodes']} {mode} episodes, seed {result['seed']}")
    print(f"  success rate           {s['success_rate']:.3f}")
    print(f"  return                 {s['return_mean']:.2f} ± {s['return_std']:.2f}")
    print(f"  length (mean)          {s['length_mean']:.1f}")
    print(f"  wall collisions        {s['wall_collisions_total']}")
    print(f"  constraint violations  {s['constraint_violations_total']}")
    print(f"  obstacle cost (mean)   {s['obstacle_cost_mean']:.3f}")
    print(f"  action cost (mean)     {s['action_cost_mean']:.3f}")
    print(f"  wrote {Path(args.run_dir) / 'eval.json'}")
    return 0
