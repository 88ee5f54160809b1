"""`kgrl record-demos`, driven as a person would: a websocket client speaking meshcat's protocol.

The client does what the browser does: it receives the ``set_control`` messages that build
the sliders and buttons, and sends back the messages their callbacks send (msgpack over
the websocket). Meshcat must only be called from the thread that owns it, so the test
cannot click through the Python API of the server process: it speaks the protocol.
"""
from __future__ import annotations

import asyncio
import queue
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from cli_helpers import REPO, kgrl_env

SLIDERS = ("x [mm]", "y [mm]", "z [mm]", "a_z [deg]", "a_y [deg]", "a_x [deg]")
BUTTONS = ("record", "stop", "finish")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


class Lines:
    """The command's stdout, line by line, read on a thread (its pipe must not fill)."""

    def __init__(self, stream):
        self.seen: list[str] = []
        self._queue: queue.Queue[str] = queue.Queue()
        threading.Thread(target=self._pump, args=(stream,), daemon=True).start()

    def _pump(self, stream):
        for line in stream:
            self._queue.put(line.rstrip("\n"))

    def wait_for(self, text: str, timeout: float = 120.0) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                line = self._queue.get(timeout=0.2)
            except queue.Empty:
                continue
            self.seen.append(line)
            if text in line:
                return line
        raise AssertionError(f"no {text!r} in the output within {timeout} s: {self.seen}")


async def _browser(port: int, lines: Lines) -> dict:
    """Build the controls from the server's messages, then record two demonstrations."""
    import msgpack
    import websockets

    controls: dict[str, dict] = {}
    async with websockets.connect(f"ws://localhost:{port}", max_size=None) as ws:
        while not all(name in controls for name in SLIDERS + BUTTONS):
            message = msgpack.unpackb(await asyncio.wait_for(ws.recv(), 60))
            if isinstance(message, dict) and message.get("type") == "set_control":
                controls[message["name"]] = message

        async def click(name: str):
            assert f"'type': 'button'" in controls[name]["callback"]
            await ws.send(msgpack.packb({"type": "button", "name": name}))

        async def slide(name: str, value: float):
            assert f"'type': 'slider'" in controls[name]["callback"]
            await ws.send(msgpack.packb({"type": "slider", "name": name, "value": value}))

        z0 = controls["z [mm]"]["value"]
        for k, (dz, dx) in enumerate(((4.0, 1.0), (6.0, -1.5))):
            await click("record")
            await asyncio.to_thread(lines.wait_for, "recording")
            await asyncio.sleep(0.3)
            await slide("z [mm]", z0 + dz)
            await slide("x [mm]", dx)
            await asyncio.sleep(1.5)   # real time: the plug follows the sliders
            await click("stop")
            await asyncio.to_thread(lines.wait_for, f"{k + 1} kept")
            await slide("z [mm]", z0)
            await slide("x [mm]", 0.0)
            await asyncio.sleep(1.0)
        await click("finish")
    return controls


def test_a_person_records_two_demonstrations_in_the_browser(tmp_path):
    from kgrl_drake.kmp import Demonstrations

    port, out = _free_port(), tmp_path / "my_demos.npz"
    proc = subprocess.Popen(
        [sys.executable, "-m", "kgrl_drake.cli", "record-demos", "--task", "bnc", "--out", out,
         "--port", str(port), "--samples", "50", "--keep-unlocked", "--driver", "gantry"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True,
        env=kgrl_env(), cwd=REPO)
    try:
        lines = Lines(proc.stdout)
        assert f"localhost:{port}" in lines.wait_for("Open http")
        controls = asyncio.run(_browser(port, lines))
        lines.wait_for("wrote 2 demonstrations")
        assert proc.wait(timeout=60) == 0, proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    demos = Demonstrations.load(out)
    assert (demos.n_demos, demos.n_samples, demos.n_outputs) == (2, 50, 6)
    z0 = controls["z [mm]"]["value"] * 1e-3
    # Each demonstration starts at rest and ends where its sliders put the plug.
    for m, (dz, dx) in enumerate(((4.0, 1.0), (6.0, -1.5))):
        np.testing.assert_allclose(demos.eta[m, 0, 2], z0, atol=3e-4)
        np.testing.assert_allclose(demos.eta[m, -1, [0, 2]], [dx * 1e-3, z0 + dz * 1e-3],
                                   atol=5e-4)
        assert 1.0 < demos.s[m, -1] < 4.0


def test_port_in_use_is_a_one_line_error(tmp_path):
    with socket.socket() as busy:
        busy.bind(("localhost", 0))
        busy.listen()
        port = busy.getsockname()[1]
        proc = subprocess.run(
            [sys.executable, "-m", "kgrl_drake.cli", "record-demos", "--task", "bnc",
             "--out", tmp_path / "d.npz", "--port", str(port), "--driver", "gantry"],
            capture_output=True, text=True, env=kgrl_env(), cwd=REPO, timeout=120)
    err = [ln for ln in proc.stderr.splitlines() if not ln.startswith("INFO:drake")]
    assert proc.returncode == 2 and len(err) == 1, proc.stderr
    assert err[0].startswith(f"kgrl record-demos: error: --port: meshcat could not listen on {port}")


@pytest.mark.parametrize("out", ["demos.txt", "folder"])
def test_bad_out_is_refused_before_meshcat_starts(tmp_path, out, capsys):
    from kgrl_drake import cli

    (tmp_path / "folder").mkdir()
    assert cli.main(["record-demos", "--task", "bnc", "--out", str(tmp_path / out)]) == 2
    assert capsys.readouterr().err.startswith("kgrl record-demos: error: --out:")
