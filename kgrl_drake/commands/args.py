"""argparse pieces shared by the ``kgrl`` subcommands and the benchmark scripts."""
from __future__ import annotations

import argparse


class ArgumentParser(argparse.ArgumentParser):
    """argparse with kgrl's error form: ``<prog>: error: <message>`` on one line, exit
    status 2 (argparse itself prints the usage first). Subcommand parsers inherit it, and
    the benchmark scripts build theirs from it."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def seed_arg(text: str) -> int:
    """argparse type of a ``--seed``: a non-negative integer (numpy's and Drake's seeds)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer, got {value}")
    return value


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
