"""The algorithms ``kgrl train --algo NAME`` can run, as in rl-baselines3-zoo's ``ALGOS``.

Entries are ``"module:Class"`` strings, imported on first use, so that the command line
can list the names without importing torch. Plugging in another SB3 off-policy algorithm
(e.g. a faster TQC subclass) is one line here.
"""
from __future__ import annotations

import importlib
import inspect
import math
import os
from numbers import Real
from typing import Any, Callable, Mapping

#: name -> "module:Class" of an SB3 ``OffPolicyAlgorithm``.
ALGOS: dict[str, str] = {
    "tqc": "sb3_contrib:TQC",
    # TQC with a faster train() that makes the same update (kgrl bench tqc times both).
    "fast_tqc": "kgrl_drake.rl.fast_tqc:FastTQC",
}
DEFAULT_ALGO = "tqc"
#: Constructor arguments the training sets itself, never the hyperparameters.
RUN_ARGUMENTS = frozenset({"env", "seed", "tensorboard_log", "verbose", "_init_setup_model"})


class AlgoError(ValueError):
    """An unknown algorithm name, or hyperparameters its constructor does not take."""


def is_integer(value: Any, least: int) -> bool:
    """An int (not a bool, which is one to Python) of at least ``least``."""
    return isinstance(value, int) and not isinstance(value, bool) and value >= least


def _number(value: Any) -> bool:
    return isinstance(value, Real) and not isinstance(value, bool) and math.isfinite(value)


def _flag(value: Any) -> bool:
    return isinstance(value, bool)


def _policy_kwargs_error(value: Any) -> str | None:
    """What is wrong with ``policy_kwargs``, as "field: must be ...", or None: torch builds a
    zero-width layer with a warning, fails on a negative one with a RuntimeError, and
    takes a NaN ``log_std_init``."""
    if not isinstance(value, Mapping):
        return f"policy_kwargs: must be a mapping, got {value!r}"
    arch = value.get("net_arch", [])
    for layers in (arch.values() if isinstance(arch, Mapping) else [arch]):
        if not (isinstance(layers, (list, tuple)) and all(is_integer(x, 1) for x in layers)):
            return (f"policy_kwargs.net_arch: must list layer sizes >= 1 (or give "
                    f"{{pi: [...], qf: [...]}}), got {arch!r}")
    if "log_std_init" in value and not _number(value["log_std_init"]):
        return f"policy_kwargs.log_std_init: must be a finite number, got {value['log_std_init']!r}"
    for key, (test, expected) in POLICY_KWARGS_RULES.items():
        if key in value and not test(value[key]):
            return f"policy_kwargs.{key}: must be {expected}, got {value[key]!r}"
    return None


#: Fields of policy_kwargs that torch or SB3 would take unchecked (a float size, a string
#: read as True) or fail on with a message that names no field (n_critics 0: "optimizer
#: got an empty parameter list"; activation_fn relu: "'str' object is not callable").
_CLASS_FROM_YAML = "a Python class, which a YAML file cannot hold (leave it out for the default)"
POLICY_KWARGS_RULES: dict[str, tuple[Callable[[Any], bool], str]] = {
    "n_quantiles": (lambda v: is_integer(v, 1), "an integer >= 1"),
    "n_critics": (lambda v: is_integer(v, 1), "an integer >= 1"),
    **{flag: (_flag, "true or false") for flag in (
        "use_expln", "share_features_extractor", "squash_output", "normalize_images", "full_std",
        "use_sde")},
    **{name: (callable, _CLASS_FROM_YAML) for name in (
        "activation_fn", "optimizer_class", "features_extractor_class")},
    **{name: (lambda v: isinstance(v, Mapping), "a mapping") for name in (
        "optimizer_kwargs", "features_extractor_kwargs")},
}


def _train_freq(value: Any) -> bool:
    if isinstance(value, (list, tuple)):
        return len(value) == 2 and is_integer(value[0], 1) and str(value[1]) in ("step", "episode")
    return is_integer(value, 1)


#: Values SB3's off-policy constructors take unchecked and then fail on many steps later,
#: or silently run with (tau 1.5, gamma -0.1): key -> (test, what the value must be).
VALUE_RULES: dict[str, tuple[Callable[[Any], bool], str]] = {
    "batch_size": (lambda v: is_integer(v, 1), "an integer >= 1"),
    "buffer_size": (lambda v: is_integer(v, 1), "an integer >= 1"),
    "learning_starts": (lambda v: is_integer(v, 0), "an integer >= 0"),
    "gradient_steps": (lambda v: is_integer(v, 1) or v == -1,
                       "an integer >= 1, or -1 (as many as the steps collected)"),
    "train_freq": (_train_freq, "an integer >= 1 or [n >= 1, step | episode]"),
    "target_update_interval": (lambda v: is_integer(v, 1), "an integer >= 1"),
    "n_steps": (lambda v: is_integer(v, 1), "an integer >= 1"),
    "top_quantiles_to_drop_per_net": (lambda v: is_integer(v, 0), "an integer >= 0"),
    "tau": (lambda v: _number(v) and 0 < v <= 1, "a number in (0, 1]"),
    "gamma": (lambda v: _number(v) and 0 <= v <= 1, "a number in [0, 1]"),
    # 'auto' and 'auto_<initial value>' the algorithm checks itself.
    "ent_coef": (lambda v: isinstance(v, str) or (_number(v) and v >= 0), "'auto', 'auto_<x>' or a number >= 0"),
    # A schedule (a callable) cannot come from YAML. A number must be finite and at most 1:
    # inf, or 1e30, turned every weight into NaN at the first gradient steps.
    "learning_rate": (lambda v: callable(v) or (_number(v) and 0 < v <= 1), "a number in (0, 1]"),
    "target_entropy": (lambda v: v == "auto" or _number(v), "'auto' or a finite number"),
    # SB3 reads any non-empty string as True.
    "use_sde": (_flag, "true or false"),
    "use_sde_at_warmup": (_flag, "true or false"),
    "optimize_memory_usage": (_flag, "true or false"),
    "stats_window_size": (lambda v: is_integer(v, 1), "an integer >= 1"),
    # SB3 wants an ActionNoise object, which a YAML file cannot hold ('abc' failed in learn).
    "action_noise": (lambda v: v is None, "null (an ActionNoise object cannot come from YAML)"),
    "replay_buffer_kwargs": (lambda v: v is None or isinstance(v, Mapping), "a mapping"),
}


def algo_class(name: str) -> type:
    """The algorithm class registered as ``name``."""
    if name not in ALGOS:
        raise AlgoError(f"algo: unknown algorithm {name!r}; known: {', '.join(ALGOS)}")
    module_name, _, attr = ALGOS[name].partition(":")
    return getattr(importlib.import_module(module_name), attr)


def _init_parameters(cls: type) -> set[str]:
    """Keyword names ``cls(...)`` accepts; a subclass's ``**kwargs`` passes on to its bases'."""
    names: set[str] = set()
    for klass in cls.__mro__:
        if "__init__" not in vars(klass):
            continue
        params = inspect.signature(klass.__init__).parameters.values()
        names |= {p.name for p in params if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)}
        if not any(p.kind is p.VAR_KEYWORD for p in params):
            break
    return names - {"self"}


def check_kwargs(cls: type, kwargs: Mapping[str, Any], source: str) -> None:
    """Raise :class:`AlgoError` naming a keyword ``cls.__init__`` does not accept, or a
    value in :data:`VALUE_RULES` that it would take and fail on later. Other values are
    left to the algorithm, which checks them when it is built (:func:`build_model`).
    """
    params = _init_parameters(cls)
    for key, value in kwargs.items():
        if key in RUN_ARGUMENTS or key not in params:
            allowed = sorted(params - RUN_ARGUMENTS)
            raise AlgoError(f"{source}: {key}: not a {cls.__name__} argument "
                            f"(allowed: {', '.join(allowed)})")
        test, expected = VALUE_RULES.get(key, (lambda v: True, ""))
        if not test(value):
            raise AlgoError(f"{source}: {key}: must be {expected}, got {value!r}")
        # policy_kwargs is checked field by field, so that the error names the sub-field.
        error = _policy_kwargs_error(value) if key == "policy_kwargs" else None
        if error:
            raise AlgoError(f"{source}: {error}")


def network_bytes(policy_kwargs: Mapping[str, Any], obs_size: int, action_size: int) -> int:
    """About how much memory an actor-critic's networks take to train: the actor's
    parameters with their gradients and Adam's two moments (4 copies), the critics' with
    their target networks too (5), in float32. Critics output ``n_quantiles`` values
    (TQC's default 25; SAC's one output makes this an overestimate by a layer)."""
    arch = policy_kwargs.get("net_arch", [256, 256])
    pi, qf = (arch.get("pi", []), arch.get("qf", [])) if isinstance(arch, Mapping) else (arch, arch)

    def mlp(sizes) -> int:
        return sum((a + 1) * b for a, b in zip(sizes[:-1], sizes[1:]))

    actor = mlp([obs_size, *pi, 2 * action_size])  # the mean and the log std heads
    critic = mlp([obs_size + action_size, *qf, int(policy_kwargs.get("n_quantiles", 25))])
    return 4 * (4 * actor + 5 * int(policy_kwargs.get("n_critics", 2)) * critic)


def _memory_bytes() -> int | None:
    """The machine's physical memory (None where the OS does not say)."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (AttributeError, ValueError, OSError):
        return None


def build_model(cls: type, policy: str, env, seed: int, kwargs: dict[str, Any], source: str):
    """The algorithm, built by its own constructor, which checks the values; when it
    refuses them, the key whose removal lets it build is named."""
    # torch fills a layer's weights as it allocates them, so networks larger than the
    # machine page for minutes before anything fails: refuse them before building.
    spaces = (env.observation_space, env.action_space)
    if all(getattr(space, "shape", None) is not None for space in spaces):
        need, have = network_bytes(kwargs.get("policy_kwargs") or {},
                                   *(math.prod(space.shape) for space in spaces)), _memory_bytes()
        if have is not None and need > have // 2:
            raise AlgoError(f"{source}: policy_kwargs.net_arch: these networks need about "
                            f"{need / 2**30:.1f} GiB to train, more than half of this machine's "
                            f"{have / 2**30:.1f} GiB")
    # What the constructors raise for a bad value (torch: RuntimeError for device=bogus).
    rejected = (TypeError, ValueError, AssertionError, KeyError, RuntimeError, AttributeError)
    try:
        model = cls(policy, env, seed=seed, verbose=0, **kwargs)
    except MemoryError as err:  # the replay buffer is allocated here, whole
        raise AlgoError(f"{source}: buffer_size: {kwargs.get('buffer_size')!r} transitions do not "
                        f"fit in memory ({err})") from None
    except rejected as err:
        culprit = "policy"
        for key in kwargs:
            try:
                cls(policy, env, seed=seed, verbose=0,
                    **{k: v for k, v in kwargs.items() if k != key})
            except rejected:
                continue
            culprit = key
            break
        value = kwargs.get(culprit, policy)
        raise AlgoError(f"{source}: {culprit}: {cls.__name__} rejects {value!r} ({err})") from None
    # TQC takes any number of dropped quantiles; dropping all of them leaves no target.
    dropped, critic = getattr(model, "top_quantiles_to_drop_per_net", None), getattr(model, "critic", None)
    if dropped is not None and dropped * critic.n_critics >= critic.quantiles_total:
        raise AlgoError(f"{source}: top_quantiles_to_drop_per_net: must be less than n_quantiles "
                        f"({critic.quantiles_total // critic.n_critics}), got {dropped!r}")
    return model
