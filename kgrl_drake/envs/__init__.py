"""Gymnasium envs of kgrl_drake: the narrow-passage study with the three action wirings of
the paper (KGRL, residual RL, safe residual RL), and KGRL on the BNC insertion.

One registry, keyed by gymnasium id. Importing this package registers (id: task, method)

- ``kgrl/NarrowPassage-KGRL-v0``: ``narrow-passage``, ``kgrl``
- ``kgrl/NarrowPassage-Residual-v0``: ``narrow-passage``, ``residual``
- ``kgrl/NarrowPassage-SafeResidual-v0``: ``narrow-passage``, ``safe-residual``
- ``kgrl/Bnc-KGRL-v0``: ``bnc``, ``kgrl``

``gymnasium.make(id, seed=..., scenario=..., **overrides)`` builds one (wrapped by
gymnasium's checkers); :func:`make_env` ``(task, method)`` is the documented shortcut and
returns the env itself. The tasks and each task's methods are read off this table
(:func:`methods`), so nothing else keeps a list of them. pydrake is imported only when an
env is built.

Both tasks share :class:`kgrl_drake.envs.drake_env.DrakeEnv`, the thin adapter.
"""
from __future__ import annotations

import gymnasium as gym

#: (task, method) -> gymnasium id: the registry's one table.
ENV_IDS = {
    ("narrow-passage", "kgrl"): "kgrl/NarrowPassage-KGRL-v0",
    ("narrow-passage", "residual"): "kgrl/NarrowPassage-Residual-v0",
    ("narrow-passage", "safe-residual"): "kgrl/NarrowPassage-SafeResidual-v0",
    ("bnc", "kgrl"): "kgrl/Bnc-KGRL-v0",
}
_ENTRY_POINTS = {"narrow-passage": "kgrl_drake.envs.narrow_passage:NarrowPassageEnv",
                 "bnc": "kgrl_drake.envs.bnc:make_bnc_env"}
#: The tasks, in registry order.
TASKS = tuple(dict.fromkeys(task for task, _ in ENV_IDS))


class UnknownTaskError(ValueError):
    """A task, method or env id that is not in the registry; the message lists the known ones."""


def normalise(name: str, field: str = "task") -> str:
    """Lower case, ``_`` → ``-`` (``Safe_Residual`` → ``safe-residual``); ``field`` names a
    name that is not a string (None had become the task 'none')."""
    if not isinstance(name, str):
        raise UnknownTaskError(f"{field}: must be a string, got {name!r}")
    return name.lower().replace("_", "-")


def methods(task: str) -> tuple[str, ...]:
    """The methods registered for ``task`` (e.g. ``("kgrl",)`` for ``"bnc"``)."""
    t = normalise(task)
    if t not in TASKS:
        raise UnknownTaskError(f"task: unknown task {task!r}; known tasks: {', '.join(TASKS)}")
    return tuple(m for (tt, m) in ENV_IDS if tt == t)


def env_id(task: str, method: str) -> str:
    """The gymnasium id of ``task`` with ``method``; names the bad field otherwise."""
    t, m = normalise(task), normalise(method, "method")
    allowed = methods(t)
    if m not in allowed:
        raise UnknownTaskError(f"method: task {t!r} has methods {', '.join(allowed)}, "
                               f"got {method!r}")
    return ENV_IDS[(t, m)]


def task_and_method(gym_id: str) -> tuple[str, str]:
    """The ``(task, method)`` of one of this package's gymnasium ids."""
    for key, value in ENV_IDS.items():
        if value == gym_id:
            return key
    raise UnknownTaskError(f"env: unknown id {gym_id!r}; known ids: {', '.join(ENV_IDS.values())}")


def make_env(task: str, method: str, *, seed: int | None = None, scenario=None,
             **overrides) -> gym.Env:
    """Build the env for ``task`` and ``method`` from its registry entry (unwrapped).

    ``seed`` seeds the first ``reset()`` and the action space; ``scenario`` is a scenario
    YAML path or loaded Scenario (default: the task's YAML in ``diagrams/``); ``overrides``
    replace scenario fields.
    """
    spec = gym.spec(env_id(task, method))
    factory = gym.envs.registration.load_env_creator(spec.entry_point)
    return factory(**spec.kwargs, seed=seed, scenario=scenario, **overrides)


def _register() -> None:
    for (task, method), gym_id in ENV_IDS.items():
        if gym_id not in gym.registry:
            gym.register(id=gym_id, entry_point=_ENTRY_POINTS[task], kwargs={"method": method})


_register()

__all__ = ["make_env", "env_id", "methods", "task_and_method", "ENV_IDS", "TASKS",
           "UnknownTaskError"]
