"""Which env a run trains on, and the wrapper that makes episode resets resumable.

:func:`resolve_env` turns what the user named into an :class:`EnvRef`:

1. one of the registry's gymnasium ids (``kgrl/NarrowPassage-KGRL-v0``; see
   :mod:`kgrl_drake.envs`): its task and method are read off the registry;
2. a registry task (``narrow-passage``, ``bnc``) and one of its methods;
3. a name given to :func:`register_task` in this process, or ``"package.module:factory"``
   (imported the way gymnasium's ``entry_point`` is): a custom env, for the tests' small
   env or a user's own task. The method is passed to the factory, which checks it.

Anything else is an unknown task. Every factory has the signature
``factory(method, *, seed=None, **env_kwargs) -> gym.Env``.
"""
from __future__ import annotations

import copy
import importlib
from dataclasses import dataclass
from typing import Any, Callable

import gymnasium as gym
import numpy as np

from kgrl_drake import envs as registry
from kgrl_drake.kmp._checks import check_seed

EnvFactory = Callable[..., gym.Env]
_TASKS: dict[str, EnvFactory] = {}


@dataclass(frozen=True)
class EnvRef:
    """A resolved env: the registry's task and method and their gymnasium id, or a custom
    task (``env_id`` None) with the method its factory is given."""

    task: str
    method: str
    env_id: str | None

    @property
    def hyperparams_key(self) -> str:
        """The key of this env's section in a zoo-format hyperparameters file."""
        return self.env_id or self.task


def register_task(name: str, factory: EnvFactory) -> None:
    """Make ``name`` usable as a task in this process (``factory(method, *, seed, **kw)``)."""
    if not callable(factory):
        raise TypeError(f"register_task({name!r}): factory must be callable, got {factory!r}")
    _TASKS[name] = factory


def resolve_env(task: str, method: str | None = None) -> EnvRef:
    """Resolve ``task`` (a gymnasium id, a task name, or a custom task) and ``method``."""
    if not isinstance(task, str) or not task:
        raise registry.UnknownTaskError(f"task: must be a non-empty string, got {task!r}")
    if task in registry.ENV_IDS.values():
        t, m = registry.task_and_method(task)
        if method is not None and registry.normalise(method, "method") != m:
            raise registry.UnknownTaskError(f"method: {task} is method {m!r}, got {method!r}")
        return EnvRef(t, m, task)
    if registry.normalise(task) in registry.TASKS:
        if method is None:
            raise registry.UnknownTaskError(
                f"method: task {task!r} needs one of {', '.join(registry.methods(task))}")
        gym_id = registry.env_id(task, method)
        return EnvRef(*registry.task_and_method(gym_id), gym_id)
    if task in _TASKS or ":" in task:
        if method is None:
            raise registry.UnknownTaskError(f"method: the custom task {task!r} needs a method")
        return EnvRef(task, str(method), None)
    raise registry.UnknownTaskError(
        f"task: unknown task {task!r}; known: {', '.join(registry.TASKS)}, the ids "
        f"{', '.join(registry.ENV_IDS.values())}, or module:factory for your own env")


def resolve_factory(task: str) -> EnvFactory:
    """The env factory of a custom task (a registered name or ``module:factory``)."""
    if task in _TASKS:
        return _TASKS[task]
    module_name, sep, attr = task.partition(":")
    if not sep:
        raise registry.UnknownTaskError(f"task: {task!r} is not a custom task")
    if not module_name.strip() or not attr.strip():
        raise ValueError(f"task {task!r}: expected module:factory, e.g. my_envs:make_env")
    try:
        module = importlib.import_module(module_name)
    except ImportError as err:
        raise ValueError(f"task {task!r}: cannot import module {module_name!r} ({err})") from err
    factory = getattr(module, attr, None)
    if not callable(factory):
        raise ValueError(f"task {task!r}: module {module_name!r} has no callable {attr!r}")
    return factory


def make_task_env(task: str, method: str | None, *, seed: int | None = None,
                  env_kwargs: dict[str, Any] | None = None, source: str | None = None) -> gym.Env:
    """Build the env of ``task`` for ``method``; checks that it is a gymnasium Env.

    ``source`` names where ``env_kwargs`` came from (a hyperparameter section, a run's
    config.yaml): a value the env refuses is then reported as ``<source>: env_kwargs: ...``,
    so the user knows which file to fix."""
    ref = resolve_env(task, method)
    check_seed("seed", seed, allow_none=True)  # the run's, not one of env_kwargs
    kwargs = dict(env_kwargs or {})
    prefix = f"{source}: " if source else ""
    for key in ("seed", "method"):  # the run's own settings, not env keywords
        if key in kwargs:
            raise ValueError(f"{prefix}env_kwargs.{key}: set by the run (--{key}), "
                             "not an env keyword")
    factory = None if ref.env_id is not None else resolve_factory(ref.task)  # its own errors
    try:
        if factory is None:
            env = registry.make_env(ref.task, ref.method, seed=seed, **kwargs)
        else:
            try:
                env = factory(ref.method, seed=seed, **kwargs)
            except TypeError as err:  # most often a callable that is not an env factory
                raise ValueError(f"task {task!r}: the factory failed on (method, seed=..., "
                                 f"**env_kwargs): {err}; an env factory takes (method, *, "
                                 f"seed=None, **env_kwargs)") from err
    except ValueError as err:
        if not source:
            raise
        raise ValueError(f"{prefix}env_kwargs: {err}") from err
    if not isinstance(env, gym.Env):
        raise TypeError(f"task {task!r} factory returned {type(env).__name__}, not a gymnasium.Env")
    return env


class ResumableResets(gym.Wrapper):
    """Seeds every episode's reset from its own generator, so resets can be resumed.

    The first reset's seed (SB3 passes the run's seed) starts a generator; every reset
    then calls ``env.reset(seed=k)`` with the next ``k`` it draws. Each episode's initial
    state is therefore a function of the run's seed and the episode's position alone,
    whatever the env does with its RNG between resets: gymnasium's contract that
    ``reset(seed=k)`` is reproducible is all that is needed.

    SB3's vectorized env resets an episode inside the ``step`` that ends the previous one,
    so when a checkpoint is written at that episode boundary the next episode has already
    been drawn. :attr:`pre_reset_rng_state` is the generator's state from *before* that
    draw; :meth:`restore_pre_reset_state` makes the next reset repeat that episode.
    """

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self._episodes = np.random.default_rng()
        self.pre_reset_rng_state: Any = None
        self.last_reset_seed: int | None = None
        self.last_reset_obs: Any = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            self._episodes = np.random.default_rng(seed)
        self.pre_reset_rng_state = copy.deepcopy(self._episodes.bit_generator.state)
        self.last_reset_seed = int(self._episodes.integers(0, 2**31 - 1))
        obs, info = self.env.reset(seed=self.last_reset_seed, options=options)
        self.last_reset_obs = np.array(obs, copy=True)
        return obs, info

    def restore_pre_reset_state(self, state: Any) -> None:
        """Set the generator so that the next unseeded reset repeats the recorded one."""
        bit_generator = getattr(np.random, state["bit_generator"])()
        bit_generator.state = copy.deepcopy(state)
        self._episodes = np.random.Generator(bit_generator)
