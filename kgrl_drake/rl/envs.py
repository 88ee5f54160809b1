"""Task name → gymnasium env, and the wrapper that makes episode resets resumable.

A task is resolved in this order:

1. a name given to :func:`register_task` in this process;
2. ``"package.module:factory"``: the module is imported and ``factory`` called, the way
   gymnasium's ``entry_point`` works. This is how the tests train on a small env of
   their own through the real ``kgrl train`` command, and how a user adds a task
   without touching this package;
3. anything else goes to ``kgrl_drake.envs.make_env(task, method, seed=..., **env_kwargs)``
   (``"narrow-passage"``, ``"bnc"``).

Every factory has the signature ``factory(method, *, seed=None, **env_kwargs) -> gym.Env``
(``make_env`` takes the task first).
"""
from __future__ import annotations

import copy
import importlib
from typing import Any, Callable

import gymnasium as gym
import numpy as np

EnvFactory = Callable[..., gym.Env]
_TASKS: dict[str, EnvFactory] = {}


def register_task(name: str, factory: EnvFactory) -> None:
    """Make ``name`` usable as a task in this process (``factory(method, *, seed, **kw)``)."""
    if not callable(factory):
        raise TypeError(f"register_task({name!r}): factory must be callable, got {factory!r}")
    _TASKS[name] = factory


def resolve_factory(task: str) -> EnvFactory:
    """The env factory for ``task`` (see the module docstring for the lookup order)."""
    if task in _TASKS:
        return _TASKS[task]
    if ":" in task:
        module_name, _, attr = task.partition(":")
        try:
            module = importlib.import_module(module_name)
        except ImportError as err:
            raise ValueError(f"task {task!r}: cannot import module {module_name!r} ({err})") from err
        factory = getattr(module, attr, None)
        if not callable(factory):
            raise ValueError(f"task {task!r}: module {module_name!r} has no callable {attr!r}")
        return factory

    def make(method: str, *, seed: int | None = None, **env_kwargs: Any) -> gym.Env:
        from kgrl_drake.envs import make_env

        return make_env(task, method, seed=seed, **env_kwargs)

    return make


def make_task_env(task: str, method: str, *, seed: int | None = None,
                  env_kwargs: dict[str, Any] | None = None) -> gym.Env:
    """Build the env of ``task`` for ``method``; checks that it is a gymnasium Env."""
    env = resolve_factory(task)(method, seed=seed, **dict(env_kwargs or {}))
    if not isinstance(env, gym.Env):
        raise TypeError(f"task {task!r} factory returned {type(env).__name__}, not a gymnasium.Env")
    return env


class ResumableResets(gym.Wrapper):
    """Remembers the env's RNG state just before each unseeded reset.

    SB3's vectorized env resets an episode inside the ``step`` that ends the previous one,
    so by the time a checkpoint is written at that episode boundary the next episode has
    already drawn its initial state. Saving the RNG state from *before* that reset and
    restoring it on resume makes the resumed run draw the same next episode.

    The env's randomness is ``env.unwrapped.np_random`` (gymnasium's convention) unless
    the unwrapped env provides ``get_rng_state()`` / ``set_rng_state(state)``, which then
    take precedence (for envs that keep further generators).
    """

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.pre_reset_rng_state: Any = None

    def _get_state(self) -> Any:
        base = self.env.unwrapped
        if hasattr(base, "get_rng_state") and hasattr(base, "set_rng_state"):
            return copy.deepcopy(base.get_rng_state())
        return copy.deepcopy(base.np_random.bit_generator.state)

    def _set_state(self, state: Any) -> None:
        base = self.env.unwrapped
        if hasattr(base, "get_rng_state") and hasattr(base, "set_rng_state"):
            base.set_rng_state(copy.deepcopy(state))
            return
        name = state["bit_generator"]
        bit_generator = getattr(np.random, name)()
        bit_generator.state = copy.deepcopy(state)
        base.np_random = np.random.Generator(bit_generator)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        self.pre_reset_rng_state = None if seed is not None else self._get_state()
        return self.env.reset(seed=seed, options=options)

    def restore_pre_reset_state(self, state: Any) -> None:
        """Set the RNG so that the next unseeded reset repeats the recorded one.

        One reset comes first, so that a seed the env still holds for its first reset
        (e.g. one given to its constructor) is spent and cannot override ``state``.
        """
        self.env.reset()
        self._set_state(state)
