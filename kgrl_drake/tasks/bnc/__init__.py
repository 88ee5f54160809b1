"""The BNC connector task (paper §IV-B), simulated in Drake.

Public API:
- ``load_scenario(path=None, *, overrides=None, defaults=None) -> BncScenario``, ``ScenarioError``
- ``build_bnc_diagram(scenario, *, policy=None, meshcat=None) -> BncDiagram`` (``BncDiagram.apply_jack_error(context, error)``)
- ``JackError``, ``draw_jack_error(scenario, seed)``
- ``run_episode(scenario=None, *, policy="scripted", seed=0, nominal=False, ...) -> dict``
- ``scripted_waypoints(seed)``, ``generate_demonstrations(n=5, seed=0, n_samples=400)``
- ``PoseTrajectorySource`` (poses convert with ``kgrl_drake.systems.pose6_to_rigid_transform``)
- ``PoseSliderRecorder`` (interactive meshcat demonstrations)

Heavy modules (pydrake) load on first use of a name, so ``import kgrl_drake.tasks.bnc``
stays cheap.
"""
from __future__ import annotations

import importlib

_EXPORTS = {
    "load_scenario": "scenario", "BncScenario": "scenario", "ScenarioError": "scenario",
    "DEFAULT_SCENARIO": "scenario", "scenario_yaml": "scenario",
    "KgrlSettings": "scenario", "DemoSettings": "scenario",
    "JackError": "uncertainty", "draw_jack_error": "uncertainty",
    "build_bnc_diagram": "builder", "BncDiagram": "builder", "X_JT": "builder",
    "run_episode": "episode", "make_policy": "episode",
    "scripted_waypoints": "demonstrator", "generate_demonstrations": "demonstrations",
    "PoseTrajectorySource": "policies", "POSE_NAMES": "policies",
    "PoseSliderRecorder": "recorder", "record_interactively": "recorder",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        module = importlib.import_module(f"kgrl_drake.tasks.bnc.{_EXPORTS[name]}")
        return getattr(module, name)
    raise AttributeError(f"module 'kgrl_drake.tasks.bnc' has no attribute {name!r}")
