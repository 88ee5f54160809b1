"""Shared bits of the RL tests: the toy task spec, its YAML, subprocess environments."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
TOY_TASK = "toy_env:make_toy_env"
TOY_YAML = HERE / "toy_tqc.yml"
NOBODY = 65534


def subprocess_env() -> dict[str, str]:
    """The environment for a `kgrl` subprocess that must import ``toy_env`` and this checkout."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(HERE), str(REPO), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return env


def kgrl_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "kgrl_drake.cli", *args]


def world_readable_dir() -> Path:
    """A fresh folder in the system temp dir that another user can enter (pytest's are 0700)."""
    path = Path(tempfile.mkdtemp(prefix="kgrl-rl-"))
    path.chmod(0o755)
    home = path / "home"
    home.mkdir()
    home.chmod(0o777)
    return path


def as_unprivileged_user(cmd: list[str], home: Path) -> subprocess.CompletedProcess:
    """Run ``cmd`` as a user file modes apply to: root ignores them, so root drops to nobody."""
    env = subprocess_env()
    env.update(HOME=str(home / "home"), MPLCONFIGDIR=str(home / "home"))
    if os.geteuid() == 0:
        setpriv = shutil.which("setpriv")
        if setpriv is None:
            raise RuntimeError("running as root without setpriv: cannot test file modes")
        cmd = [setpriv, f"--reuid={NOBODY}", f"--regid={NOBODY}", "--clear-groups", *cmd]
    return subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=120)
