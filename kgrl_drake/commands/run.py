"""``kgrl run``: the pipeline behind ``make run``.

1. Paper Fig. 2 (LC-NS-KMP properties) from synthetic demonstrations.
2. A short KGRL training on the narrow-passage task, with its Fig. 5/6-style plots.
3. Paper Fig. 4 for both tasks: KGRL's exploration envelope against the demonstrations'
   spread.
4. A scripted BNC insertion with the true jack pose, recorded to a meshcat HTML file.
5. KGRL on the BNC insertion: the vanilla KMP and a short KGRL training on one systematic
   jack error (``kgrl bench bnc-kgrl``), with the Fig. 7-style plot.

Every stage writes under ``--out``; the stages run through the same code paths as the
``kgrl`` subcommands, so what ``make run`` shows is what a user gets.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

from kgrl_drake.commands.args import path_arg, seed_arg
from kgrl_drake.commands.paths import writable_dir
from kgrl_drake.commands.progress import add_quiet_argument, progress_bar

STAGES = ("fig2", "train", "fig4", "bnc", "bnc-kgrl")
#: The BNC KGRL stage: an error where the vanilla KMP fails, and a short training.
BNC_ERROR_SEED, BNC_EPISODES = 1004, 8


def add_arguments(parser) -> None:
    parser.add_argument("--out", type=path_arg, default=Path("out"), help="output folder")
    parser.add_argument("--episodes", type=int, default=5,
                        help="KGRL training episodes for the narrow-passage stage")
    parser.add_argument("--seed", type=seed_arg, default=0)
    parser.add_argument("--only", choices=STAGES, action="append",
                        help="run only these stages (repeatable)")
    add_quiet_argument(parser)


def main(args) -> int:
    from kgrl_drake.cli import main as kgrl

    if args.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
    out: Path = writable_dir(args.out, "--out")
    out.mkdir(parents=True, exist_ok=True)
    stages = [name for name in STAGES if name in (args.only or STAGES)]
    status = 0
    bar = progress_bar(len(stages), "kgrl run", quiet=args.quiet, unit="stage")

    def stage(name: str, title: str) -> bool:
        if name in stages:
            if bar.n < stages.index(name):
                bar.update(stages.index(name) - bar.n)
            bar.set_postfix_str(name)
            bar.write(f"\n== {title} ==", file=sys.stdout)
            return True
        return False

    started = time.perf_counter()
    if stage("fig2", "Fig. 2: LC-NS-KMP properties"):
        from kgrl_drake.figures.fig2 import make_fig2

        for path in make_fig2(out / "fig2", seed=args.seed):
            print(f"wrote {path}")
    if stage("train", f"Narrow passage: KGRL, TQC, {args.episodes} episodes"):
        run_dir = out / "narrow_passage" / f"kgrl_seed{args.seed}"
        status |= kgrl(["train", "--task", "narrow-passage", "--method", "kgrl",
                        "--algo", "fast_tqc",  # TQC's update, about 2.5x faster
                        "--episodes", str(args.episodes), "--seed", str(args.seed),
                        "--out", str(run_dir), *(["--quiet"] if args.quiet else [])])
        status |= kgrl(["plot", str(run_dir), "--out", str(out / "narrow_passage" / "plots")])
    if stage("fig4", "Fig. 4: exploration follows the demonstrations' variance"):
        from kgrl_drake.figures.exploration import make_fig4

        for path in make_fig4(out / "fig4"):
            print(f"wrote {path}")
    if stage("bnc", "BNC insertion: scripted, true jack pose, meshcat recording"):
        status |= kgrl(["sim", "--task", "bnc", "--policy", "scripted", "--nominal",
                        "--seed", str(args.seed), "--record", str(out / "bnc_scripted.html"),
                        "--json", *(["--quiet"] if args.quiet else [])])
    if stage("bnc-kgrl", f"BNC: vanilla KMP vs KGRL on one jack error, {BNC_EPISODES} episodes"):
        bench = out / "bnc_kgrl"
        status |= kgrl(["bench", "bnc-kgrl", "--fixed-error-seed", str(BNC_ERROR_SEED),
                        "--seed", str(args.seed), "--episodes", str(BNC_EPISODES),
                        "--out", str(bench)])
        run_dir = bench / f"error{BNC_ERROR_SEED}_seed{args.seed}" / "train"
        status |= kgrl(["plot", str(run_dir), "--out", str(bench / "plots")])
    bar.update(len(stages) - bar.n)
    bar.close()
    print(f"\nkgrl run: done in {time.perf_counter() - started:.1f} s, outputs in {out}/")
    return status
