"""``kgrl eval DIR``: evaluate a training run's latest policy on fresh episodes.

Writes ``DIR/eval.json`` and ``DIR/eval_episodes.csv`` and prints the summary.
"""
from __future__ import annotations

import sys
from pathlib import Path

from kgrl_drake.commands.args import path_arg, seed_arg


def add_arguments(parser) -> None:
    parser.add_argument("run_dir", type=path_arg, metavar="DIR", help="a `kgrl train` run folder")
    parser.add_argument("--episodes", type=int, default=10, help="evaluation episodes (default 10)")
    parser.add_argument("--deterministic", action="store_true",
                        help="act with the policy's mean action instead of sampling")
    parser.add_argument("--seed", type=seed_arg, default=None,
                        help="env seed (default: the training seed + 100000)")


def main(args) -> int:
    from kgrl_drake.commands.paths import writable_file
    from kgrl_drake.rl.episodes import summary_table
    from kgrl_drake.rl.evaluate import evaluate

    if args.run_dir.is_dir():  # the results go into the run folder: checked before the episodes
        writable_file(args.run_dir / "eval.json", "DIR", (".json",))
        writable_file(args.run_dir / "eval_episodes.csv", "DIR", (".csv",))
    try:
        result = evaluate(args.run_dir, episodes=args.episodes, deterministic=args.deterministic,
                          seed=args.seed)
    except OSError as err:
        if isinstance(err, FileNotFoundError):
            raise
        print(f"kgrl eval: error: {err.strerror or err} ({err.filename})", file=sys.stderr)
        return 1
    mode = "deterministic" if args.deterministic else "stochastic"
    print(f"kgrl eval: {result['method']} on {result['env_id'] or result['task']}, "
          f"{result['model']}, {result['episodes']} {mode} episodes, seed {result['seed']}")
    print(summary_table(result["summary"]))
    print(f"  wrote {Path(args.run_dir) / 'eval.json'}")
    return 0
