"""The algorithms ``kgrl train --algo NAME`` can run, as in rl-baselines3-zoo's ``ALGOS``.

Entries are ``"module:Class"`` strings, imported on first use, so that the command line
can list the names without importing torch. Plugging in another SB3 off-policy algorithm
(e.g. a faster TQC subclass) is one line here.
"""
from __future__ import annotations

import importlib
import inspect
from typing import Any, Mapping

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
    """Raise :class:`AlgoError` naming a keyword ``cls.__init__`` does not accept.

    Values are left to the algorithm itself, which checks them when it is built.
    """
    params = _init_parameters(cls)
    for key in kwargs:
        if key in RUN_ARGUMENTS or key not in params:
            allowed = sorted(params - RUN_ARGUMENTS)
            raise AlgoError(f"{source}: {key}: not a {cls.__name__} argument "
                            f"(allowed: {', '.join(allowed)})")
