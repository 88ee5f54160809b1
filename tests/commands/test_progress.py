"""Progress on long commands: drawn on a terminal's stderr, never into pipes or with --quiet."""
from __future__ import annotations

import io
import os
import pty
import subprocess
import sys
import threading

from cli_helpers import REPO, kgrl_env
from kgrl_drake.commands.progress import progress_bar


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_bar_only_on_a_terminal_and_never_with_quiet():
    for stream, quiet, drawn in ((Terminal(), False, True), (io.StringIO(), False, False),
                                 (Terminal(), True, False)):
        with progress_bar(3, "simulating", quiet=quiet, stream=stream, unit="s") as bar:
            bar.update(3)
        assert ("simulating" in stream.getvalue()) == drawn, (quiet, stream.getvalue())


def _run_with_terminal_stderr(*args) -> tuple[int, str, str]:
    """Run ``kgrl ARGS`` with stderr on a pseudo-terminal, stdout on a pipe."""
    master, slave = pty.openpty()
    chunks: list[bytes] = []

    def read_terminal():  # concurrently: Linux drops unread pty data once the child exits
        while True:
            try:
                data = os.read(master, 65536)
            except OSError:  # EIO: the child's end is closed
                return
            if not data:
                return
            chunks.append(data)

    reader = threading.Thread(target=read_terminal, daemon=True)
    reader.start()
    proc = subprocess.Popen([sys.executable, "-m", "kgrl_drake.cli", *args], cwd=REPO,
                            env=kgrl_env(), stdout=subprocess.PIPE, stderr=slave,
                            stdin=subprocess.DEVNULL, text=True)
    os.close(slave)
    stdout = proc.communicate(timeout=300)[0]
    reader.join(timeout=10)
    os.close(master)
    return proc.returncode, stdout, b"".join(chunks).decode(errors="replace")


def test_kgrl_run_shows_its_stages_on_a_terminal(tmp_path):
    status, stdout, terminal = _run_with_terminal_stderr("run", "--only", "fig2",
                                                         "--out", str(tmp_path / "a"))
    assert status == 0 and "fig2_a1.png" in stdout
    assert "kgrl run" in terminal and "stage/s" in terminal  # tqdm: "0/1 [..., ?stage/s]"
    assert "stage/s" not in stdout   # the bar is not part of the output
    status, stdout, terminal = _run_with_terminal_stderr("run", "--only", "fig2", "--quiet",
                                                         "--out", str(tmp_path / "b"))
    assert status == 0 and "stage/s" not in terminal
