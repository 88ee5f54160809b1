"""kgrl: simulate, demonstrate, train, evaluate, plot and benchmark KGRL on Drake.

Each subcommand lives in ``kgrl_drake.commands.<name>`` and exposes
``add_arguments(parser)`` and ``main(args) -> int``. Command modules import their heavy
dependencies (pydrake, torch) inside ``main`` so that ``kgrl --help`` stays fast.

Errors: bad input and failed file operations end the command with one line,
``kgrl <command>: error: <message naming the file or field>``, and exit status 2; any
other exception is reported in one line too, with exit status 1. ``--debug`` anywhere on
the line (or ``KGRL_DEBUG=1``) shows the traceback instead.
"""
from __future__ import annotations

import argparse
import importlib
import os
import sys

COMMANDS = {
    "run": "the `make run` pipeline: Fig. 2, a short KGRL training, Fig. 4, a recorded BNC "
           "insertion, vanilla KMP vs KGRL on one BNC jack error",
    "sim": "simulate a task's diagram with a given policy (optionally recording meshcat HTML)",
    "demos": "generate demonstrations for a task",
    "record-demos": "demonstrate a task by hand in the browser (meshcat sliders) and save them",
    "train": "train TQC on a task with a method (kgrl, residual, safe-residual); resumable",
    "sweep": "train methods x seeds on Ray, each a resumable `kgrl train` run",
    "eval": "evaluate a trained policy",
    "plot": "plot training runs (Fig. 5/6 style, mean ± std over seeds)",
    "bench": "run a benchmark script from benchmarks/",
}


def _module(name: str):
    return importlib.import_module(f"kgrl_drake.commands.{name.replace('-', '_')}")


def build_parser() -> argparse.ArgumentParser:
    from kgrl_drake.commands import bench

    from kgrl_drake.commands.args import ArgumentParser

    parser = ArgumentParser(prog="kgrl", description=__doc__.splitlines()[0])
    parser.add_argument("--debug", action="store_true",
                        help="show the Python traceback of an error (also: KGRL_DEBUG=1)")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, help_text in COMMANDS.items():
        if name == "bench":  # the benchmarks are the scripts found in benchmarks/
            help_text = f"{help_text}: {', '.join(bench.available())}"
        module = _module(name)
        p = sub.add_parser(name, help=help_text, description=help_text)
        module.add_arguments(p)
        p.set_defaults(_module=module, _parser=p)
    return parser


def error_message(err: BaseException) -> tuple[str, int]:
    """One line for ``err`` and the exit status: 2 for bad input or a failed file
    operation (the user can fix it), 1 for anything else."""
    import pickle
    import zipfile

    import yaml

    if isinstance(err, OSError):
        # "No space left on device", "File too large", "Permission denied" ... with the file.
        names = " -> ".join(str(f) for f in (err.filename, err.filename2) if f is not None)
        text = err.strerror or str(err)
        return (f"{names}: {text}" if names else text), 2
    if isinstance(err, yaml.MarkedYAMLError) and err.problem_mark is not None:
        mark = err.problem_mark
        return (f"{mark.name}:{mark.line + 1}:{mark.column + 1}: malformed YAML: "
                f"{err.problem}"), 2
    if isinstance(err, (ValueError, yaml.YAMLError, zipfile.BadZipFile, pickle.UnpicklingError,
                        EOFError)):
        return " ".join(str(err).split()) or type(err).__name__, 2
    return f"{type(err).__name__}: {' '.join(str(err).split())} (--debug shows the traceback)", 1


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    # --debug anywhere (no command or benchmark takes an option of that name).
    debug = "--debug" in argv or os.environ.get("KGRL_DEBUG", "").strip().lower() not in (
        "", "0", "false", "no", "off")
    argv = [a for a in argv if a != "--debug"]
    # `bench` forwards everything after its name to the benchmark script untouched.
    command = argv[0] if argv else None
    try:
        if command == "bench":
            from kgrl_drake.commands import bench

            return bench.forward(argv[1:])
        args, extra = build_parser().parse_known_args(argv)
        if extra:  # named by the command they follow, not by the top-level parser
            args._parser.error(f"unrecognized arguments: {' '.join(extra)}")
        return int(args._module.main(args) or 0)
    except KeyboardInterrupt:
        print(f"kgrl {command}: interrupted", file=sys.stderr)
        return 130
    except Exception as err:  # noqa: BLE001 - the one place errors become messages
        if debug:
            raise
        message, status = error_message(err)
        print(f"kgrl {command}: error: {message}", file=sys.stderr)
        return status


if __name__ == "__main__":
    sys.exit(main())
