"""The ``kgrl`` command.

Each subcommand lives in ``kgrl_drake.commands.<name>`` and exposes
``add_arguments(parser)`` and ``main(args) -> int``. Command modules import their heavy
dependencies (pydrake, torch) inside ``main`` so that ``kgrl --help`` stays fast.
"""
from __future__ import annotations

import argparse
import importlib
import sys

COMMANDS = {
    "run": "the `make run` pipeline: Fig. 2, a short KGRL training, a recorded BNC insertion",
    "sim": "simulate a task's diagram with a given policy (optionally recording meshcat HTML)",
    "demos": "generate demonstrations for a task",
    "train": "train TQC on a task with a method (kgrl, residual, safe-residual); resumable",
    "sweep": "train methods x seeds on Ray, each a resumable `kgrl train` run",
    "eval": "evaluate a trained policy",
    "plot": "plot training runs (Fig. 5/6 style, mean ± std over seeds)",
    "bench": "run a benchmark script from benchmarks/ (kmp, bnc, narrow-passage, tqc)",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="kgrl", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, help_text in COMMANDS.items():
        module = importlib.import_module(f"kgrl_drake.commands.{name}")
        p = sub.add_parser(name, help=help_text, description=help_text)
        module.add_arguments(p)
        p.set_defaults(_module=module)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    # `bench` forwards everything after its name to the benchmark script untouched.
    if argv[:1] == ["bench"]:
        from kgrl_drake.commands import bench

        return bench.forward(argv[1:])
    args = build_parser().parse_args(argv)
    try:
        return int(args._module.main(args) or 0)
    except (ValueError, FileNotFoundError) as err:
        print(f"kgrl {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
