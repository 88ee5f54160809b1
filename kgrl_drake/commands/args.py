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
