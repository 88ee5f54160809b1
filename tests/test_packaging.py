"""The package is self-contained: the wheel carries the models, scenarios,
hyperparameters and benchmark scripts, and an installed copy finds them without the
repository (through kgrl_drake.resources / importlib.resources)."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from kgrl_drake import resources

REPO = Path(__file__).resolve().parents[1]
# What the wheel must carry from each top-level data folder.
SHIPPED = {"models": ("package.xml", "**/*.sdf", "**/*.obj"), "diagrams": ("*.yaml",),
           "hyperparams": ("*.yml",), "benchmarks": ("bench_*.py",)}
# Build outputs and local state that must not travel into the build copy.
_NOT_SOURCE = shutil.ignore_patterns(".git", ".venv", "out", "runs", "build", "*.egg-info",
                                     "__pycache__", ".pytest_cache", ".hypothesis")


def _shipped_files() -> list[str]:
    """``folder/relative/path`` of every data file the repository holds."""
    out = set()
    for folder, patterns in SHIPPED.items():
        for pattern in patterns:
            out |= {f"{folder}/{p.relative_to(REPO / folder)}" for p in (REPO / folder).glob(pattern)}
    return sorted(out)


def test_resources_resolve_to_the_top_level_folders():
    for folder in resources.DATA_FOLDERS:
        assert resources.data_dir(folder).resolve() == (REPO / folder).resolve()
    assert resources.models_package_xml().read_text().count("<name>kgrl_drake_models</name>") == 1
    assert resources.scenario_path("narrow_passage").name == "narrow_passage.yaml"
    assert {"kmp", "narrow-passage"} <= set(resources.benchmark_names())
    assert resources.benchmark_path("narrow-passage").name == "bench_narrow_passage.py"
    with pytest.raises(FileNotFoundError, match="scenario 'nowhere.yaml' not found"):
        resources.scenario_path("nowhere")
    with pytest.raises(ValueError, match="folder: expected one of"):
        resources.data_dir("notebooks")


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """Build the wheel offline from a copy of the source tree (the build writes into the
    tree it builds)."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    shutil.copytree(REPO, src, symlinks=True, ignore=_NOT_SOURCE)
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
                    "--quiet", "--wheel-dir", str(tmp / "dist"), str(src)],
                   check=True, capture_output=True, text=True)
    (path,) = (tmp / "dist").glob("kgrl_drake-*.whl")
    return path


@pytest.mark.slow
def test_wheel_carries_the_data_and_the_metadata(wheel):
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        metadata = next(z.read(n).decode() for n in names if n.endswith(".dist-info/METADATA"))
        entry_points = next(z.read(n).decode() for n in names
                            if n.endswith(".dist-info/entry_points.txt"))
    missing = [f for f in _shipped_files() if f"kgrl_drake/{f}" not in names]
    assert not missing, missing
    modules = {str(p.relative_to(REPO)) for p in (REPO / "kgrl_drake").rglob("*.py")
               if p.resolve().is_relative_to((REPO / "kgrl_drake").resolve())}
    assert modules <= names
    assert not [n for n in names if n.startswith(("tests/", "notebooks/", "models/"))]
    assert "License-Expression: BSD-3-Clause" in metadata
    assert "kgrl = kgrl_drake.cli:main" in entry_points


@pytest.mark.slow
def test_installed_wheel_runs_without_the_repository(wheel, tmp_path):
    """Install the wheel (dependencies from this environment) and use it from another
    folder: the scenarios, models and both tasks' envs come from the installed package, and
    ``kgrl sim --task bnc`` runs a scripted insertion."""
    site = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--quiet",
                    "--target", str(site), str(wheel)], check=True, capture_output=True)
    code = (
        "import kgrl_drake, numpy as np\n"
        "from pathlib import Path\n"
        "from kgrl_drake import resources\n"
        "from kgrl_drake.envs import make_env\n"
        "from pydrake.multibody.parsing import PackageMap\n"
        f"assert Path(kgrl_drake.__file__).is_relative_to({str(site)!r}), kgrl_drake.__file__\n"
        "PackageMap().AddPackageXml(str(resources.models_package_xml()))\n"
        "env = make_env('narrow-passage', 'kgrl', seed=0)\n"
        "obs, info = env.reset(seed=0)\n"
        "obs, r, term, trunc, info = env.step(np.zeros(2, np.float32))\n"
        "from kgrl_drake.tasks.bnc.demonstrations import kinematic_demonstrations\n"
        "bnc = make_env('bnc', 'kgrl', seed=0, demonstrations=kinematic_demonstrations())\n"
        "bnc_obs, _ = bnc.reset(seed=0)\n"
        "bnc_obs, r, term, trunc, info = bnc.step(np.zeros(6, np.float32))\n"
        "assert not term and np.isfinite(r), (term, r)\n"
        "print('ok', obs.shape, bnc_obs.shape, resources.scenario_path('narrow_passage'),\n"
        "      resources.scenario_path('bnc_insertion'))\n")
    env = {**os.environ, "PYTHONPATH": str(site)}
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.startswith("ok (3,) (") and str(site) in out.stdout
    assert out.stdout.count(str(site)) == 2, out.stdout
    sim = subprocess.run([sys.executable, "-m", "kgrl_drake.cli", "sim", "--task", "bnc",
                          "--policy", "scripted", "--seed", "3", "--json"], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=300)
    assert sim.returncode == 0, sim.stderr[-2000:]
    result = json.loads(sim.stdout.strip().splitlines()[-1])
    assert result["locked"] and result["success"] and not result["collision"], result
