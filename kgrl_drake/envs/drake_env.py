"""``DrakeEnv``: a thin gymnasium adapter around a Drake diagram (used by both tasks).

Why not ``pydrake.gym.DrakeGymEnv``? In Drake 1.51.1 (see ``docs/drake-facts.md``):
its ``info_handler`` is silently ignored, so ``info`` is always ``{}`` and SB3 never sees
``is_success``; ``reset()`` runs ``Initialize()`` before resetting the context, which wipes
initialization events, and asserts that ``options`` is empty; and its example reports the
time limit as ``terminated``, which is wrong for TQC's bootstrapping. Working around all
three means re-implementing ``step``/``reset`` anyway, so this adapter does just that, in
~100 lines, and keeps DrakeGymEnv's port-naming conventions:

- input port ``actions``: the action, exactly as the agent sends it (Box(-1, 1)); scaling
  happens inside the diagram, where it is visible in the system graph;
- output port ``observations``: the observation vector;
- output port ``reward``: the scalar reward of the step just taken;
- output port ``info`` (this adapter's addition): a vector whose entries are named by
  ``info_types`` (name → bool/int/float). It must contain ``terminated`` (the task's own
  end: success or failure) and ``is_success``.

Episode semantics: one ``step`` advances the Simulator by ``time_step`` (one policy
period). ``terminated`` comes from the diagram; ``truncated`` is True when
``max_episode_steps`` steps have passed without termination (a time limit is never
reported as terminated). A simulator exception ends the episode: the Context is
half-advanced, so ``step`` raises until the next ``reset``. ``reset`` restores the
diagram's default context (time 0, all discrete state such as counters and the KMP step
index), lets ``reset_state`` randomise it from ``self.np_random``, then calls
``Simulator.Initialize()``.

Episode columns: a subclass declares ``episode_columns``, CSV column name → (info key,
reduction over the episode's steps, one of ``last``, ``sum``, ``max``, ``mean``), which
the training's ``episodes.csv`` adds after ``episode, success, return, length``.

Simulators and MultibodyPlants don't pickle: with SubprocVecEnv each worker must build its
own env (pass a factory such as ``lambda: make_env(...)``).
"""
from __future__ import annotations

from typing import Any, Callable, Mapping

import gymnasium as gym
import numpy as np

from kgrl_drake.kmp._checks import check_seed


class SimulationError(RuntimeError):
    """The Simulator raised during ``step``; the episode is over and needs ``reset()``."""


class DrakeEnv(gym.Env):
    """Gymnasium env over a Drake diagram with ``actions``/``observations``/``reward``/``info``
    ports. See the module docstring for the contract."""

    metadata = {"render_modes": []}
    #: CSV column -> (info key, reduction); see the module docstring.
    episode_columns: dict[str, tuple[str, str]] = {}

    def __init__(self, diagram, *, action_space: gym.spaces.Box,
                 observation_space: gym.spaces.Box, time_step: float, max_episode_steps: int,
                 info_types: Mapping[str, type],
                 reset_state: Callable[[Any, np.random.Generator], None] | None = None,
                 seed: int | None = None):
        from pydrake.systems.analysis import Simulator

        super().__init__()
        check_seed("seed", seed, allow_none=True)
        if not time_step > 0:
            raise ValueError(f"time_step: must be > 0, got {time_step!r}")
        if int(max_episode_steps) != max_episode_steps or max_episode_steps < 1:
            raise ValueError(f"max_episode_steps: must be an int >= 1, got {max_episode_steps!r}")
        for name in ("terminated", "is_success"):
            if name not in info_types:
                raise ValueError(f"info_types: must name {name!r}")
        self.action_space = action_space
        self.observation_space = observation_space
        self.time_step = float(time_step)
        self.max_episode_steps = int(max_episode_steps)
        self._info_types = dict(info_types)
        self._reset_state = reset_state
        self._diagram = diagram
        try:
            self._actions = diagram.GetInputPort("actions")
            self._obs_port = diagram.GetOutputPort("observations")
            self._reward_port = diagram.GetOutputPort("reward")
            self._info_port = diagram.GetOutputPort("info")
        except RuntimeError as err:
            raise ValueError(f"diagram: needs ports actions/observations/reward/info ({err})") from None
        if self._info_port.size() != len(self._info_types):
            raise ValueError(f"info_types: {len(self._info_types)} names for an info port of "
                             f"size {self._info_port.size()}")
        if self._actions.size() != action_space.shape[0]:
            raise ValueError(f"action_space: shape {action_space.shape} does not match the "
                             f"actions port (size {self._actions.size()})")
        self._simulator = Simulator(diagram)
        self._context = self._simulator.get_mutable_context()
        self._default_context = diagram.CreateDefaultContext()
        self._actions.FixValue(self._context, np.zeros(self._actions.size()))
        self._steps = 0
        self._pending_seed = seed
        self._needs_reset = True
        if seed is not None:
            self.action_space.seed(seed)

    # ---- accessors ------------------------------------------------------------------
    @property
    def diagram(self):
        return self._diagram

    @property
    def simulator(self):
        return self._simulator

    @property
    def context(self):
        return self._context

    @property
    def elapsed_steps(self) -> int:
        return self._steps

    # ---- gymnasium API ----------------------------------------------------------------
    def _observation(self) -> np.ndarray:
        return np.asarray(self._obs_port.Eval(self._context), dtype=self.observation_space.dtype)

    def _info(self) -> dict:
        vec = self._info_port.Eval(self._context)
        out = {}
        for (name, kind), value in zip(self._info_types.items(), vec):
            out[name] = bool(value > 0.5) if kind is bool else (
                int(round(value)) if kind is int else float(value))
        return out

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        # The constructor's seed applies to the first reset only, whether or not that
        # reset passes its own seed (else a later seedless reset would replay episode 0).
        check_seed("seed", seed, allow_none=True)
        if seed is None:
            seed = self._pending_seed
        self._pending_seed = None
        super().reset(seed=seed)
        self._context.SetTimeStateAndParametersFrom(self._default_context)
        if self._reset_state is not None:
            self._reset_state(self._context, self.np_random)
        self._actions.FixValue(self._context, np.zeros(self._actions.size()))
        self._simulator.Initialize()
        self._steps = 0
        self._needs_reset = False
        info = {name: kind(0) for name, kind in self._info_types.items() if name != "terminated"}
        return self._observation(), info

    def step(self, action):
        if self._needs_reset:
            raise RuntimeError("step: call reset() first (the episode has ended, its "
                               "simulation failed, or it never began)")
        try:
            a = np.asarray(action, dtype=float)
        except (TypeError, ValueError) as err:
            raise ValueError(f"action: must be numbers, got {action!r} ({err})") from None
        if a.size != self.action_space.shape[0]:
            raise ValueError(f"action: expected shape {self.action_space.shape}, got "
                             f"shape {a.shape}")
        a = a.reshape(self.action_space.shape)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action: must be finite, got {a}")
        a = np.clip(a, self.action_space.low, self.action_space.high)
        self._actions.FixValue(self._context, a)
        try:
            self._simulator.AdvanceTo((self._steps + 1) * self.time_step)
        except RuntimeError as err:
            # The Context is half-advanced; continuing from it would be garbage.
            self._needs_reset = True
            raise SimulationError(f"simulation failed at step {self._steps} "
                                  f"(t = {self._context.get_time():.4f} s): {err}; "
                                  f"call reset() to start a new episode") from err
        self._steps += 1
        obs = self._observation()
        reward = float(self._reward_port.Eval(self._context)[0])
        info = self._info()
        terminated = bool(info.pop("terminated"))
        truncated = (not terminated) and self._steps >= self.max_episode_steps
        if terminated or truncated:
            self._needs_reset = True
        return obs, reward, terminated, truncated, info
