"""``kgrl demos``: generate demonstrations for a task and write them to a file.

    kgrl demos --task {bnc,narrow-passage} [--n N] [--seed S] [--samples 400] --out FILE

``FILE`` ends in ``.npz`` or ``.csv`` (the ``kgrl_drake.kmp.Demonstrations`` formats).
Defaults: 5 demonstrations for bnc (the paper's BNC experiment), 9 for narrow-passage.
"""
from __future__ import annotations

from kgrl_drake.commands.args import path_arg, seed_arg
from kgrl_drake.commands.progress import add_quiet_argument, progress_bar
from kgrl_drake.commands.paths import writable_file
from kgrl_drake.tasks.scenarios import MAX_DEMOS, MAX_SAMPLES

DEFAULT_N = {"bnc": 5, "narrow-passage": 9}
#: The narrow passage's demonstrator spreads its paths between two extremes.
MIN_N = {"bnc": 1, "narrow-passage": 2}
#: Fewest samples per demonstration each generator takes (the narrow passage's GMR needs 10).
MIN_SAMPLES = {"bnc": 2, "narrow-passage": 10}


def add_arguments(parser) -> None:
    parser.add_argument("--task", choices=tuple(DEFAULT_N), required=True)
    parser.add_argument("--n", type=int, help="number of demonstrations (default: 5 bnc, 9 "
                                              "narrow-passage)")
    parser.add_argument("--seed", type=seed_arg, default=0)
    parser.add_argument("--samples", type=int, default=400, help="samples per demonstration")
    parser.add_argument("--out", type=path_arg, required=True, help="output file (.npz or .csv)")
    parser.add_argument("--driver", choices=("arm", "gantry"),
                        help="bnc only: override the scenario's driver (default: the scenario's)")
    add_quiet_argument(parser)


def main(args) -> int:
    out = writable_file(args.out, "--out", (".npz", ".csv"))
    n = DEFAULT_N[args.task] if args.n is None else args.n
    # Upper bounds as the scenarios': 10^8 demonstrations was a MemoryError of 596 GiB.
    if not MIN_N[args.task] <= n <= MAX_DEMOS:
        raise ValueError(f"--n: {args.task} takes {MIN_N[args.task]} to {MAX_DEMOS}, got {n}")
    if not MIN_SAMPLES[args.task] <= args.samples <= MAX_SAMPLES:
        raise ValueError(f"--samples: {args.task} takes {MIN_SAMPLES[args.task]} to {MAX_SAMPLES}, "
                         f"got {args.samples}")
    if args.task == "bnc":
        from kgrl_drake.tasks.bnc import generate_demonstrations, load_scenario

        scenario = load_scenario(overrides={"driver": args.driver} if args.driver else None)
        with progress_bar(n, "demonstrations", quiet=args.quiet) as bar:
            demos = generate_demonstrations(n=n, seed=args.seed, n_samples=args.samples,
                                            scenario=scenario,
                                            progress=lambda k: bar.update(k - bar.n))
    else:
        if args.driver:
            raise ValueError("--driver: only used with --task bnc")
        from kgrl_drake.tasks.narrow_passage import generate_demonstrations

        demos = generate_demonstrations(n=n, seed=args.seed, n_samples=args.samples)
    demos.save(out)
    print(f"wrote {demos.n_demos} demonstrations x {demos.n_samples} samples x "
          f"{demos.n_outputs} outputs ({', '.join(demos.names)}) to {out}")
    return 0
