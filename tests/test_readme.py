"""The README's python blocks run as pasted: in order, in one session, in an empty folder."""
from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
BLOCK = re.compile(r"^```python\n(.*?)^```", re.S | re.M)

# Runs the blocks one after another in one namespace, as a reader pasting them into one
# interpreter would, and names the block that failed.
RUNNER = textwrap.dedent("""
    import json, sys, time, traceback
    blocks = json.load(open(sys.argv[1]))
    namespace = {"__name__": "__main__"}
    for i, code in enumerate(blocks, 1):
        start = time.process_time()
        try:
            exec(compile(code, f"README.md python block {i}", "exec"), namespace)
        except BaseException:
            traceback.print_exc()
            sys.exit(f"README python block {i} of {len(blocks)} failed:\\n{code}")
        print(f"block {i}: {time.process_time() - start:.1f} CPU s", file=sys.stderr)
""")


def python_blocks(text: str) -> list[str]:
    return [m.group(1) for m in BLOCK.finditer(text)]


def test_block_extraction_finds_every_python_block():
    text = "a\n```python\nx = 1\n```\n```bash\nls\n```\n```python\ny = x\n```\n"
    assert python_blocks(text) == ["x = 1\n", "y = x\n"]


def test_readme_python_blocks_run_in_an_empty_folder(tmp_path):
    import json

    blocks = python_blocks((REPO / "README.md").read_text())
    assert len(blocks) >= 5
    (tmp_path / "blocks.json").write_text(json.dumps(blocks))
    (tmp_path / "run_blocks.py").write_text(RUNNER)
    work = tmp_path / "empty"
    work.mkdir()
    proc = subprocess.run([sys.executable, str(tmp_path / "run_blocks.py"),
                           str(tmp_path / "blocks.json")], cwd=work, capture_output=True,
                          text=True, timeout=600,
                          env={**os.environ, "MPLBACKEND": "Agg"})
    assert proc.returncode == 0, proc.stderr[-4000:]
