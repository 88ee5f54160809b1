"""Per-episode uncertainty of the BNC task: the jack's pose error and friction variation.

The robot always acts in the *nominal* target frame; the jack is welded at the nominal
pose composed with this error. That mismatch is why a replayed demonstration can fail
(paper §IV-B: "kinematic and dynamic uncertainties").
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class JackError:
    """Error of the jack's pose on the board (in the board frame) and its friction factor.

    dx, dy: metres; dyaw: radians about the board normal; friction_scale multiplies the
    jack's Coulomb friction.
    """

    dx: float = 0.0
    dy: float = 0.0
    dyaw: float = 0.0
    friction_scale: float = 1.0

    def __post_init__(self) -> None:
        for name in ("dx", "dy", "dyaw", "friction_scale"):
            v = getattr(self, name)
            if not math.isfinite(v):
                raise ValueError(f"jack_error.{name}: must be finite, got {v!r}")
        if self.friction_scale <= 0:
            raise ValueError(f"jack_error.friction_scale: must be > 0, got {self.friction_scale!r}")

    @property
    def xy_norm(self) -> float:
        return math.hypot(self.dx, self.dy)

    def as_dict(self) -> dict:
        return {"dx": self.dx, "dy": self.dy, "dyaw_deg": math.degrees(self.dyaw),
                "friction_scale": self.friction_scale}


NOMINAL = JackError()


def draw_jack_error(scenario, seed: int | np.random.Generator) -> JackError:
    """Draw one episode's error: dx, dy ~ N(0, xy_sigma²), dyaw ~ N(0, yaw_sigma²),
    friction_scale ~ U(friction_scale) (the ``BncScenario``'s ``uncertainty``). Same seed,
    same error."""
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(
        np.random.SeedSequence([int(seed), 0xB4C]))
    u = scenario.uncertainty
    dx, dy = rng.normal(0.0, u.xy_sigma, size=2)
    dyaw = rng.normal(0.0, math.radians(u.yaw_sigma_deg))
    lo, hi = u.friction_scale
    return JackError(float(dx), float(dy), float(dyaw), float(rng.uniform(lo, hi)))
