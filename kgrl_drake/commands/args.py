"""argparse pieces shared by the ``kgrl`` subcommands and the benchmark scripts."""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import NoReturn

from kgrl_drake.kmp._checks import check_seed


class ArgumentParser(argparse.ArgumentParser):
    """argparse with kgrl's error form: ``<prog>: error: <message>`` on one line, exit
    status 2 (argparse itself prints the usage first). Subcommand parsers inherit it, and
    the benchmark scripts build theirs from it."""

    def error(self, message: str):
        usage_error(self.prog, message)


def usage_error(prog: str, message: str) -> NoReturn:
    """Exit with kgrl's one-line error for a bad option: what ``ArgumentParser.error``
    prints, for checks made where no parser is at hand."""
    print(f"{prog}: error: {message} (see {prog} --help)", file=sys.stderr)
    raise SystemExit(2)


def seed_arg(text: str) -> int:
    """argparse type of a ``--seed``: an integer in [0, 2**32 - 1] (numpy's, gymnasium's
    and SB3's seeds; ``kgrl_drake.kmp._checks.check_seed``)."""
    try:
        value = int(text)
    except ValueError:
        value = text
    try:
        return check_seed("--seed", value)
    except ValueError as err:
        raise argparse.ArgumentTypeError(err.reason) from None


def comma_subset(choices):
    """argparse type of a comma-separated, duplicate-free subset of ``choices``
    (``--methods kgrl,residual``), as a list in the order given."""
    choices = tuple(choices)

    def parse(text: str) -> list[str]:
        values = [v.strip() for v in text.split(",") if v.strip()]
        if not values or any(v not in choices for v in values):
            raise argparse.ArgumentTypeError(
                f"must be a comma-separated subset of {','.join(choices)}, got {text!r}")
        if len(set(values)) != len(values):
            raise argparse.ArgumentTypeError(f"has duplicates: {text!r}")
        return values

    return parse


def positive_number(text: str) -> float:
    """argparse type of a duration or a CPU count: a finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {value}")
    return value


def path_arg(text: str) -> Path:
    """argparse type of a file or folder option: a non-empty path (``--out ""`` would be
    the current folder, which a typo should not write into)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("must not be empty")
    return Path(text)


def name_arg(text: str) -> str:
    """argparse type of a name (a task, an env id): not empty (an empty one fell back to
    the default task)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("must not be empty")
    return text
