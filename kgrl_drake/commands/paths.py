"""Checks on the files a command reads and writes, done before any long work starts.

A command that would simulate for a minute and then fail to save its result checks its
output path first: the folder exists or can be created, it is writable by this user, the
target is not a folder, and its suffix is one the command writes. Every failure is a
``PathError`` (a ``ValueError``) whose message starts with the option's name.
"""
from __future__ import annotations

import os
from pathlib import Path


class PathError(ValueError):
    """An input or output path is unusable; the message starts with the option's name."""


def _nearest_existing(path: Path) -> Path:
    for candidate in (path, *path.parents):
        if candidate.exists():
            return candidate
    return Path(".")


def writable_file(path: str | os.PathLike, option: str, suffixes: tuple[str, ...]) -> Path:
    """``path`` as an output file: right suffix, not a folder, its folder writable.

    The folder need not exist yet (it is created on write), but its nearest existing
    ancestor must be a folder this user can write into. An existing file is fine: the
    commands replace it atomically, so a failed write leaves it as it was.
    """
    path = Path(path)
    if path.suffix.lower() not in suffixes:
        if path.name.lower() in suffixes:  # ".html": a suffix with no name (Path says no suffix)
            raise PathError(f"{option}: {str(path)!r} needs a file name before {path.name}")
        raise PathError(f"{option}: {str(path)!r} must end in {' or '.join(suffixes)}")
    if path.is_dir():
        raise PathError(f"{option}: {path} is a folder, expected a file name")
    _check_folder(path.parent, option, path)  # a rename needs only the folder writable
    return path


def writable_dir(path: str | os.PathLike, option: str) -> Path:
    """``path`` as an output folder: a folder (or creatable as one) this user can write."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise PathError(f"{option}: {path} is a file, expected a folder")
    _check_folder(path, option, path)
    return path


def _check_folder(folder: Path, option: str, target: Path) -> None:
    base = _nearest_existing(folder)
    if not base.is_dir():
        raise PathError(f"{option}: {target} is inside {base}, which is a file")
    if not os.access(base, os.W_OK | os.X_OK):
        raise PathError(f"{option}: cannot write in {base} (permission denied)")


def readable_file(path: str | os.PathLike, option: str) -> Path:
    """``path`` as an input file: exists, is a file, readable."""
    path = Path(path)
    if not path.exists():
        raise PathError(f"{option}: {path} does not exist")
    if path.is_dir():
        raise PathError(f"{option}: {path} is a folder, expected a file")
    if not os.access(path, os.R_OK):
        raise PathError(f"{option}: cannot read {path} (permission denied)")
    return path


def load_demonstrations(path: str | os.PathLike, option: str, outputs: tuple[str, ...] | None = None):
    """``Demonstrations.load`` with the option and file named in any error it raises.

    numpy reports a truncated ``.npz`` as a zip, pickle or EOF error without the file's
    name; those become a ``PathError`` that says which file could not be read. With
    ``outputs`` (the task's output names) the file must have that many outputs.
    """
    import pickle
    import zipfile

    from kgrl_drake.kmp import Demonstrations

    path = readable_file(path, option)
    try:
        demos = Demonstrations.load(path)
    except (ValueError, OSError, EOFError, KeyError, zipfile.BadZipFile,
            pickle.UnpicklingError) as err:
        text = " ".join(str(err).split()) or type(err).__name__
        where = "" if str(path) in text else f" {path}"
        raise PathError(f"{option}{where}: not a readable demonstrations file ({text})") from err
    if outputs is not None and demos.n_outputs != len(outputs):
        raise PathError(f"{option}: expected {len(outputs)} outputs [{' '.join(outputs)}], "
                        f"got {demos.n_outputs}")
    return demos
