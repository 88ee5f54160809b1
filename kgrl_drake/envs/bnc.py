"""KGRL on the BNC insertion (paper §IV-B, Eq. 21-23): a thin gymnasium factory over the
task's diagram (``kgrl_drake.tasks.bnc.kgrl_diagram``), as in Drake's cart-pole gym example.

- Action a ∈ Box(−1, 1)⁶ ([x y z a_z a_y a_x]): ξ_n = μ_n + diag(xi_scale) a (Eq. 17);
  a = 0 is the KGRL mean. ``xi_scale`` and the other KMP settings are the scenario's
  ``kgrl`` section (``diagrams/bnc_insertion.yaml``).
- Observation q_t = [t/T, pose / kgrl.pose_scale, wrench / kgrl.wrench_scale], clipped ±10
  (``kgrl_drake.tasks.bnc.kgrl_systems``).
- Reward Eq. 22-23 (``kgrl_drake.tasks.bnc.reward``); episode end: locked (success,
  terminated), a collision (the world's one criterion, terminated), or the time limit
  (truncated).
- Each ``reset`` draws the jack's pose error and friction from ``env.np_random`` (or uses
  ``jack_error``, or none with ``nominal=True``) and applies it in the Context, so the
  diagram is built once.

    from kgrl_drake.envs.bnc import make_bnc_env
    env = make_bnc_env("kgrl", seed=0)
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np

from kgrl_drake.kmp._checks import check_seed

from .drake_env import DrakeEnv

METHODS = ("kgrl",)


class BncKgrlEnv(DrakeEnv):
    """KGRL on the BNC insertion (see the module docstring).

    ``render_mode="rgb_array"``: ``render()`` returns a 640 x 480 camera image of the whole
    arm from Drake's VTK renderer (EGL, headless), ``kgrl_drake.tasks.bnc.render``.

    Args:
        method: ``"kgrl"``.
        scenario: a BNC scenario path, a loaded ``BncScenario``, or None (the default YAML).
        seed: seeds the first reset (the jack error draws) and the action space.
        demonstrations: a ``Demonstrations`` to learn from instead of the recorded ones.
        jack_error: a fixed ``JackError`` for every episode (overrides the draws).
        fixed_error_seed: the same for ``draw_jack_error(scenario, fixed_error_seed)``: one
            systematic error of the setup, the paper's setting (serialisable, so a run's
            ``config.yaml`` records it).
        nominal: no jack error in any episode.
        command_source: ``"lc-ns-kmp"`` (KGRL) or ``"vanilla-kmp"`` (the "LfD alone"
            baseline: the vanilla KMP's trajectory; the actions are ignored).
        overrides: scenario fields on top, as a nested mapping of its top-level fields,
            e.g. ``kgrl={"beta": 2.0}, monitor={"force_threshold": 2.0}`` — what
            ``env_kwargs.kgrl.beta=2.0`` parses to
            (``kgrl_drake.overrides.parse_overrides``).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(self, method: str = "kgrl", *, scenario=None, seed: int | None = None,
                 render_mode: str | None = None, demonstrations=None, jack_error=None,
                 fixed_error_seed: int | None = None, nominal: bool = False,
                 command_source: str = "lc-ns-kmp", **overrides):
        from kgrl_drake.tasks.bnc import BncScenario, JackError, draw_jack_error, load_scenario
        from kgrl_drake.tasks.bnc.kgrl import fit_from_scenario
        from kgrl_drake.tasks.bnc.kgrl_diagram import build_kgrl_diagram
        from kgrl_drake.tasks.bnc.kgrl_systems import (EPISODE_COLUMNS, INFO_TYPES, OBS_CLIP,
                                                       OBSERVATION_FIELDS)

        m = str(method).lower().replace("_", "-")
        if m not in METHODS:
            raise ValueError(f"method: the BNC env implements {list(METHODS)}, got {method!r}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode: expected None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        if jack_error is not None and not isinstance(jack_error, JackError):
            raise ValueError(f"jack_error: expected a JackError, got {type(jack_error).__name__}")
        given = [name for name, v in (("jack_error", jack_error), ("fixed_error_seed", fixed_error_seed),
                                      ("nominal", nominal or None)) if v is not None]
        if len(given) > 1:
            raise ValueError(f"{given[1]}: give only one of jack_error, fixed_error_seed, nominal")
        check_seed("fixed_error_seed", fixed_error_seed, allow_none=True)
        if isinstance(scenario, BncScenario):
            sc = load_scenario(defaults=scenario, overrides=overrides)
        else:
            sc = load_scenario(scenario, overrides=overrides)
        if sc.driver != "arm":
            raise ValueError(f"driver: the KGRL env needs the arm, got {sc.driver!r}")
        self.method, self.scenario = m, sc
        self.models = fit_from_scenario(sc, demonstrations)
        self.kgrl = build_kgrl_diagram(sc, self.models, command_source=command_source)
        self.bnc = self.kgrl.world
        if fixed_error_seed is not None:
            jack_error = draw_jack_error(sc, fixed_error_seed)
        self.fixed_jack_error, self.nominal, self.jack_error = jack_error, bool(nominal), None
        self.episode_columns = dict(EPISODE_COLUMNS)
        high = np.full(len(OBSERVATION_FIELDS), OBS_CLIP, dtype=np.float32)
        super().__init__(self.kgrl.diagram,
                         action_space=gym.spaces.Box(-1.0, 1.0, (6,), dtype=np.float32),
                         observation_space=gym.spaces.Box(-high, high, dtype=np.float32),
                         time_step=self.models.period,
                         max_episode_steps=self.kgrl.max_episode_steps, info_types=INFO_TYPES,
                         reset_state=self._reset_state, seed=seed)

    def _reset_state(self, context, np_random) -> None:
        from kgrl_drake.tasks.bnc import JackError, draw_jack_error

        if self.fixed_jack_error is not None:
            error = self.fixed_jack_error
        elif self.nominal:
            error = JackError()
        else:
            error = draw_jack_error(self.scenario, np_random)
        self.jack_error = error
        self.bnc.apply_jack_error(context, error)
        self.bnc.set_initial_pose(context, self.kgrl.start_pose)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = super().reset(seed=seed, options=options)
        info["jack_error"] = self.jack_error.as_dict()
        return obs, info

    def render(self):
        if self.render_mode is None:
            return None
        from kgrl_drake.tasks.bnc.render import render_view

        return render_view(self.bnc, self.context, "arm")


def make_bnc_env(method: str = "kgrl", *, seed: int | None = None, scenario=None,
                 **kwargs) -> BncKgrlEnv:
    """The BNC env for ``method`` (``"kgrl"``): the registry's entry point and the factory
    signature ``factory(method, *, seed, **env_kwargs)``."""
    return BncKgrlEnv(method, scenario=scenario, seed=seed, **kwargs)


__all__ = ["BncKgrlEnv", "make_bnc_env", "METHODS"]
