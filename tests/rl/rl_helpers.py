"""Shared bits of the RL tests: the toy task spec, its YAML, a subprocess environment."""
from __future__ import annotations

import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
TOY_TASK = "toy_env:make_toy_env"
TOY_YAML = HERE / "toy_tqc.yml"


def subprocess_env() -> dict[str, str]:
    """The environment for a `kgrl` subprocess that must import ``toy_env``."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(HERE), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return env


def kgrl_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "kgrl_drake.cli", *args]
