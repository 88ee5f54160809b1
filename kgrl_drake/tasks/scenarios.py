"""Typed scenarios, loaded the Drake way (as ``manipulation.station.LoadScenario`` does).

A task declares its scenario as a tree of dataclasses in which every field has a default;
Drake's own config structs (``MultibodyPlantConfig``, ``ModelDirective``, ...) nest as they
are. :func:`load_scenario` builds an instance in three layers:

1. the dataclass defaults;
2. the task's YAML file, read by ``pydrake.common.yaml.yaml_load_typed`` (optionally the
   mapping under ``child_name``);
3. overrides: a nested mapping, or dotted ``key.sub=value`` strings (values parsed as YAML)
   turned into one by :func:`kgrl_drake.overrides.parse_overrides`, the syntax ``kgrl
   train --set`` uses for hyperparameters too. Drake's YAML merge rules apply: mappings
   and structs merge key by key, lists and scalars replace.

Types and unknown keys are the loader's business. Range checks live in each dataclass's
``__post_init__`` (so the defaults must pass them: the loader default-constructs every
struct it fills, list elements included); since the loader sets fields by attribute, Python runs them only on the
defaults, so :func:`load_scenario` runs them again, innermost first, on the loaded values.
Every failure is a one-line :class:`ScenarioError` that starts with the field's path,
e.g. ``narrow_passage.goal.tolerance: must be > 0, got -1.0``.
"""
import copy
import dataclasses
import math
import os
import re
import types
import typing
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import yaml
from pydrake.common.yaml import yaml_load, yaml_load_typed

from kgrl_drake.kmp.constraints import KINDS as CONSTRAINT_KINDS
from kgrl_drake.kmp.constraints import from_demonstrations
from kgrl_drake.overrides import parse_overrides

T = TypeVar("T")

# What pydrake's typed loader raises for a key it does not know or a value of the wrong
# shape (a RuntimeError names only the leaf; the others name nothing).
_LOADER_ERRORS = (RuntimeError, AssertionError, TypeError, ValueError, KeyError)


class ScenarioError(ValueError):
    """A scenario field is unknown, of the wrong type or out of range; the message starts
    with the field's dotted path."""


# ---- loading -------------------------------------------------------------------------------
def load_scenario(schema: type[T], *, filename: str | Path | None = None,
                  child_name: str | None = None, defaults: T | None = None,
                  overrides: Mapping[str, Any] | Iterable[str] | None = None) -> T:
    """Load a ``schema`` instance: ``defaults`` (or ``schema()``), then the YAML file
    ``filename`` (its ``child_name`` mapping if given), then ``overrides`` (a nested
    mapping or ``key.sub=value`` strings), then every ``__post_init__`` check.

    Errors name the field path, rooted at ``child_name``: a missing file raises
    ``FileNotFoundError``, anything else :class:`ScenarioError`.
    """
    root = child_name or ""
    result = copy.deepcopy(defaults) if defaults is not None else schema()
    if filename is not None:
        if not isinstance(filename, (str, os.PathLike)):
            raise ScenarioError(f"scenario: expected a YAML path or a {schema.__name__}, got "
                                f"{type(filename).__name__} {filename!r}")
        filename = Path(filename)
        if filename.is_dir():
            raise ScenarioError(f"scenario: {filename} is a folder, expected a YAML file")
        if not filename.is_file():
            raise FileNotFoundError(f"scenario file not found: {filename}")
        try:
            result = yaml_load_typed(schema=schema, filename=str(filename),
                                     child_name=child_name, defaults=result)
        except _LOADER_ERRORS:
            document = yaml_load(filename=str(filename))
            if child_name is not None and (not isinstance(document, Mapping)
                                           or child_name not in document):
                raise ScenarioError(f"{filename}: top-level key {child_name!r} missing") from None
            node = document[child_name] if child_name is not None else document
            raise ScenarioError(_locate(schema, result, node, root)) from None
    if overrides:
        tree = parse_overrides(overrides)
        tree = _plain(tree)
        try:
            result = yaml_load_typed(schema=schema, data=yaml.safe_dump(tree), defaults=result)
        except _LOADER_ERRORS:
            raise ScenarioError(_locate(schema, result, tree, root)) from None
    check_scenario(result, root)
    return result


def check_scenario(obj: Any, path: str = "") -> Any:
    """Run the ``__post_init__`` checks of ``obj`` and of every dataclass inside it,
    innermost first; a failure is re-raised as a :class:`ScenarioError` prefixed with the
    path of the dataclass that raised it. Returns ``obj``."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        for f in dataclasses.fields(obj):
            check_scenario(getattr(obj, f.name), _join(path, f.name))
        post_init = getattr(obj, "__post_init__", None)
        if post_init is not None:
            try:
                post_init()
            except ValueError as err:
                raise ScenarioError(_join(path, str(err))) from None
    elif isinstance(obj, (list, tuple)):
        for i, item in enumerate(obj):
            check_scenario(item, f"{path}[{i}]")
    elif isinstance(obj, dict):
        for key, item in obj.items():
            check_scenario(item, _join(path, str(key)))
    return obj


# ---- range checks for __post_init__ ----------------------------------------------------------
#: The largest integer a scenario field takes (a count, a seed); above it nothing sensible runs.
MAX_SCENARIO_INT = 2**53


#: Most demonstrations, and samples per demonstration, a scenario may ask for (n = 1e10
#: was taken as a whole number and failed allocating 75 GB).
MAX_DEMOS, MAX_SAMPLES = 1000, 100_000
#: Largest KMP lam and beta: far above it nothing is left of the demonstrations (the
#: prediction is the kernel's zero prior) and the QP solvers stall (beta = 1e300 printed
#: 189 lines of Clarabel's InsufficientProgress).
MAX_KMP_WEIGHT = 1e6


def check_number(name: str, value, *, gt=None, ge=None, lt=None, le=None) -> None:
    """``name: must be > gt`` etc.; NaN and infinities are rejected too."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(f"{name}: expected a number, got {value!r}")
    if not math.isfinite(value):
        raise ScenarioError(f"{name}: must be finite, got {value!r}")
    if isinstance(value, int) and abs(value) > MAX_SCENARIO_INT:
        # Counts and seeds; a YAML 1e300 loads into an int field as a 301-digit integer.
        raise ScenarioError(f"{name}: must be at most {MAX_SCENARIO_INT} in size, got {value:.3g}")
    for bound, ok, text in ((gt, lambda b: value > b, ">"), (ge, lambda b: value >= b, ">="),
                            (lt, lambda b: value < b, "<"), (le, lambda b: value <= b, "<=")):
        if bound is not None and not ok(bound):
            raise ScenarioError(f"{name}: must be {text} {bound}, got {value!r}")


def check_vector(name: str, value, size: int) -> np.ndarray:
    """``value`` as a float array of ``size`` finite numbers (what a field should hold)."""
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ScenarioError(f"{name}: expected {size} numbers, got {value!r}") from None
    if array.shape != (size,):
        raise ScenarioError(f"{name}: expected {size} numbers, got {np.asarray(value).tolist()!r}")
    if not np.all(np.isfinite(array)):
        raise ScenarioError(f"{name}: must be finite, got {array.tolist()!r}")
    return array


def check_choice(name: str, value, choices: Iterable) -> None:
    choices = tuple(choices)
    if value not in choices:
        raise ScenarioError(f"{name}: expected one of {list(choices)}, got {value!r}")


def check_directives(name: str, directives) -> None:
    """Each weld's ``X_PC`` finite: a NaN pose loads, and fails only when the plant is
    built, with a message naming neither the field nor the file."""
    for i, directive in enumerate(directives):
        weld = directive.add_weld
        if weld is None or weld.X_PC is None or not weld.X_PC.IsDeterministic():
            continue
        where = f"{name}[{i}].add_weld.X_PC"
        check_vector(f"{where}.translation", weld.X_PC.translation, 3)
        try:
            rotation = weld.X_PC.GetDeterministicValue().rotation().matrix()
        except (RuntimeError, ValueError) as err:
            raise ScenarioError(f"{where}.rotation: {str(err).splitlines()[0]}") from None
        if not np.all(np.isfinite(rotation)):
            raise ScenarioError(f"{where}.rotation: must be finite")


def check_plant_config(config, name: str = "plant_config") -> None:
    """The string fields of a ``MultibodyPlantConfig`` that Drake would otherwise reject
    only when the plant is built, and a positive ``time_step`` (a discrete plant)."""
    check_number(f"{name}.time_step", config.time_step, gt=0)
    check_choice(f"{name}.contact_model", config.contact_model,
                 ("point", "hydroelastic", "hydroelastic_with_fallback"))
    check_choice(f"{name}.discrete_contact_approximation",
                 config.discrete_contact_approximation, ("tamsi", "sap", "similar", "lagged"))
    check_choice(f"{name}.contact_surface_representation",
                 config.contact_surface_representation, ("triangle", "polygon"))


def check_period(name: str, period: float, time_step: float, *, multiple: bool = False) -> None:
    """An update period of at least one plant step (``multiple``: a whole number of them).
    A shorter one updates many times per plant step: at 1e-6 s the simulation hung, and a
    0.001 s policy period on the 0.002 s BNC plant filled 24 GB before the first step. A
    step longer than the period rounds the ratio to 0, which the multiple test would pass."""
    if period < time_step:
        raise ScenarioError(f"{name}: must be >= plant_config.time_step ({time_step}), "
                            f"got {period}")
    ratio = period / time_step
    if multiple and abs(ratio - round(ratio)) > 1e-9:
        raise ScenarioError(f"{name}: must be a multiple of plant_config.time_step ({time_step}), "
                            f"got {period}")


# ---- where a task's KMP constraints come from ----------------------------------------
@dataclasses.dataclass
class ConstraintSettings:
    """Where a task's LC-NS-KMP constraints g^T eta(s_n) >= c (Eq. 16-17) come from.

    ``source: manual`` uses the task's hand-written constraint (the paper's); ``learned``
    extracts them from the demonstrations with
    :func:`kgrl_drake.kmp.constraints.from_demonstrations` (``kind``, ``margin`` in the
    outputs' units, the bounded ``outputs`` by name, ``k`` standard deviations for
    ``kind: covariance``). The learned rows are checked to hold at the reference mean.
    """

    source: str = "manual"
    kind: str = "envelope"
    margin: float = 0.0
    outputs: list[str] = dataclasses.field(default_factory=list)  # empty: every output
    k: float = 2.0

    def __post_init__(self):
        check_choice("source", self.source, CONSTRAINT_SOURCES)
        check_choice("kind", self.kind, CONSTRAINT_KINDS)
        check_number("margin", self.margin, ge=0)
        check_number("k", self.k, ge=0)
        if len(set(self.outputs)) != len(self.outputs):
            raise ScenarioError(f"outputs: duplicate names in {list(self.outputs)}")

    @property
    def learned(self) -> bool:
        return self.source == "learned"

    def check_outputs(self, names, what: str) -> None:
        """Refuse ``outputs`` that are not among the task's output ``names`` (``what``
        says what those are, for the message)."""
        unknown = [o for o in self.outputs if o not in names]
        if unknown:
            raise ScenarioError(f"constraints.outputs: unknown outputs {unknown}; {what} "
                                f"{list(names)}")

    def learn(self, demonstrations, reference, path: str = ""):
        """``(G (N, F, O), c (N, F))`` learned from ``demonstrations`` at the points of
        ``reference``; a bad setting or a mean outside the bounds is a ScenarioError that
        names the field under ``path`` (this section's path in the scenario)."""
        try:
            return from_demonstrations(demonstrations, reference, kind=self.kind,
                                       margin=self.margin, outputs=list(self.outputs) or None,
                                       k=self.k)
        except ValueError as err:
            if getattr(err, "field", None) in {f.name for f in dataclasses.fields(self)}:
                raise ScenarioError(_join(path, str(err))) from None  # a setting of this section
            # the demonstrations themselves (their inputs or samples), not a scenario field
            raise ScenarioError(f"{path or 'constraints'}: cannot learn from the "
                                f"demonstrations: {err}") from None


#: ``ConstraintSettings.source``: the task's hand-written constraint, or learned ones.
CONSTRAINT_SOURCES = ("manual", "learned")


# ---- error location ----------------------------------------------------------------------
def _join(path: str, name: str) -> str:
    return f"{path}.{name}" if path else name


def _plain(value: Any) -> Any:
    """NumPy values → plain Python, so that an override mapping dumps as YAML."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def _field_types(schema) -> dict[str, Any]:
    if dataclasses.is_dataclass(schema):
        return {f.name: f.type for f in dataclasses.fields(schema)}
    return {f.name: f.type for f in getattr(schema, "__fields__", ())}


def _struct_type(annotation):
    """The dataclass / Drake struct inside ``annotation`` (``Foo``, ``Foo | None``), or None."""
    candidate = annotation
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        candidate = args[0] if len(args) == 1 else None
    return candidate if isinstance(candidate, type) and _field_types(candidate) else None


def _reason(err: BaseException) -> str:
    text = str(err).strip().splitlines()
    # "Expected a <class 'float'> value for 'radius' ..." -> "Expected a float value ..."
    return re.sub(r"<class '([\w.]+)'>", r"\1", text[0]) if text else type(err).__name__


def _locate(schema, target, node, path: str) -> str:
    """The first field of the YAML ``node`` that the typed loader rejects, as
    ``path.field: reason`` — found by loading ``node`` one key at a time."""
    if not isinstance(node, Mapping):
        return f"{path or 'scenario'}: expected a mapping, got {node!r}"
    types = _field_types(schema)
    last = None
    for key, value in node.items():
        where = _join(path, str(key))
        if key not in types:
            return f"{where}: unknown field (known: {', '.join(types)})"
        try:
            yaml_load_typed(schema=schema, data=yaml.safe_dump({key: value}), defaults=target)
            continue
        except _LOADER_ERRORS as err:
            last = err
        sub = _struct_type(types[key])
        if sub is not None:
            if not isinstance(value, Mapping):
                return f"{where}: expected a mapping, got {value!r}"
            current = getattr(target, key, None)
            return _locate(sub, current if isinstance(current, sub) else sub(), value, where)
        if typing.get_origin(types[key]) is list:
            if not isinstance(value, list):
                return f"{where}: expected a list, got {value!r}"
            element = _struct_type(typing.get_args(types[key])[0])
            for i, item in enumerate(value):
                if element is None or not isinstance(item, Mapping):
                    break
                try:
                    yaml_load_typed(schema=element, data=yaml.safe_dump(item))
                except _LOADER_ERRORS:
                    return _locate(element, element(), item, f"{where}[{i}]")
        return f"{where}: {_reason(last)}"
    return f"{path or 'scenario'}: {_reason(last) if last else 'not loadable'}"
