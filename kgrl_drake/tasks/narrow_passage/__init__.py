"""The 2D narrow-passage world of the paper's simulation study (Sec. IV-A, Fig. 3-6).

- :func:`load_scenario` reads ``diagrams/narrow_passage.yaml`` into a typed
  :class:`NarrowPassageScenario` (overrides on top; errors name the field);
- :func:`generate_demonstrations` the 9 × 400 scripted demonstrations;
- :func:`fit_models` GMR reference, vanilla KMP mean and the KGRL stepper (cached);
- :func:`build_diagram` the Drake diagram for ``kgrl`` / ``residual`` / ``safe-residual``;
- :func:`add_world` only the MultibodyPlant part.

The diagram builder and the LeafSystems are imported on first use (the scenario schema
needs only Drake's config structs).
"""
from .demonstrations import generate_demonstrations
from .scenario import DEFAULT_SCENARIO, NarrowPassageScenario, load_scenario

_LAZY = {"build_diagram": "builder", "fit_models": "builder", "add_world": "builder",
         "METHODS": "builder", "NarrowPassageDiagram": "builder",
         "NarrowPassageModels": "builder", "NarrowPassageMonitor": "systems",
         "ResidualCommand": "systems", "INFO_FIELDS": "systems"}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["load_scenario", "NarrowPassageScenario", "DEFAULT_SCENARIO",
           "generate_demonstrations", *_LAZY]
