"""Execute every notebook the project ships; a cell that raises fails the test."""
from pathlib import Path

import pytest

NOTEBOOKS = ["01_lc_ns_kmp.ipynb", "02_narrow_passage.ipynb", "03_bnc_diagram.ipynb"]
NB_DIR = Path(__file__).resolve().parents[1] / "notebooks"


@pytest.mark.parametrize("name", NOTEBOOKS)
def test_notebook_executes(name, tmp_path, monkeypatch):
    import nbclient
    import nbformat

    path = NB_DIR / name
    assert path.exists(), f"notebook {name} is missing"
    nb = nbformat.read(path, as_version=4)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})
    client.execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if o.get("output_type") == "error"]
    assert not errors
