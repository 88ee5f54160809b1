"""The BNC scenario: ``diagrams/bnc_insertion.yaml`` loaded and validated.

Every error names the offending field with its dotted path (``plant.time_step``,
``uncertainty.xy_sigma`` ...), so a typo in the YAML is found at load time, not as a
Drake exception halfway through a simulation.
"""
from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any

import yaml

REPO_ROOT = Path(__file__).resolve().parents[3]
DEFAULT_SCENARIO = REPO_ROOT / "diagrams" / "bnc_insertion.yaml"
MODELS_PACKAGE_XML = REPO_ROOT / "models" / "package.xml"

APPROXIMATIONS = ("sap", "lagged", "similar")
CONTACT_MODELS = ("point", "hydroelastic", "hydroelastic_with_fallback")
DRIVERS = ("gantry", "arm")


class ScenarioError(ValueError):
    """A scenario field is missing or invalid; the message starts with the field path."""


def _get(d: dict, path: str) -> Any:
    node: Any = d
    for key in path.split("."):
        if not isinstance(node, dict) or key not in node:
            raise ScenarioError(f"scenario field '{path}': missing")
        node = node[key]
    return node


def _number(d: dict, path: str, *, positive: bool = False, nonneg: bool = False) -> float:
    v = _get(d, path)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ScenarioError(f"scenario field '{path}': expected a finite number, got {v!r}")
    if positive and v <= 0:
        raise ScenarioError(f"scenario field '{path}': must be > 0, got {v!r}")
    if nonneg and v < 0:
        raise ScenarioError(f"scenario field '{path}': must be >= 0, got {v!r}")
    return float(v)


def _vector(d: dict, path: str, n: int, *, positive: bool = False,
            nonneg: bool = False) -> list[float]:
    v = _get(d, path)
    if not isinstance(v, (list, tuple)) or len(v) != n:
        raise ScenarioError(f"scenario field '{path}': expected a list of {n} numbers, got {v!r}")
    out = []
    for i, x in enumerate(v):
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            raise ScenarioError(f"scenario field '{path}[{i}]': expected a finite number, got {x!r}")
        if positive and x <= 0:
            raise ScenarioError(f"scenario field '{path}[{i}]': must be > 0, got {x!r}")
        if nonneg and x < 0:
            raise ScenarioError(f"scenario field '{path}[{i}]': must be >= 0, got {x!r}")
        out.append(float(x))
    return out


def _choice(d: dict, path: str, choices: tuple[str, ...]) -> str:
    v = _get(d, path)
    if v not in choices:
        raise ScenarioError(f"scenario field '{path}': expected one of {list(choices)}, got {v!r}")
    return v


def validate_scenario(scenario: dict) -> dict:
    """Check every field the builder reads; return a deep copy. Raises ScenarioError."""
    if not isinstance(scenario, dict):
        raise ScenarioError(f"scenario: expected a mapping, got {type(scenario).__name__}")
    s = copy.deepcopy(scenario)
    _number(s, "plant.time_step", positive=True)
    if s["plant"]["time_step"] > 0.01:
        raise ScenarioError("scenario field 'plant.time_step': must be <= 0.01 s for contact, "
                            f"got {s['plant']['time_step']!r}")
    _choice(s, "plant.discrete_contact_approximation", APPROXIMATIONS)
    _choice(s, "plant.contact_model", CONTACT_MODELS)
    directives = _get(s, "directives")
    if not isinstance(directives, list) or not directives:
        raise ScenarioError("scenario field 'directives': expected a non-empty list of model "
                            "directives")
    for i, item in enumerate(directives):
        if not isinstance(item, dict) or len(item) != 1:
            raise ScenarioError(f"scenario field 'directives[{i}]': expected one directive "
                                f"(add_model, add_weld, ...), got {item!r}")
    for key in ("jack.parent_frame", "jack.child_frame"):
        if not isinstance(_get(s, key), str) or "::" not in _get(s, key):
            raise ScenarioError(f"scenario field '{key}': expected 'model::frame', "
                                f"got {_get(s, key)!r}")
    _vector(s, "jack.nominal_xy", 2)
    _number(s, "jack.nominal_yaw_deg")
    _number(s, "jack.mu", positive=True)
    _number(s, "uncertainty.xy_sigma", nonneg=True)
    _number(s, "uncertainty.yaw_sigma_deg", nonneg=True)
    lo, hi = _vector(s, "uncertainty.friction_scale", 2, positive=True)
    if lo > hi:
        raise ScenarioError("scenario field 'uncertainty.friction_scale': expected [low, high] "
                            f"with low <= high, got {[lo, hi]}")
    driver = _choice(s, "driver", DRIVERS)
    if driver == "gantry":
        _vector(s, "gantry.stiffness", 6, positive=True)
        _vector(s, "gantry.damping", 6, nonneg=True)
        _vector(s, "gantry.effort_limits", 6, positive=True)
    else:
        if not isinstance(_get(s, "arm.directives"), list):
            raise ScenarioError("scenario field 'arm.directives': expected a list")
        _vector(s, "arm.q_nominal", 7)
        _vector(s, "arm.stiffness", 6, positive=True)
        _vector(s, "arm.damping", 6, nonneg=True)
        _number(s, "arm.nullspace_stiffness", nonneg=True)
        _vector(s, "arm.torque_limits", 7, positive=True)
    _number(s, "lock.depth_tol", positive=True)
    _number(s, "lock.lateral_tol", positive=True)
    _number(s, "lock.tilt_tol_deg", positive=True)
    _number(s, "lock.angle_tol_deg", positive=True)
    _number(s, "lock.period", positive=True)
    _number(s, "monitor.force_threshold", positive=True)
    _number(s, "monitor.period", positive=True)
    _number(s, "monitor.wrench_cutoff_hz", positive=True)
    _number(s, "monitor.torque_cutoff_hz", positive=True)
    _vector(s, "monitor.joint_torque_thresholds", 7, positive=True)
    _number(s, "episode.duration", positive=True)
    from kgrl_drake.tasks.bnc.kgrl import KgrlSettings

    section = _get(s, "kgrl")
    try:
        KgrlSettings(**section)
    except TypeError as err:  # an unknown or missing key
        raise ScenarioError(f"scenario field 'kgrl': {err}") from None
    except ValueError as err:
        raise ScenarioError(f"scenario field '{str(err).split(':')[0]}': "
                            f"{str(err).split(':', 1)[1].strip()}") from None
    return s


def scenario_dict(scenario) -> dict:
    """The scenario as plain data (for hashing and saving)."""
    return copy.deepcopy(scenario)


def load_scenario(path: str | Path | None = None, **overrides: Any) -> dict:
    """Load and validate a BNC scenario (default ``diagrams/bnc_insertion.yaml``).

    ``overrides`` replace fields by dotted path with ``__`` for the dots, e.g.
    ``load_scenario(driver="gantry", episode__duration=4.0)``.
    """
    path = Path(path) if path is not None else DEFAULT_SCENARIO
    if not path.exists():
        raise FileNotFoundError(f"scenario file not found: {path}")
    with open(path) as f:
        scenario = yaml.safe_load(f)
    for key, value in overrides.items():
        keys = key.split("__")
        node = scenario
        for k in keys[:-1]:
            node = node.setdefault(k, {})
        node[keys[-1]] = value
    return validate_scenario(scenario)
