"""Running the `kgrl` command as a user would: a child process, optionally as another user."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
NOBODY = 65534


def kgrl_env(**extra) -> dict:
    env = {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1",
           "OPENBLAS_NUM_THREADS": "1", "MPLBACKEND": "Agg", **extra}
    env.pop("KGRL_DEBUG", None)
    return env


def run_kgrl(*args, user: int | None = None, preexec_fn=None, timeout: float = 300,
             **env_extra) -> subprocess.CompletedProcess:
    """``python -m kgrl_drake.cli ARGS`` in a child; ``user``: run as that uid/gid with no
    supplementary groups (root ignores file modes, so permission tests need another user)."""
    cmd = [sys.executable, "-m", "kgrl_drake.cli", *map(str, args)]
    env = kgrl_env(**env_extra)
    if user is not None:
        home = tempfile.mkdtemp(prefix="kgrl-home-")
        os.chown(home, user, user)
        env.update(HOME=home, MPLCONFIGDIR=home)
        cmd = [shutil.which("setpriv"), f"--reuid={user}", f"--regid={user}", "--clear-groups",
               *cmd]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env,
                          cwd=REPO, preexec_fn=preexec_fn, stdin=subprocess.DEVNULL)


def assert_one_line_error(proc: subprocess.CompletedProcess, command: str, *fragments: str,
                          status: int = 2) -> str:
    """The command failed with ``status`` and exactly one stderr line naming the fragments."""
    err = proc.stderr.strip()
    assert proc.returncode == status, (proc.returncode, proc.stdout, err)
    assert "Traceback" not in err, err
    lines = [ln for ln in err.splitlines() if not ln.startswith("INFO:drake:")]
    assert len(lines) == 1, err
    assert lines[0].startswith(f"kgrl {command}: error: "), lines[0]
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])
    return lines[0]


def can_switch_user() -> bool:
    return hasattr(os, "geteuid") and os.geteuid() == 0 and shutil.which("setpriv") is not None
