"""`kgrl sim --record` writes a meshcat HTML that opens in headless Chromium and is not blank.

It runs early in the suite (tests/commands): after the TQC training tests, headless Chromium
was seen to hang at start-up in the same pytest process (cause not found); a hung start is
retried below."""
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

CHROMIUM = "/usr/bin/chromium"


def _chromium() -> str:
    path = shutil.which("chromium") or (CHROMIUM if os.path.exists(CHROMIUM) else None)
    if path:
        return path
    if shutil.which("apt-get") and hasattr(os, "geteuid") and os.geteuid() == 0:
        subprocess.run(["apt-get", "install", "-y", "chromium"], check=False,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=900)
        path = shutil.which("chromium")
        if path:
            return path
        subprocess.run(["apt-get", "update"], check=False, stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL, timeout=600)
        subprocess.run(["apt-get", "install", "-y", "chromium"], check=False,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=900)
        path = shutil.which("chromium")
        if path:
            return path
    pytest.skip("chromium is not installed and could not be installed (need root + apt-get); "
                "install the Debian 'chromium' package to run this test")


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

    chromium = _chromium()
    shot = tmp_path / "shot.png"
    cmd = [chromium, "--headless", "--no-sandbox", "--disable-gpu",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           "--no-first-run", f"--user-data-dir={tmp_path / 'profile'}",
           f"--screenshot={shot}", "--window-size=800,600", "--virtual-time-budget=2000",
           html.as_uri()]
    # Should Chromium still hang at start-up on a loaded machine, a fresh start is the
    # remedy, not a longer wait. The screenshot itself takes 2-6 s.
    for attempt in range(3):
        try:
            # No terminal for the browser: own session, stdin closed (a child that touches
            # the controlling tty of a background job is stopped, which looks like a hang).
            subprocess.run(cmd, check=False, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL, timeout=60, cwd=tmp_path,
                           start_new_session=True)
            break
        except subprocess.TimeoutExpired:
            if attempt == 2:
                raise
    assert shot.exists(), "chromium wrote no screenshot"
    img = mpimg.imread(shot)[..., :3].astype(float)
    assert img.shape[:2] == (600, 800)
    assert img.std() > 0.05, f"screenshot looks blank (pixel std {img.std():.4f})"
    # The scene's coloured geometry (blue board, brass jack) must be drawn, not only the
    # grey background and grid.
    saturation = img.max(axis=2) - img.min(axis=2)
    assert np.count_nonzero(saturation > 0.25) > 2000, "no coloured geometry in the screenshot"
