"""``kgrl train``: resumable TQC training of one method on one task.

    kgrl train --task narrow-passage --method kgrl --episodes 100 --seed 0 --out runs/kgrl_s0

Rerunning the same command on the same ``--out`` after a kill resumes from the last
checkpoint; other settings are refused with an error naming the differing field.
"""
from __future__ import annotations

from pathlib import Path

METHODS = ("kgrl", "residual", "safe-residual")


def add_arguments(parser) -> None:
    parser.add_argument("--task", default="narrow-passage",
                        help="narrow-passage, bnc, or module:factory for your own env "
                             "(default: narrow-passage)")
    parser.add_argument("--method", required=True, choices=METHODS)
    parser.add_argument("--episodes", type=int, required=True, help="total training episodes")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, required=True, help="run folder (resumed if it exists)")
    parser.add_argument("--hyperparams", type=Path, default=None,
                        help="YAML with one section per method (default: hyperparams/<task>.yml)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override a hyperparameter, dotted keys nest "
                             "(e.g. --set batch_size=128 --set policy_kwargs.net_arch=[64,64])")
    parser.add_argument("--checkpoint-every", type=int, default=None, metavar="K",
                        help="episodes between checkpoints (default 5; the last one always)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def main(args) -> int:
    import json
    import sys

    from kgrl_drake.rl.train import RunDirInUseError, run_summary, train

    if args.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
    try:
        out = train(args.task, args.method, args.episodes, args.seed, args.out,
                    hyperparams=args.hyperparams, overrides=args.overrides,
                    progress=not args.no_progress, checkpoint_every=args.checkpoint_every)
    except RunDirInUseError as err:
        print(f"kgrl train: error: {err}", file=sys.stderr)
        return 2
    summary = run_summary(out)
    print(f"kgrl train: {args.method} on {args.task}, seed {args.seed}: "
          f"{summary['episodes']} episodes in {out}")
    print(json.dumps(summary, indent=1))
    return 0
