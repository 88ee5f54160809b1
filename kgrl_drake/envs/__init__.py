"""Gymnasium envs of kgrl_drake: the narrow-passage study with the three action wirings of
the paper (KGRL, residual RL, safe residual RL), and KGRL on the BNC insertion.

    from kgrl_drake.envs import make_env
    env = make_env("narrow-passage", "kgrl", seed=0)

Importing this package registers the gymnasium ids ``kgrl/NarrowPassage-KGRL-v0``,
``kgrl/NarrowPassage-Residual-v0``, ``kgrl/NarrowPassage-SafeResidual-v0`` and
``kgrl/Bnc-KGRL-v0`` (``gymnasium.make(id, seed=..., scenario=..., **overrides)``).
pydrake is imported only when an env is built.

Both tasks share :class:`kgrl_drake.envs.drake_env.DrakeEnv`, the thin adapter.
"""
from __future__ import annotations

import gymnasium as gym

TASKS = ("narrow-passage", "bnc")
METHODS = ("kgrl", "residual", "safe-residual")
ENV_IDS = {
    ("narrow-passage", "kgrl"): "kgrl/NarrowPassage-KGRL-v0",
    ("narrow-passage", "residual"): "kgrl/NarrowPassage-Residual-v0",
    ("narrow-passage", "safe-residual"): "kgrl/NarrowPassage-SafeResidual-v0",
    ("bnc", "kgrl"): "kgrl/Bnc-KGRL-v0",
}
_ENTRY_POINTS = {"narrow-passage": "kgrl_drake.envs.narrow_passage:NarrowPassageEnv",
                 "bnc": "kgrl_drake.envs.bnc:make_bnc_env"}


def _normalise(task: str, method: str) -> tuple[str, str]:
    t = str(task).lower().replace("_", "-")
    m = str(method).lower().replace("_", "-")
    if t not in TASKS:
        raise ValueError(f"task: expected one of {TASKS}, got {task!r}")
    if m not in METHODS:
        raise ValueError(f"method: expected one of {METHODS}, got {method!r}")
    return t, m


def make_env(task: str, method: str, *, seed: int | None = None, scenario=None,
             **overrides) -> gym.Env:
    """Build the env for ``task`` and ``method``.

    ``seed`` seeds the first ``reset()`` and the action space; ``scenario`` is a scenario
    YAML path or loaded Scenario (default: the task's YAML in ``diagrams/``); ``overrides``
    replace scenario fields (nested with ``__``).
    """
    t, m = _normalise(task, method)
    if t == "narrow-passage":
        from .narrow_passage import NarrowPassageEnv

        return NarrowPassageEnv(m, scenario=scenario, seed=seed, **overrides)
    from .bnc import make_bnc_env

    return make_bnc_env(m, seed=seed, scenario=scenario, **overrides)


def _register() -> None:
    for (task, method), env_id in ENV_IDS.items():
        if env_id in gym.registry:
            continue
        gym.register(id=env_id, entry_point=_ENTRY_POINTS[task], kwargs={"method": method})


_register()

__all__ = ["make_env", "ENV_IDS", "TASKS", "METHODS"]
