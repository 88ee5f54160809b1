"""`kgrl sim --record` writes a meshcat HTML that opens in headless Chromium and is not blank.

Chromium is given no ``--virtual-time-budget``: that flag is what made it hang. Measured
on the shared 2-core machine, each start from a fresh Python process (no pytest, no TQC):
in the same 10-minute window at load 6-12, 8 of 10 starts with ``--virtual-time-budget``
hung (the page rendered, then every Chromium process slept in poll/futex with no CPU use:
virtual time had stopped advancing, so the budget never ran out), 2 of 9 with the page's
endless requestAnimationFrame loop capped at 30 frames, and 0 of 12 without the flag
(0 of 32 over the session). It was seen "after the TQC tests" because those load the
machine. Ruled out: inherited descriptors (subprocess closes them), signal dispositions
(SigBlk 0 in every Chromium process; SigIgn only the SIGPIPE Chromium sets itself), the
process group (own session already), /dev/shm (25 GB free). The recording is inline
``data:`` URLs, so the scene is drawn when the page has loaded and the screenshot needs
no virtual time."""
import subprocess
import sys

import numpy as np

from system_packages import require

def test_recorded_html_renders_in_headless_chromium(tmp_path):
    import matplotlib.image as mpimg

    html = tmp_path / "bnc.html"
    # Record in a child process, so that no live Meshcat server of this process is around
    # while Chromium opens the file: with one, headless Chromium often hung for minutes.
    subprocess.run([sys.executable, "-m", "kgrl_drake.cli", "sim", "--task", "bnc",
                    "--policy", "hold", "--nominal", "--duration", "0.2", "--record", str(html)],
                   check=True, stdout=subprocess.DEVNULL, timeout=300)
    text = html.read_text()
    assert len(text) > 100_000 and "<html" in text.lower()

    chromium = require("chromium")
    shot = tmp_path / "shot.png"
    cmd = [chromium, "--headless", "--no-sandbox", "--disable-gpu",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           "--no-first-run", f"--user-data-dir={tmp_path / 'profile'}",
           f"--screenshot={shot}", "--window-size=800,600", html.as_uri()]
    # No terminal for the browser: own session, stdin closed (a child that touches the
    # controlling tty of a background job is stopped). One start, no retry: 2-3 s.
    subprocess.run(cmd, check=False, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL, timeout=120, cwd=tmp_path, start_new_session=True)
    assert shot.exists(), "chromium wrote no screenshot"
    img = mpimg.imread(shot)[..., :3].astype(float)
    assert img.shape[:2] == (600, 800)
    assert img.std() > 0.05, f"screenshot looks blank (pixel std {img.std():.4f})"
    # The scene's coloured geometry (blue board, brass jack) must be drawn, not only the
    # grey background and grid.
    saturation = img.max(axis=2) - img.min(axis=2)
    assert np.count_nonzero(saturation > 0.25) > 2000, "no coloured geometry in the screenshot"
