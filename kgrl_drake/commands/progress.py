"""Progress bars for long commands: tqdm on stderr, only for a person watching.

A bar is drawn when stderr is a terminal and ``--quiet`` is not given; piped or logged
output (CI, ``make test``, ``--json`` consumers) stays free of carriage-return noise.
"""
from __future__ import annotations

import io
import os
import sys


def add_quiet_argument(parser) -> None:
    parser.add_argument("--quiet", action="store_true", help="no progress bar on stderr")


def progress_bar(total: float, desc: str, *, quiet: bool = False, unit: str = "it",
                 stream=None):
    """A tqdm bar of ``total`` units on ``stream`` (stderr); disabled unless a TTY."""
    from tqdm import tqdm

    stream = sys.stderr if stream is None else stream
    return tqdm(total=total, desc=desc, unit=unit, file=stream,
                disable=not wants_progress(quiet, stream), leave=False, **_size(stream))


def wants_progress(quiet: bool, stream=None) -> bool:
    """Whether to draw a bar: not ``--quiet`` and ``stream`` (stderr) is a terminal."""
    stream = sys.stderr if stream is None else stream
    return not quiet and hasattr(stream, "isatty") and stream.isatty()


def _size(stream) -> dict:
    # A terminal that reports no size (a fresh pty, some CI consoles) makes tqdm draw
    # nothing: no width for the bar and zero rows to put it on.
    try:
        columns, rows = os.get_terminal_size(stream.fileno())
    except (OSError, ValueError, AttributeError, io.UnsupportedOperation):
        columns = rows = 0
    return {"ncols": columns if columns >= 20 else 80, "nrows": rows if rows >= 1 else 24}
