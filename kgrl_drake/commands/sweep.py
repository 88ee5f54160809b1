"""``kgrl sweep``: train every method × seed on Ray, each a resumable ``kgrl train`` run.

    kgrl sweep --task narrow-passage --methods kgrl,residual --seeds 0,1,2 --episodes 100 \\
               --out runs/sweep [--address auto | ray://host:10001] [--cpus-per-trial 1]

Runs go to ``OUT/<method>_seed<S>/``. Without ``--address`` a local Ray starts here.
Rerunning the same command resumes every unfinished run (after a killed driver, too); a
larger ``--episodes`` extends them. ``OUT/sweep.json`` holds the summary; the exit code is
1 if a trial failed (the summary names it).
"""
from __future__ import annotations

from pathlib import Path

import argparse

from kgrl_drake.commands.args import comma_subset, name_arg, path_arg, positive_number, seed_arg

METHODS = ("kgrl", "residual", "safe-residual")


def _seed_list(text: str) -> list[int]:
    """``--seeds``: comma-separated, each as ``--seed`` takes it (checked before Ray starts:
    every trial's kgrl train would refuse a bad one)."""
    try:
        values = [seed_arg(v) for v in text.split(",") if v.strip()]
    except argparse.ArgumentTypeError as err:
        raise ValueError(f"--seeds: each {err}") from None
    if not values:
        raise ValueError("--seeds: must not be empty")
    if len(set(values)) != len(values):
        raise ValueError(f"--seeds: has duplicates: {text!r}")
    return values


def add_arguments(parser) -> None:
    from kgrl_drake.rl.algos import ALGOS, DEFAULT_ALGO

    parser.add_argument("--task", type=name_arg, default="narrow-passage",
                        help="narrow-passage, bnc, or module:factory (default: narrow-passage)")
    parser.add_argument("--methods", required=True, type=comma_subset(METHODS),
                        help="comma-separated, e.g. kgrl,residual,safe-residual")
    parser.add_argument("--seeds", required=True, help="comma-separated seeds, e.g. 0,1,2")
    parser.add_argument("--episodes", type=int, required=True, help="training episodes per run")
    parser.add_argument("--out", type=path_arg, required=True, help="sweep folder (one run folder per trial)")
    parser.add_argument("--address", default=None, type=name_arg,
                        help="Ray cluster to join: auto, HOST:PORT or ray://host:10001 (default: "
                             "RAY_ADDRESS if set, else a local Ray)")
    parser.add_argument("--cpus-per-trial", type=positive_number, default=1.0, metavar="C",
                        help="Ray CPUs per trial (default 1)")
    parser.add_argument("--num-cpus", type=int, default=None,
                        help="CPUs of the local Ray (default: this machine's)")
    parser.add_argument("--max-retries", type=int, default=3,
                        help="retries of a trial whose worker or trainer is killed (default 3)")
    parser.add_argument("--algo", default=DEFAULT_ALGO, choices=sorted(ALGOS),
                        help=f"algorithm of every kgrl train (default {DEFAULT_ALGO}; fast_tqc: the "
                             "same update, faster)")
    parser.add_argument("--hyperparams", type=path_arg, default=None, help="YAML passed to every kgrl train")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="hyperparameter override passed to every kgrl train")
    parser.add_argument("--checkpoint-every", type=int, default=None, metavar="K",
                        help="episodes between checkpoints (kgrl train's default if unset)")


def trials_from_args(args) -> list:
    from kgrl_drake.rl.sweep import Trial

    if args.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
    if args.max_retries < 0:
        raise ValueError(f"--max-retries must be >= 0, got {args.max_retries}")
    if args.num_cpus is not None and args.num_cpus < 1:
        raise ValueError(f"--num-cpus must be >= 1, got {args.num_cpus}")
    extra: list[str] = ["--algo", args.algo]
    if args.hyperparams is not None:
        extra += ["--hyperparams", str(args.hyperparams.resolve())]
    for override in args.overrides:
        extra += ["--set", override]
    if args.checkpoint_every is not None:
        extra += ["--checkpoint-every", str(args.checkpoint_every)]
    seeds = _seed_list(args.seeds)
    _check_run_settings(args, seeds[0])
    return [Trial(args.task, m, s, args.episodes, tuple(extra)) for s in seeds for m in args.methods]


def _check_run_settings(args, seed: int) -> None:
    """What every trial's ``kgrl train`` would check first (task, method, hyperparameters,
    overrides, algorithm), checked once here: a typo is one error line before Ray starts,
    not the same failure in every trial."""
    from kgrl_drake.rl.algos import algo_class, check_kwargs
    from kgrl_drake.rl.config import algo_kwargs, config_source, resolve_config

    for method in args.methods:
        config = resolve_config(args.task, method, seed, episodes=args.episodes,
                                hyperparams=args.hyperparams, overrides=args.overrides,
                                checkpoint_every=args.checkpoint_every, algo=args.algo)
        check_kwargs(algo_class(args.algo), algo_kwargs(config["hyperparams"]), config_source(config))


def main(args) -> int:
    import json

    from kgrl_drake.commands.paths import writable_dir
    from kgrl_drake.rl.sweep import run_sweep

    writable_dir(args.out, "--out")  # before Ray starts and before any trial
    trials = trials_from_args(args)
    print(f"kgrl sweep: {len(trials)} trials ({args.task}, {args.episodes} episodes each) into {args.out}",
          flush=True)
    summary = run_sweep(trials, args.out, address=args.address, cpus_per_trial=args.cpus_per_trial,
                        num_cpus=args.num_cpus, max_retries=args.max_retries,
                        log=lambda line: print(line, flush=True))
    print("\n".join(summary.lines()))
    print(json.dumps({"ok": summary.ok, "failed": [r.trial.name for r in summary.failed],
                      "summary": str(Path(args.out) / "sweep.json")}))
    return 0 if summary.ok else 1
