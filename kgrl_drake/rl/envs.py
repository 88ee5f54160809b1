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
    """Seeds every episode's reset from its own generator, so resets can be resumed.

    The first reset's seed (SB3 passes the run's seed) starts a generator; every reset
    then calls ``env.reset(seed=k)`` with the next ``k`` it draws. Each episode's initial
    state is therefore a function of the run's seed and the episode's position alone,
    whatever the env does with its RNG between resets (a constructor seed it still holds,
    extra generators, draws during ``step``): gymnasium's contract that ``reset(seed=k)``
    is reproducible is all that is needed.

    SB3's vectorized env resets an episode inside the ``step`` that ends the previous one,
    so when a checkpoint is written at that episode boundary the next episode has already
    been drawn. :attr:`pre_reset_rng_state` is the generator's state from *before* that
    draw; restoring it on resume makes the resumed run reset into the same episode.
    """

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self._episodes = np.random.default_rng()
        self.pre_reset_rng_state: Any = None
        self.last_reset_seed: int | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            self._episodes = np.random.default_rng(seed)
        self.pre_reset_rng_state = copy.deepcopy(self._episodes.bit_generator.state)
        self.last_reset_seed = int(self._episodes.integers(0, 2**31 - 1))
        return self.env.reset(seed=self.last_reset_seed, options=options)

    def restore_pre_reset_state(self, state: Any) -> None:
        """Set the generator so that the next unseeded reset repeats the recorded one."""
        bit_generator = getattr(np.random, state["bit_generator"])()
        bit_generator.state = copy.deepcopy(state)
        self._episodes = np.random.Generator(bit_generator)
