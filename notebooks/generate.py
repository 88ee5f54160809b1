"""Build the project's notebooks from their cells, execute them, and save them with outputs.

    python notebooks/generate.py [NAME ...] [--no-execute]

The notebooks are generated, not hand-edited: each ``cells_<NAME>.py`` beside this file
holds ``CELLS``, a list of ``("md" | "code", source)``. The saved notebooks carry their
executed outputs (figures as PNG), so they read on a repository page before anyone runs
them; ``tests/test_notebooks.py`` checks that the saved code is this generator's and that
re-executing gives the same kinds of output.
"""
from __future__ import annotations

import argparse
import importlib.util
import os
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
NAMES = ("01_lc_ns_kmp", "02_narrow_passage", "03_bnc_diagram")
KERNELSPEC = {"name": "python3", "display_name": "Python 3", "language": "python"}
# Figures render inline as PNG; a suite-wide MPLBACKEND=Agg would silently drop them.
INLINE_BACKEND = "module://matplotlib_inline.backend_inline"


def notebook_path(name: str) -> Path:
    return HERE / f"{name}.ipynb"


def cells(name: str) -> list[tuple[str, str]]:
    if name not in NAMES:
        raise ValueError(f"name: expected one of {list(NAMES)}, got {name!r}")
    spec = importlib.util.spec_from_file_location(f"cells_{name}", HERE / f"cells_{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return list(module.CELLS)


def build(name: str):
    """The notebook ``name`` without outputs."""
    import nbformat

    nb = nbformat.v4.new_notebook(metadata={"kernelspec": KERNELSPEC})
    for kind, source in cells(name):
        nb.cells.append(nbformat.v4.new_markdown_cell(source) if kind == "md"
                        else nbformat.v4.new_code_cell(source))
    return nb


def execute(nb, *, timeout: int = 600):
    """Run ``nb`` in a fresh kernel in an empty temporary folder; outputs are stored in it."""
    import nbclient

    previous = os.environ.get("MPLBACKEND")
    os.environ["MPLBACKEND"] = INLINE_BACKEND
    try:
        with tempfile.TemporaryDirectory() as folder:
            nbclient.NotebookClient(nb, timeout=timeout, kernel_name="python3",
                                    resources={"metadata": {"path": folder}}).execute()
    finally:
        if previous is None:
            os.environ.pop("MPLBACKEND", None)
        else:
            os.environ["MPLBACKEND"] = previous
    for cell in nb.cells:  # wall-clock stamps would make every regeneration a diff
        cell.get("metadata", {}).pop("execution", None)
    return nb


def save(nb, path: Path) -> Path:
    """Write ``nb`` atomically (a temporary file beside ``path``, then a rename)."""
    import nbformat

    from kgrl_drake.fileio import atomic_path

    with atomic_path(path) as tmp:
        nbformat.write(nb, tmp)
    return path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", metavar="NAME",
                        help=f"notebooks to build (default: all of {', '.join(NAMES)})")
    parser.add_argument("--no-execute", action="store_true", help="save without outputs")
    args = parser.parse_args(argv)
    for name in args.names or NAMES:
        nb = build(name)
        if not args.no_execute:
            execute(nb)
        print(f"wrote {save(nb, notebook_path(name))}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
