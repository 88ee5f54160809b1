"""The data kgrl_drake ships: models, scenarios, hyperparameters and benchmark scripts.

The repository keeps them at its top level (``models/``, ``diagrams/``, ``hyperparams/``,
``benchmarks/``); the package reaches them as ``kgrl_drake/<folder>`` (links in a source
checkout, copies in the wheel), so a source checkout, an editable install and
``pip install .`` all find them through ``importlib.resources``. Every lookup of a data
file goes through this module.
"""
from __future__ import annotations

from importlib.resources import files
from pathlib import Path

#: The top-level data folders the package ships.
DATA_FOLDERS = ("models", "diagrams", "hyperparams", "benchmarks")


def data_dir(folder: str) -> Path:
    """The directory of one of :data:`DATA_FOLDERS` inside the installed package."""
    if folder not in DATA_FOLDERS:
        raise ValueError(f"folder: expected one of {DATA_FOLDERS}, got {folder!r}")
    # A regular (unzipped) install: the Traversable is a real path, which Drake's parser
    # and the benchmark runner need.
    return Path(str(files("kgrl_drake").joinpath(folder)))


def _file(folder: str, name: str, what: str) -> Path:
    path = data_dir(folder) / name
    if not path.is_file():
        raise FileNotFoundError(f"{what} {name!r} not found in {data_dir(folder)}")
    return path


def models_package_xml() -> Path:
    """``models/package.xml``: registers ``package://kgrl_drake_models/...`` with a
    ``PackageMap`` (``parser.package_map().AddPackageXml(str(models_package_xml()))``)."""
    return _file("models", "package.xml", "model package")


def scenario_path(name: str) -> Path:
    """``diagrams/<name>.yaml``, e.g. ``scenario_path("narrow_passage")``."""
    return _file("diagrams", f"{name}.yaml", "scenario")


def benchmark_names() -> list[str]:
    """The benchmarks ``kgrl bench`` can run: ``bench_<name>.py`` → ``name`` (``_`` as ``-``)."""
    return sorted(p.stem[len("bench_"):].replace("_", "-")
                  for p in data_dir("benchmarks").glob("bench_*.py"))


def benchmark_path(name: str) -> Path:
    """``benchmarks/bench_<name>.py`` (``-`` read as ``_``)."""
    return _file("benchmarks", f"bench_{name.replace('-', '_')}.py", "benchmark")
