"""Atomic file writes (standard library only, so every layer can import it).

A file is written to a temporary file in the target's own folder and renamed over the
target (``os.replace`` is atomic on POSIX), so a kill, a full disk or an exception during
the write leaves the previous file untouched and no temporary behind.

``tempfile.mkstemp`` creates its file with mode 0600. The result gets the mode an
ordinary ``open(path, "w")`` would give: the existing target's mode, or 0666 minus the
process umask for a new file.
"""
from __future__ import annotations

import contextlib
import os
import stat
import tempfile
from pathlib import Path
from typing import Iterator


def _current_umask() -> int:
    # os.umask can only be read by setting it; set it straight back.
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _target_mode(path: Path) -> int:
    try:
        return stat.S_IMODE(path.stat().st_mode)
    except FileNotFoundError:
        return 0o666 & ~_current_umask()


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it is renamed over ``path``.

    For writers that want a file name (``np.savez``, ``model.save``): the temporary keeps
    ``path``'s suffix. On an exception the temporary is removed and ``path`` is untouched.
    """
    path = Path(path)
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=f".tmp{path.suffix}",
                                        dir=path.parent)
    except OSError as err:  # name the file asked for, not the temporary's random name
        raise type(err)(err.errno, f"{err.strerror} (cannot create a file in {path.parent})",
                        str(path)) from None
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        os.chmod(tmp, _target_mode(path))
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (the folder must exist)."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically (the folder must exist)."""
    atomic_write_bytes(path, text.encode("utf-8"))
