"""Hyperparameters in rl-baselines3-zoo's format, ``--set`` overrides, and the run config.

A hyperparameters file maps gymnasium ids to sections, as the zoo's
``hyperparams/<algo>.yml`` do (``python -m rl_zoo3.train --algo tqc --env ID -conf FILE``
reads it)::

    kgrl/NarrowPassage-KGRL-v0: &narrow_passage
      n_timesteps: !!float 4e4     # the zoo's budget in env steps
      policy: MlpPolicy
      learning_rate: 1.0e-3
      ...
      env_kwargs: {}               # passed to the env factory
    kgrl/NarrowPassage-Residual-v0: *narrow_passage

A section holds ``n_timesteps``, ``env_kwargs`` and keyword arguments of the algorithm
(``sb3_contrib.TQC`` by default; :mod:`kgrl_drake.rl.algos`), which the algorithm checks
itself. A custom task's section is keyed by its task string; as in the zoo, a ``default``
section is used when the env's key is missing.

A run's ``config.yaml`` is itself such a file: its env's section holds the hyperparameters
as trained (overrides applied), and a ``run`` section the rest (task, method, seed, the
scenario and its hash, versions). Passing it back with ``--hyperparams`` reproduces the
run's hyperparameters.

This module imports neither torch nor SB3, so the CLI can parse and validate quickly.
"""
from __future__ import annotations

import copy
import dataclasses
import hashlib
import importlib.metadata
import json
import math
import platform
from pathlib import Path
from typing import Any, Mapping

import yaml

from kgrl_drake import resources
from kgrl_drake.fileio import atomic_write_text
from kgrl_drake.kmp._checks import check_seed
from kgrl_drake.overrides import coerce_numbers, merge, parse_overrides
from kgrl_drake.rl.algos import ALGOS, DEFAULT_ALGO, AlgoError, is_integer
from kgrl_drake.rl.envs import EnvRef, resolve_env
from kgrl_drake.rl.episodes import check_columns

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

#: Zoo section keys that are not algorithm arguments and that kgrl train uses.
RUN_KEYS = frozenset({"n_timesteps", "env_kwargs"})
#: Zoo section keys that kgrl train does not implement (one env, no wrappers).
UNSUPPORTED_ZOO_KEYS = frozenset({"n_envs", "normalize", "frame_stack", "env_wrapper",
                                  "vec_env_wrapper", "callback", "monitor_kwargs",
                                  "eval_env_kwargs", "normalize_kwargs"})
#: Config fields that may change between a run and its resumption: training longer, or
#: checkpointing at another interval, is a continuation, not a different experiment.
#: ``env_id`` is a function of task and method, which are compared.
RESUMABLE_FIELDS = frozenset({"episodes", "checkpoint_every", "versions", "hyperparams_source",
                              "overrides", "env_id"})
REQUIRED_RUN_FIELDS = ("task", "method", "algo", "seed")
#: The top-level keys of the flat config.yaml that earlier versions wrote.
LEGACY_FIELDS = ("task", "method", "seed", "hyperparams")

HYPERPARAMS_DIR = resources.data_dir("hyperparams")


class ConfigError(ValueError):
    """A hyperparameter file, section, key or value is wrong; the message names it."""


def _check_seed(name: str, seed) -> None:
    """The package's seed check, raising this module's ConfigError (a ValueError)."""
    try:
        check_seed(name, seed)
    except ValueError as err:
        raise ConfigError(str(err)) from None


MAX_LISTED_DIFFERENCES = 5


class ConfigMismatchError(ValueError):
    """Resuming a run with a config that differs from the saved one."""

    def __init__(self, run_dir: Path, differences: list[tuple[str, Any, Any]]):
        self.differences = differences
        # A damaged config.yaml differs in every field: the first few say enough.
        fields = "; ".join(f"{field}: saved {saved!r}, now {now!r}"
                           for field, saved, now in differences[:MAX_LISTED_DIFFERENCES])
        if len(differences) > MAX_LISTED_DIFFERENCES:
            fields += f"; and {len(differences) - MAX_LISTED_DIFFERENCES} more"
        super().__init__(
            f"cannot resume {run_dir}: the config differs from {run_dir / 'config.yaml'} in "
            f"{fields}. Use the saved settings to resume, or a new --out for a new run.")


def default_hyperparams_path(task: str) -> Path:
    """``hyperparams/<task>.yml`` with ``-`` → ``_`` (e.g. ``narrow_passage.yml``)."""
    return HYPERPARAMS_DIR / f"{task.replace('-', '_')}.yml"


class _UniqueKeyLoader(yaml.SafeLoader):
    """SafeLoader that refuses a key given twice in one mapping (PyYAML keeps the last one
    without a word, so a repeated n_timesteps silently replaced the first). Merge keys
    (``<<: *defaults``, as rl-zoo's files use) still merge, and a key of the mapping
    itself overrides a merged one, as YAML says."""

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue
            key = self.construct_object(key_node, deep=deep)
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"the key {key!r} is given twice (line {key_node.start_mark.line + 1})",
                    key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep=deep)


def _read_yaml(path: Path, what: str) -> Any:
    if path.is_dir():
        raise ConfigError(f"{what} {path} is a folder, not a YAML file")
    if not path.exists():
        raise FileNotFoundError(f"{what} {path} does not exist")
    if not path.is_file():
        raise ConfigError(f"{what} {path} is not a regular file")
    try:
        text = path.read_bytes()
    except OSError as err:  # unreadable: named here, not as a bare "Permission denied"
        raise ConfigError(f"{what} {path}: cannot read ({err.strerror})") from None
    try:
        return yaml.load(text.decode(), Loader=_UniqueKeyLoader)  # noqa: S506 (a SafeLoader)
    except (yaml.YAMLError, UnicodeDecodeError) as err:
        first = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise ConfigError(f"{what} {path} is not valid YAML ({first})") from None


def load_hyperparams(path: str | Path, key: str) -> dict[str, Any]:
    """The section ``key`` (else ``default``) of the zoo-format file at ``path``, checked."""
    path = Path(path)
    data = _read_yaml(path, "hyperparams file")
    if not isinstance(data, dict):
        raise ConfigError(f"hyperparams file {path} must map env ids to sections, "
                          f"got {type(data).__name__}")
    name = key if key in data else "default" if "default" in data else None
    if name is None:
        keys = [str(k) for k in data if k != "run"]
        # At most five, each cut short: the file may not be a hyperparameter file at all.
        sections = ", ".join(k if len(k) <= 40 else k[:37] + "..." for k in keys[:5]) or "none"
        sections += f", ... ({len(keys)} in all)" if len(keys) > 5 else ""
        raise ConfigError(f"hyperparams file {path} has no section for {key!r} "
                          f"(sections: {sections})")
    return check_section(data[name], f"{path} [{name}]")


def check_section(section: Any, source: str) -> dict[str, Any]:
    """The zoo keys of a section, checked; algorithm arguments are left to the algorithm."""
    if not isinstance(section, dict):
        raise ConfigError(f"{source}: the section must be a mapping, got {type(section).__name__}")
    section = coerce_numbers(copy.deepcopy(section))
    unsupported = sorted(set(section) & UNSUPPORTED_ZOO_KEYS)
    if unsupported:
        raise ConfigError(f"{source}: {unsupported[0]}: not supported by kgrl train "
                          "(one env, no wrappers)")
    if "n_timesteps" not in section:
        raise ConfigError(f"{source}: n_timesteps: missing (the zoo's training budget in env steps)")
    steps = section["n_timesteps"]
    if (isinstance(steps, bool) or not isinstance(steps, (int, float)) or not math.isfinite(steps)
            or steps < 1 or steps != int(steps)):
        raise ConfigError(f"{source}: n_timesteps: must be a positive whole number, got {steps!r}")
    section["n_timesteps"] = int(steps)
    env_kwargs = section.setdefault("env_kwargs", {})
    if env_kwargs is None:
        section["env_kwargs"] = {}
    elif not isinstance(env_kwargs, dict):
        raise ConfigError(f"{source}: env_kwargs: must be a mapping, got {env_kwargs!r}")
    section.setdefault("policy", "MlpPolicy")
    return section


def config_source(config: Mapping[str, Any]) -> str:
    """What errors about a run's hyperparameters name: ``hyperparams [<env id or task>]``."""
    return f"hyperparams [{config['env_id'] or config['task']}]"


def algo_kwargs(hyperparams: Mapping[str, Any]) -> dict[str, Any]:
    """Algorithm constructor keywords of a section: everything but the zoo's run keys and
    ``policy`` (passed first), with zoo conventions applied (``train_freq: [8, step]``)."""
    kwargs = {k: copy.deepcopy(v) for k, v in hyperparams.items()
              if k not in RUN_KEYS and k != "policy"}
    if isinstance(kwargs.get("train_freq"), list):
        kwargs["train_freq"] = tuple(kwargs["train_freq"])
    kwargs.setdefault("device", "cpu")
    return kwargs


def resolve_config(task: str, method: str | None, seed: int, *, episodes: int | None = None,
                   hyperparams: str | Path | Mapping[str, Any] | None = None,
                   overrides: list[str] | Mapping[str, Any] | None = None,
                   checkpoint_every: int | None = None, algo: str = DEFAULT_ALGO) -> dict[str, Any]:
    """The full config of a run: the env, seed, algorithm and merged hyperparameters.

    ``task`` is a gymnasium id (``method`` then None or the id's method), a task name or a
    custom task (:func:`~kgrl_drake.rl.envs.resolve_env`). ``hyperparams`` is a zoo-format
    YAML path, a mapping (the section itself), or None for the task's file in
    ``hyperparams/``.
    """
    ref = resolve_env(task, method)
    if algo not in ALGOS:
        raise AlgoError(f"algo: unknown algorithm {algo!r}; known: {', '.join(ALGOS)}")
    _check_seed("seed", seed)
    if episodes is not None and not is_integer(episodes, 1):
        raise ConfigError(f"episodes: must be a positive integer, got {episodes!r}")
    if checkpoint_every is not None and not is_integer(checkpoint_every, 1):
        raise ConfigError(f"checkpoint_every: must be a positive integer, got {checkpoint_every!r}")
    section, source = _section(ref, hyperparams)
    parsed = parse_overrides(overrides)
    merged = check_section(merge(section, parsed),
                           "hyperparams after --set overrides" if parsed else source)
    return {"env_id": ref.env_id, "task": ref.task, "method": ref.method, "algo": algo,
            "seed": seed, "episodes": episodes, "checkpoint_every": checkpoint_every,
            "hyperparams": merged, "hyperparams_source": source, "overrides": parsed}


def _section(ref: EnvRef, hyperparams) -> tuple[dict[str, Any], str]:
    if isinstance(hyperparams, Mapping):
        return check_section(dict(hyperparams), "hyperparams"), "<mapping>"
    if hyperparams is None:
        if ref.env_id is None:
            raise ConfigError(f"hyperparams: the custom task {ref.task!r} has no default "
                              "file; pass --hyperparams FILE")
        path = default_hyperparams_path(ref.task)
    else:
        path = Path(hyperparams)
    return load_hyperparams(path, ref.hyperparams_key), str(path)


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


def plain_data(value: Any) -> Any:
    """Dataclasses, numpy arrays and scalars, tuples → plain YAML/JSON data."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: plain_data(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, Mapping):
        return {str(k): plain_data(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain_data(v) for v in value]
    if hasattr(value, "tolist"):  # numpy arrays and scalars
        return plain_data(value.tolist())
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return repr(value)


def scenario_record(env: Any) -> tuple[Any, str | None]:
    """The env's scenario (``env.unwrapped.scenario``) as plain data, and its SHA-256."""
    scenario = getattr(getattr(env, "unwrapped", env), "scenario", None)
    if scenario is None:
        return None, None
    data = plain_data(scenario)
    digest = hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()
    return data, digest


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

    Fields in :data:`RESUMABLE_FIELDS` are not compared.
    """
    a = _flatten({k: v for k, v in saved.items() if k not in RESUMABLE_FIELDS})
    b = _flatten({k: v for k, v in now.items() if k not in RESUMABLE_FIELDS})
    diffs = []
    for field in sorted(set(a) | set(b)):
        x, y = a.get(field, MISSING), b.get(field, MISSING)
        if x != y:
            diffs.append((field, x, y))
    return diffs


class _Missing:
    """A field one of two configs lacks (None is a value a field can hold)."""

    def __repr__(self) -> str:
        return "missing"


MISSING = _Missing()


def added_scenario_fields(saved: Mapping[str, Any], now: Mapping[str, Any]) -> list[str]:
    """Dotted fields of ``now``'s scenario that ``saved``'s record lacks: fields the schema
    gained after the run was saved (a new field's default keeps the old behaviour)."""
    if not isinstance(saved.get("scenario"), dict) or not isinstance(now.get("scenario"), dict):
        return []
    old = _flatten(saved["scenario"])
    return sorted(f for f in _flatten(now["scenario"]) if f not in old)


def check_resume_config(saved: Mapping[str, Any], now: Mapping[str, Any], run_dir: Path,
                        log=None) -> None:
    """Raise :class:`ConfigMismatchError` (naming the fields) if the configs differ.

    Scenario fields added to the schema since the run was saved are not differences: they
    did not exist when it ran, so the run is resumed with their current values, and
    ``log`` gets a note naming them (the scenario's hash, which covers them, is then not
    compared). Every field the saved record has must still match.
    """
    added = added_scenario_fields(saved, now)
    if added:
        saved = {k: v for k, v in saved.items() if k != "scenario_sha256"}
        now = {k: v for k, v in now.items() if k != "scenario_sha256"}
        flat = _flatten(now["scenario"])
        fields = {f: flat[f] for f in added}
        now = {**now, "scenario": _drop_fields(now["scenario"], set(fields))}
        if log is not None:
            log(f"note: {run_dir} was saved before the scenario had "
                + ", ".join(f"{f} (resumed with {v!r})" for f, v in fields.items()))
    diffs = config_differences(saved, now)
    if diffs:
        raise ConfigMismatchError(Path(run_dir), diffs)


def _drop_fields(value: Any, fields: set[str], prefix: str = "") -> Any:
    """``value`` (nested dicts) without the dotted ``fields``, and without the dicts that
    only they filled."""
    if not isinstance(value, dict):
        return value
    out = {}
    for key, item in value.items():
        name = f"{prefix}{key}"
        if name in fields:
            continue
        kept = _drop_fields(item, fields, name + ".")
        if isinstance(item, dict) and item and not kept:
            continue
        out[key] = kept
    return out


def config_document(config: Mapping[str, Any]) -> dict[str, Any]:
    """``config.yaml``'s layout: ``{<env's section key>: hyperparams, "run": the rest}``."""
    key = config["env_id"] or config["task"]
    return {key: dict(config["hyperparams"]),
            "run": {k: v for k, v in config.items() if k != "hyperparams"}}


def save_config(config: Mapping[str, Any], path: Path) -> None:
    """Write ``config`` as a zoo-format YAML with a ``run`` section, atomically."""
    text = yaml.safe_dump(config_document(config), sort_keys=False, default_flow_style=None)
    atomic_write_text(path, text)


def load_config(path: Path) -> dict[str, Any]:
    """A run's ``config.yaml``, back in the flat form :func:`resolve_config` returns."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path} does not exist (is {path.parent} a `kgrl train` run folder?)")
    data = _read_yaml(path, "run config")
    if isinstance(data, dict) and "run" not in data and set(LEGACY_FIELDS) <= set(data):
        # The flat layout of earlier versions: readable for plots and evaluation.
        return {"env_id": None, "algo": DEFAULT_ALGO, **data, "legacy": True}
    run = data.get("run") if isinstance(data, dict) else None
    if not isinstance(run, dict):
        raise ConfigError(f"{path}: run: missing (not a kgrl run config)")
    missing = [f for f in REQUIRED_RUN_FIELDS if f not in run]
    if missing:
        raise ConfigError(f"{path}: run.{missing[0]}: missing")
    _check_seed(f"{path}: run.seed", run["seed"])
    for name in ("task", "method", "algo", "env_id"):
        value = run.get(name)
        if value is not None and not (isinstance(value, str) and value.strip()):
            raise ConfigError(f"{path}: run.{name}: must be a non-empty string, got {value!r}")
    key = run.get("env_id") or run["task"]
    if not isinstance(key, str) or key not in data:
        raise ConfigError(f"{path}: {key!r}: the run's hyperparameter section is missing")
    config = dict(run)
    config["hyperparams"] = check_section(data[key], f"{path} [{key}]")
    if "episode_columns" in run:  # plots and summaries reduce the columns by it
        columns = check_columns(run["episode_columns"] or {}, f"{path}: run.episode_columns")
        config["episode_columns"] = {k: list(v) for k, v in columns.items()}
    return config
