"""Atomic writes: the old file survives a failed write, and new files get the umask's mode."""
from __future__ import annotations

import os
import stat

import numpy as np
import pytest

from kgrl_drake import fileio


@pytest.fixture
def umask_027():
    old = os.umask(0o027)
    yield
    os.umask(old)


def mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def test_new_files_get_the_umask_mode_and_existing_ones_keep_theirs(tmp_path, umask_027):
    path = tmp_path / "a.txt"
    fileio.atomic_write_text(path, "one")
    assert path.read_text() == "one" and mode(path) == 0o640  # 0666 & ~027, not mkstemp's 0600
    path.chmod(0o604)
    fileio.atomic_write_bytes(path, b"two")
    assert path.read_bytes() == b"two" and mode(path) == 0o604


def test_a_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path, monkeypatch):
    path = tmp_path / "episodes.csv"
    fileio.atomic_write_text(path, "old\n")

    def boom(src, dst):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(fileio.os, "replace", boom)
    with pytest.raises(OSError, match="No space left"):
        fileio.atomic_write_text(path, "new\n")
    assert path.read_text() == "old\n"
    assert list(tmp_path.iterdir()) == [path]
    with pytest.raises(RuntimeError):
        with fileio.atomic_path(tmp_path / "x.zip") as tmp:
            assert tmp.suffix == ".zip" and tmp.parent == tmp_path
            raise RuntimeError("writer failed")
    assert list(tmp_path.iterdir()) == [path]


def test_saved_demonstrations_honour_the_umask(tmp_path, umask_027):
    from kgrl_drake.kmp import Demonstrations

    demos = Demonstrations(np.tile(np.linspace(0, 1, 5), (2, 1)), np.zeros((2, 5, 2)))
    for name in ("d.npz", "d.csv"):
        demos.save(tmp_path / name)
        assert mode(tmp_path / name) == 0o640, name


def test_a_file_that_cannot_be_created_is_named_not_its_temporary(tmp_path):
    missing = tmp_path / "no" / "such" / "folder" / "run.csv"
    with pytest.raises(FileNotFoundError) as info:
        fileio.atomic_write_text(missing, "x")
    assert info.value.filename == str(missing)
    assert "cannot create a file in" in info.value.strerror and str(missing.parent) in info.value.strerror
