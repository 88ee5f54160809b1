"""`kgrl sim --record`: written atomically, with the umask's mode, never truncating a saved one."""
from __future__ import annotations

import os
import resource
import stat

from cli_helpers import assert_one_line_error, run_kgrl

SIM = ("sim", "--task", "bnc", "--policy", "hold", "--nominal", "--duration", "0.1")
LIMIT = 1 << 20  # a recording of the BNC world is ~2.4 MB


def _umask_027():
    os.umask(0o027)


def _file_size_limit():
    resource.setrlimit(resource.RLIMIT_FSIZE, (LIMIT, LIMIT))


def test_failed_write_keeps_the_existing_recording(tmp_path):
    target = tmp_path / "bnc.html"
    proc = run_kgrl(*SIM, "--record", target, preexec_fn=_umask_027)
    assert proc.returncode == 0, proc.stderr
    saved = target.read_bytes()
    assert len(saved) > LIMIT
    assert stat.S_IMODE(target.stat().st_mode) == 0o640  # 0o666 & ~umask, like open()

    proc = run_kgrl(*SIM, "--record", target, preexec_fn=_file_size_limit)
    assert_one_line_error(proc, "sim", str(target), "File too large", "unchanged")
    assert target.read_bytes() == saved
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bnc.html"]  # no temp file left

    inode = target.stat().st_ino
    proc = run_kgrl(*SIM, "--record", target)   # an existing recording is replaced whole
    assert proc.returncode == 0, proc.stderr
    assert target.stat().st_ino != inode and target.stat().st_size > LIMIT
