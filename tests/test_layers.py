"""The package's layers: each imports only the layers above it (README, *Architecture*).

Every import in every module is read from the source (function-level imports too), so a
shortcut such as ``kmp`` reaching into ``tasks`` fails here, not in a review.
"""
from __future__ import annotations

import ast
from pathlib import Path

import kgrl_drake

PACKAGE = Path(kgrl_drake.__file__).parent

#: Rank of each top-level part of the package; a module may import its own rank or lower.
RANKS = {
    "fileio": 0, "overrides": 0, "resources": 0,    # helpers with no layer of their own
    "kmp": 1,                                        # pure math; Drake only for the QP
    "systems": 2,                                    # generic Drake LeafSystems
    "tasks": 3,                                      # one world per folder
    "envs": 4,                                       # the gym adapter and registry
    "rl": 5,                                         # training on SB3
    "figures": 6,                                    # figures of trained runs and worlds
    "commands": 7, "cli": 7, "benchmarks": 7,        # the kgrl CLI and its benches
}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imported(path: Path, module: str):
    """The kgrl_drake modules that ``path`` imports (``from kgrl_drake import x`` -> x)."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target == "kgrl_drake":
                yield from (f"kgrl_drake.{a.name}" for a in node.names)
            else:
                yield target


def _rank(module: str) -> int | None:
    parts = module.split(".")
    return RANKS.get(parts[1]) if parts[0] == "kgrl_drake" and len(parts) > 1 else None


def test_every_module_imports_only_the_layers_above_it():
    # benchmarks/ is linked into the package (a folder link, which rglob does not enter).
    modules = sorted(PACKAGE.rglob("*.py")) + sorted((PACKAGE / "benchmarks").glob("*.py"))
    assert len(modules) > 50 and any(p.parent.name == "benchmarks" for p in modules)
    wrong, unranked = [], set()
    for path in modules:
        module = _module_name(path)
        own = _rank(module)
        if own is None:
            if module != "kgrl_drake":
                unranked.add(module.split(".")[1])
            continue
        for target in _imported(path, module):
            rank = _rank(target)
            if target.startswith("kgrl_drake.") and rank is None:
                unranked.add(target.split(".")[1])
            elif rank is not None and rank > own:
                wrong.append(f"{module} imports {target}")
    assert not unranked, f"parts of the package with no layer in RANKS: {sorted(unranked)}"
    assert not wrong, "\n".join(wrong)


def test_the_check_sees_a_violation(tmp_path):
    """The reader resolves relative and package imports, so the test above can fail."""
    fake = PACKAGE / "kmp" / "gmm.py"
    source = "from ..tasks import bnc\nfrom kgrl_drake import rl\nimport kgrl_drake.envs\n"
    path = tmp_path / "kgrl_drake" / "kmp" / "gmm.py"
    path.parent.mkdir(parents=True)
    path.write_text(source)
    # Resolve as if the file sat where gmm.py does.
    found = list(_imported(path, "kgrl_drake.kmp.gmm"))
    assert found == ["kgrl_drake.tasks", "kgrl_drake.rl", "kgrl_drake.envs"]
    assert all(_rank(t) > _rank(_module_name(fake)) for t in found)
