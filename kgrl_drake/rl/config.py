"""TQC hyperparameters from YAML, ``key=value`` overrides, and the resolved run config.

The YAML layout follows rl-baselines3-zoo: one file per task (``hyperparams/<task>.yml``,
``-`` in the task name becomes ``_``), one top-level section per method, and YAML anchors
for what the methods share. A section holds keyword arguments of
``sb3_contrib.TQC`` plus ``env_kwargs`` (passed to the env factory)::

    common: &common
      learning_rate: 1.0e-3
      ...
    kgrl: *common
    residual: *common

Top-level keys that are not methods (``common`` above) are ignored; they exist for the
anchors. Overrides use dotted keys and YAML values: ``--set batch_size=128``,
``--set policy_kwargs.net_arch=[64,64]``, ``--set env_kwargs.max_steps=100``.

This module imports neither torch nor SB3, so the CLI can parse and validate quickly.
"""
from __future__ import annotations

import copy
import importlib.metadata
import math
import platform
from pathlib import Path
from typing import Any, Mapping

import yaml

from kgrl_drake import resources

METHODS = ("kgrl", "residual", "safe-residual")

#: The narrow-passage TQC settings of paper §IV-A ("learning rate = 0.001, soft update
#: coefficient = 0.02, discount factor = 0.99, training frequency = 8, gradient steps = 8,
#: entropy regularization coefficient = auto", 2 hidden layers of 256). The YAML files
#: carry them; a test checks that ``hyperparams/narrow_passage.yml`` matches.
PAPER_TQC_NARROW_PASSAGE = {
    "learning_rate": 1e-3,
    "tau": 0.02,
    "gamma": 0.99,
    "train_freq": 8,
    "gradient_steps": 8,
    "ent_coef": "auto",
    "policy_kwargs": {"net_arch": [256, 256]},
}

#: Keyword arguments of ``sb3_contrib.TQC.__init__`` that a YAML section may set. Objects
#: (``action_noise``, ``replay_buffer_class``) and run plumbing (``env``, ``seed``,
#: ``tensorboard_log``, ``verbose``) are not settable here; the seed is the run's seed.
TQC_KEYS = frozenset({
    "policy", "learning_rate", "buffer_size", "learning_starts", "batch_size", "tau",
    "gamma", "train_freq", "gradient_steps", "replay_buffer_kwargs",
    "optimize_memory_usage", "n_steps", "ent_coef", "target_update_interval",
    "target_entropy", "top_quantiles_to_drop_per_net", "use_sde", "sde_sample_freq",
    "use_sde_at_warmup", "stats_window_size", "policy_kwargs", "device",
})
EXTRA_KEYS = frozenset({"env_kwargs"})
ALLOWED_KEYS = TQC_KEYS | EXTRA_KEYS

#: Config fields that may change between a run and its resumption: training longer, or
#: checkpointing at another interval, is a continuation, not a different experiment.
RESUMABLE_FIELDS = frozenset({"episodes", "checkpoint_every", "versions"})

HYPERPARAMS_DIR = resources.data_dir("hyperparams")


class ConfigError(ValueError):
    """A hyperparameter file, section, key or value is wrong; the message names it."""


class ConfigMismatchError(ValueError):
    """Resuming a run with a config that differs from the saved one."""

    def __init__(self, run_dir: Path, differences: list[tuple[str, Any, Any]]):
        self.differences = differences
        lines = [f"  {field}: saved {saved!r}, now {now!r}" for field, saved, now in differences]
        fields = ", ".join(field for field, _, _ in differences)
        super().__init__(
            f"cannot resume {run_dir}: the config differs from {run_dir / 'config.yaml'} in "
            f"{fields}\n" + "\n".join(lines)
            + "\nUse the saved settings to resume, or a new --out for a new run.")


def default_hyperparams_path(task: str) -> Path:
    """``hyperparams/<task>.yml`` with ``-`` → ``_`` (e.g. ``narrow_passage.yml``)."""
    return HYPERPARAMS_DIR / f"{task.replace('-', '_')}.yml"


def _coerce_numbers(value: Any) -> Any:
    """YAML 1.1 reads ``1e-3`` as a string; turn numeric strings into floats.

    Tuples become lists, so that the resolved config is plain YAML.
    """
    if isinstance(value, Mapping):
        return {k: _coerce_numbers(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_coerce_numbers(v) for v in value]
    if isinstance(value, str):
        try:
            number = float(value)
        except ValueError:
            return value
        return number if math.isfinite(number) else value
    return value


def load_hyperparams(path: str | Path, method: str) -> dict[str, Any]:
    """The section for ``method`` of the YAML file at ``path``, validated."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"hyperparams file {path} does not exist")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise ConfigError(f"hyperparams file {path} is not valid YAML: {err}") from err
    if not isinstance(data, dict):
        raise ConfigError(f"hyperparams file {path} must map method names to sections, "
                          f"got {type(data).__name__}")
    if method not in data:
        sections = ", ".join(k for k in data if k in METHODS) or "none"
        raise ConfigError(f"hyperparams file {path} has no section for method {method!r} "
                          f"(method sections: {sections})")
    section = data[method]
    if not isinstance(section, dict):
        raise ConfigError(f"hyperparams file {path}: section {method!r} must be a mapping, "
                          f"got {type(section).__name__}")
    section = _coerce_numbers(copy.deepcopy(section))
    validate_hyperparams(section, source=f"{path} [{method}]")
    return section


def parse_overrides(items: list[str] | Mapping[str, Any] | None) -> dict[str, Any]:
    """``["a=1", "policy_kwargs.net_arch=[64,64]"]`` → ``{"a": 1, "policy_kwargs": {...}}``.

    A mapping is taken as already parsed (dotted keys are still expanded).
    """
    if items is None:
        return {}
    pairs: list[tuple[str, Any]] = []
    if isinstance(items, Mapping):
        pairs = list(items.items())
    else:
        for item in items:
            key, sep, raw = str(item).partition("=")
            key = key.strip()
            if not sep or not key:
                raise ConfigError(f"override {item!r} must look like key=value "
                                  "(e.g. --set batch_size=128)")
            try:
                value = yaml.safe_load(raw) if raw.strip() else None
            except yaml.YAMLError as err:
                raise ConfigError(f"override {key}: value {raw!r} is not valid YAML: {err}") from err
            pairs.append((key, value))
    nested: dict[str, Any] = {}
    for key, value in pairs:
        parts = key.split(".")
        node = nested
        for part in parts[:-1]:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ConfigError(f"override {key}: {part!r} is set to a value and a mapping")
            node = child
        node[parts[-1]] = _coerce_numbers(value)
    return nested


def merge(base: dict[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """Deep merge: mappings merge key by key, anything else replaces."""
    out = copy.deepcopy(base)
    for key, value in overrides.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def validate_hyperparams(hp: Mapping[str, Any], source: str = "hyperparams") -> None:
    """Raise :class:`ConfigError` naming the first bad key or value."""
    unknown = sorted(set(hp) - ALLOWED_KEYS)
    if unknown:
        raise ConfigError(f"{source}: unknown key {unknown[0]!r}"
                          + (f" (and {', '.join(map(repr, unknown[1:]))})" if unknown[1:] else "")
                          + f"; allowed keys: {', '.join(sorted(ALLOWED_KEYS))}")

    def bad(key: str, what: str) -> ConfigError:
        return ConfigError(f"{source}: {key} must be {what}, got {hp[key]!r}")

    for key in ("learning_rate",):
        if key in hp and not (isinstance(hp[key], (int, float)) and not isinstance(hp[key], bool)
                              and math.isfinite(hp[key]) and hp[key] > 0):
            raise bad(key, "a positive number (schedules are not supported)")
    for key in ("tau", "gamma"):
        if key in hp and not (isinstance(hp[key], (int, float)) and not isinstance(hp[key], bool)
                              and 0 < hp[key] <= 1):
            raise bad(key, "a number in (0, 1]")
    for key in ("buffer_size", "batch_size", "n_steps", "target_update_interval"):
        if key in hp and not (_is_int(hp[key]) and hp[key] > 0):
            raise bad(key, "a positive integer")
    for key in ("learning_starts", "top_quantiles_to_drop_per_net"):
        if key in hp and not (_is_int(hp[key]) and hp[key] >= 0):
            raise bad(key, "a non-negative integer")
    if "gradient_steps" in hp and not (_is_int(hp["gradient_steps"])
                                       and (hp["gradient_steps"] > 0 or hp["gradient_steps"] == -1)):
        raise bad("gradient_steps", "a positive integer, or -1 (as many as env steps)")
    if "train_freq" in hp:
        freq = hp["train_freq"]
        ok = _is_int(freq) and freq > 0
        if isinstance(freq, (list, tuple)) and len(freq) == 2:
            ok = _is_int(freq[0]) and freq[0] > 0 and freq[1] == "step"
        if not ok:
            raise bad("train_freq", "a positive integer of env steps (or [n, 'step']; "
                      "episode units would break checkpointing at episode boundaries)")
    if "ent_coef" in hp:
        ent = hp["ent_coef"]
        ok = (isinstance(ent, (int, float)) and not isinstance(ent, bool) and ent > 0)
        if isinstance(ent, str):
            ok = ent == "auto"
            if ent.startswith("auto_"):
                try:
                    ok = float(ent[5:]) > 0
                except ValueError:
                    ok = False
        if not ok:
            raise bad("ent_coef", "'auto', 'auto_<initial value>' or a positive number")
    for key in ("policy_kwargs", "env_kwargs", "replay_buffer_kwargs"):
        if key in hp and hp[key] is not None and not isinstance(hp[key], dict):
            raise bad(key, "a mapping")
    net_arch = (hp.get("policy_kwargs") or {}).get("net_arch")
    if net_arch is not None:
        ok = isinstance(net_arch, list) and all(_is_int(n) and n > 0 for n in net_arch)
        if isinstance(net_arch, dict):
            ok = all(isinstance(v, list) and all(_is_int(n) and n > 0 for n in v)
                     for v in net_arch.values()) and set(net_arch) <= {"pi", "qf"}
        if not ok:
            raise ConfigError(f"{source}: policy_kwargs.net_arch must be a list of positive "
                              f"layer sizes (or {{pi: [...], qf: [...]}}), got {net_arch!r}")
    if "policy" in hp and hp["policy"] != "MlpPolicy":
        raise bad("policy", "'MlpPolicy' (the envs have flat Box observations)")


def resolve_config(task: str, method: str, seed: int, *, episodes: int | None = None,
                   hyperparams: str | Path | Mapping[str, Any] | None = None,
                   overrides: list[str] | Mapping[str, Any] | None = None,
                   checkpoint_every: int | None = None) -> dict[str, Any]:
    """The full config of a run: task, method, seed and the merged hyperparameters.

    ``hyperparams`` is a YAML path (its ``method`` section is used), a mapping (taken as
    the section itself), or None for :func:`default_hyperparams_path` of ``task``.
    """
    if not isinstance(task, str) or not task:
        raise ConfigError(f"task must be a non-empty string, got {task!r}")
    if method not in METHODS:
        raise ConfigError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    if not _is_int(seed) or seed < 0:
        raise ConfigError(f"seed must be a non-negative integer, got {seed!r}")
    if episodes is not None and not (_is_int(episodes) and episodes > 0):
        raise ConfigError(f"episodes must be a positive integer, got {episodes!r}")
    if checkpoint_every is not None and not (_is_int(checkpoint_every) and checkpoint_every > 0):
        raise ConfigError(f"checkpoint_every must be a positive integer, got {checkpoint_every!r}")
    if hyperparams is None:
        path = default_hyperparams_path(task)
        if not path.is_file():
            raise FileNotFoundError(
                f"no hyperparams for task {task!r}: {path} does not exist; pass --hyperparams FILE")
        section, source = load_hyperparams(path, method), str(path)
    elif isinstance(hyperparams, Mapping):
        section = _coerce_numbers(copy.deepcopy(dict(hyperparams)))
        validate_hyperparams(section, source="hyperparams")
        source = "<mapping>"
    else:
        section, source = load_hyperparams(hyperparams, method), str(Path(hyperparams))
    parsed = parse_overrides(overrides)
    merged = merge(section, parsed)
    validate_hyperparams(merged, source="hyperparams after --set overrides" if parsed else source)
    merged.setdefault("policy", "MlpPolicy")
    merged.setdefault("env_kwargs", {})
    config: dict[str, Any] = {
        "task": task,
        "method": method,
        "seed": seed,
        "hyperparams": merged,
        "hyperparams_source": source,
        "overrides": parsed,
    }
    if episodes is not None:
        config["episodes"] = episodes
    if checkpoint_every is not None:
        config["checkpoint_every"] = checkpoint_every
    return config


def collect_versions() -> dict[str, str]:
    """Versions of the packages that decide a run's numbers."""
    versions = {"python": platform.python_version()}
    for dist in ("kgrl_drake", "drake", "torch", "stable-baselines3", "sb3-contrib",
                 "gymnasium", "numpy"):
        try:
            versions[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            versions[dist] = "not installed"
    return versions


def _flatten(value: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(value, dict):
        out: dict[str, Any] = {}
        for key, item in value.items():
            out.update(_flatten(item, f"{prefix}{key}."))
        if not value and prefix:
            out[prefix[:-1]] = {}
        return out
    if isinstance(value, tuple):
        value = list(value)
    return {prefix[:-1]: value}


def config_differences(saved: Mapping[str, Any], now: Mapping[str, Any]) -> list[tuple[str, Any, Any]]:
    """``(dotted field, saved value, new value)`` for every field that differs, sorted.

    Fields in :data:`RESUMABLE_FIELDS` and ``hyperparams_source`` (the same settings may
    come from another file) are not compared.
    """
    skip = RESUMABLE_FIELDS | {"hyperparams_source", "overrides"}
    a = _flatten({k: v for k, v in saved.items() if k not in skip})
    b = _flatten({k: v for k, v in now.items() if k not in skip})
    missing = object()
    diffs = []
    for field in sorted(set(a) | set(b)):
        x, y = a.get(field, missing), b.get(field, missing)
        if x != y:
            diffs.append((field, None if x is missing else x, None if y is missing else y))
    return diffs


def check_resume_config(saved: Mapping[str, Any], now: Mapping[str, Any], run_dir: Path) -> None:
    """Raise :class:`ConfigMismatchError` (naming the fields) if the configs differ."""
    diffs = config_differences(saved, now)
    if diffs:
        raise ConfigMismatchError(Path(run_dir), diffs)


def save_config(config: Mapping[str, Any], path: Path) -> None:
    """Write ``config`` as YAML, atomically."""
    from kgrl_drake.rl.episodes import atomic_write_text

    atomic_write_text(path, yaml.safe_dump(dict(config), sort_keys=False, default_flow_style=None))


def load_config(path: Path) -> dict[str, Any]:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path} does not exist (is {path.parent} a `kgrl train` run folder?)")
    data = yaml.safe_load(path.read_text())
    if not isinstance(data, dict) or not {"task", "method", "seed", "hyperparams"} <= set(data):
        raise ConfigError(f"{path} is not a kgrl run config (needs task, method, seed, hyperparams)")
    return data
