"""``kgrl train``: resumable training of one method on one task, on SB3's own loop.

    kgrl train --env kgrl/NarrowPassage-KGRL-v0 --episodes 100 --seed 0 --out runs/kgrl_s0
    kgrl train --task narrow-passage --method kgrl --episodes 100 --seed 0 --out runs/kgrl_s0

``--task``/``--method`` name the same gymnasium id. Rerunning the same command on the same
``--out`` after a kill resumes from the newest intact checkpoint; other settings are
refused with an error naming the differing field. The run's ``config.yaml`` passed back
as ``--hyperparams`` reproduces its hyperparameters.
"""
from __future__ import annotations

import sys
from pathlib import Path

from kgrl_drake.commands.args import name_arg, path_arg, seed_arg
from kgrl_drake.commands.progress import add_quiet_argument, wants_progress


def add_arguments(parser) -> None:
    from kgrl_drake.envs import ENV_IDS
    from kgrl_drake.rl.algos import ALGOS, DEFAULT_ALGO

    parser.add_argument("--env", type=name_arg, default=None, metavar="ID",
                        help=f"gymnasium id: {', '.join(ENV_IDS.values())}")
    parser.add_argument("--task", type=name_arg, default=None,
                        help="with --method, an alias of the id: narrow-passage or bnc; or "
                             "module:factory for your own env (default: narrow-passage)")
    parser.add_argument("--method", default=None,
                        help="kgrl, residual or safe-residual (the methods the task registers)")
    parser.add_argument("--episodes", type=int, default=None,
                        help="total training episodes (default: the hyperparameters' "
                             "n_timesteps env steps)")
    parser.add_argument("--seed", type=seed_arg, default=0)
    parser.add_argument("--out", type=path_arg, required=True, help="run folder (resumed if it exists)")
    parser.add_argument("--algo", default=DEFAULT_ALGO, choices=sorted(ALGOS),
                        help=f"algorithm (default {DEFAULT_ALGO})")
    parser.add_argument("--hyperparams", type=path_arg, default=None,
                        help="zoo-format YAML keyed by env id, or a run's config.yaml "
                             "(default: hyperparams/<task>.yml)")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="KEY.SUB=VALUE",
                        help="override a hyperparameter, dotted keys nest, YAML values (e.g. "
                             "--set batch_size=128 --set env_kwargs.episode_steps=25)")
    parser.add_argument("--checkpoint-every", type=int, default=None, metavar="K",
                        help="episodes between checkpoints (default 5; the last one always)")
    add_quiet_argument(parser)
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")


def main(args) -> int:
    import json

    from kgrl_drake.rl.episodes import summary_table
    from kgrl_drake.rl.train import RunDirInUseError, run_summary, train

    if args.episodes is not None and args.episodes < 1:
        raise ValueError(f"--episodes: must be >= 1, got {args.episodes}")
    if args.env is not None and args.task is not None:
        raise ValueError("--env: give either --env ID or --task/--method, not both")
    task = args.env or args.task or "narrow-passage"
    try:
        out = train(task, args.method, args.episodes, args.seed, args.out,
                    hyperparams=args.hyperparams, overrides=args.overrides,
                    progress=wants_progress(args.quiet), checkpoint_every=args.checkpoint_every,
                    algo=args.algo)
        summary = run_summary(out)
    except RunDirInUseError as err:
        print(f"kgrl train: error: {err}", file=sys.stderr)
        return 2
    except OSError as err:  # a failed write (disk full, read-only folder) mid-run
        if isinstance(err, FileNotFoundError):
            raise  # a missing input (--hyperparams, a scenario): bad input, as in eval and plot
        where = f" ({err.filename})" if getattr(err, "filename", None) else ""
        print(f"kgrl train: error: {err.strerror or err}{where}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(summary, indent=1))
        return 0
    from kgrl_drake.rl.config import load_config

    config = load_config(Path(out) / "config.yaml")
    print(f"kgrl train: {config['method']} on {config.get('env_id') or config['task']}, "
          f"seed {config['seed']}, run folder {out}")
    print(summary_table(summary))
    return 0
