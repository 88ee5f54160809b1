"""``kgrl bench NAME [ARGS...]``: run ``benchmarks/bench_<NAME>.py`` with ARGS.

The scripts ship inside the package (:mod:`kgrl_drake.resources`), so an installed
``kgrl`` runs them too.

Benchmarks are scripts, not tests: they print a table and write JSON, and measure the
peer (the authors' library, a replayed demonstration, a baseline method) in the same run.
"""
from __future__ import annotations

import runpy
import sys

from kgrl_drake import resources


def available() -> list[str]:
    return resources.benchmark_names()


def add_arguments(parser) -> None:
    parser.add_argument("name", help="benchmark name: " + ", ".join(available()))
    parser.add_argument("args", nargs="*", help="arguments for the benchmark script")


def forward(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help"):
        # Asked for, the usage is the output; missing a name, it is the error.
        print("usage: kgrl bench NAME [ARGS...]\navailable: " + ", ".join(available()),
              file=sys.stdout if argv else sys.stderr)
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    try:
        script = resources.benchmark_path(name)
    except FileNotFoundError:
        print(f"kgrl bench: error: unknown benchmark {name!r}; available: {', '.join(available())}",
              file=sys.stderr)
        return 2
    sys.argv = [str(script), *rest]
    try:
        runpy.run_path(str(script), run_name="__main__")
    except SystemExit as stop:
        # sys.exit("message") prints nothing by itself once caught: show it, return 1.
        if isinstance(stop.code, str):
            print(stop.code, file=sys.stderr)
            return 1
        return int(stop.code or 0)
    return 0


def main(args) -> int:
    return forward([args.name, *args.args])
