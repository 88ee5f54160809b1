"""``key.sub=value`` overrides: dotted keys parsed into a nested dict, YAML-typed values.

One syntax for every override in the project (PyYAML only, so every layer can import it):
hyperparameters (``kgrl train --set batch_size=128``, ``--set
policy_kwargs.net_arch=[64,64]``) and scenario fields (``--set env_kwargs.episode_steps=25``,
``load_scenario(..., overrides=["goal.tolerance=0.05"])``). Values are read as YAML, so
``128`` is an int, ``[64,64]`` a list, ``null`` None and ``auto`` a string; a YAML 1.1
float without a dot (``5e-4``, which PyYAML reads as a string) is read as the number it
spells.
"""
from __future__ import annotations

import copy
import math
from typing import Any, Iterable, Mapping

import yaml


class OverrideError(ValueError):
    """An override is not ``key=value``, its value is not YAML, or it contradicts another
    override; the one-line message names the key."""


def coerce_numbers(value: Any) -> Any:
    """Numeric strings such as ``"1e-3"`` (YAML 1.1 reads them as strings) become floats,
    whole ones such as ``"256"`` ints (a quoted batch size was refused as 256.0); tuples
    become lists (plain YAML)."""
    if isinstance(value, Mapping):
        return {k: coerce_numbers(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [coerce_numbers(v) for v in value]
    if isinstance(value, str):
        if value.strip().lstrip("+-").isdigit():
            return int(value)
        try:
            number = float(value)
        except ValueError:
            return value
        return number if math.isfinite(number) else value
    return value


def parse_overrides(items: Iterable[str] | Mapping[str, Any] | None) -> dict[str, Any]:
    """``["a=1", "b.c=[1, 2]", "d="]`` → ``{"a": 1, "b": {"c": [1, 2]}, "d": None}``.

    A mapping is taken as parsed values under (possibly dotted) keys. Setting a key both
    to a value and to sub-keys is an error, in either order.
    """
    if items is None:
        return {}
    if isinstance(items, (str, bytes)):
        raise OverrideError(f"overrides: expected a list of key=value strings, got {items!r}")
    pairs: list[tuple[str, Any]] = []
    if isinstance(items, Mapping):
        pairs = [(str(key), value) for key, value in items.items()]
    else:
        for item in items:
            key, sep, raw = str(item).partition("=")
            key = key.strip()
            if not sep or not key or any(not part for part in key.split(".")):
                raise OverrideError(f"override {item!r}: expected key.sub=value "
                                    "(e.g. --set batch_size=128)")
            try:
                value = yaml.safe_load(raw)
            except yaml.YAMLError as err:
                problem = str(getattr(err, "problem", None) or err).splitlines()[0]
                raise OverrideError(f"override {key}: value {raw!r} is not YAML ({problem})") from None
            pairs.append((key, value))
    nested: dict[str, Any] = {}
    for key, value in pairs:
        parts = key.split(".")
        node = nested
        for depth, part in enumerate(parts[:-1]):
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise OverrideError(f"override {key}: {'.'.join(parts[:depth + 1])} is "
                                    "already set to a value")
        if isinstance(node.get(parts[-1]), dict):
            raise OverrideError(f"override {key}: already set through its sub-keys")
        if parts[-1] in node:  # the last one silently won, as a repeated YAML key did
            raise OverrideError(f"override {key}: given twice ({node[parts[-1]]!r} and {value!r})")
        node[parts[-1]] = coerce_numbers(value)
    return nested


def merge(base: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """Deep merge: mappings merge key by key, anything else replaces."""
    out = copy.deepcopy(dict(base))
    for key, value in overrides.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out
