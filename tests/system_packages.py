"""Debian packages some tests need (headless Chromium, graphviz): found, installed, or skipped.

``make test`` runs as root on a fresh machine, where ``apt-get install`` provides them; a
machine without root or apt skips those tests with the reason, it does not fail them.
"""
from __future__ import annotations

import os
import shutil
import subprocess

import pytest


def _apt_install(package: str) -> None:
    for step in (["apt-get", "install", "-y", package], ["apt-get", "update"],
                 ["apt-get", "install", "-y", package]):
        subprocess.run(step, check=False, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                       timeout=900)
        if step[1] == "install" and shutil.which(_BINARIES[package]):
            return


_BINARIES = {"chromium": "chromium", "graphviz": "dot"}


def require(package: str) -> str:
    """The path of ``package``'s program (``chromium``, ``graphviz`` → ``dot``), installing
    the Debian package with apt when run as root; otherwise skip with the reason."""
    binary = _BINARIES[package]
    path = shutil.which(binary)
    if path is None and shutil.which("apt-get") and hasattr(os, "geteuid") and os.geteuid() == 0:
        _apt_install(package)
        path = shutil.which(binary)
    if path is None:
        pytest.skip(f"{binary} is not installed and could not be installed (needs root and "
                    f"apt-get): install the Debian {package!r} package to run this test")
    return path
