"""The scripted BNC demonstrator: a human-like hand-guided insertion, as waypoints.

The demonstrator knows the true geometry (the jack frame J and the locked pose T, see
``models/bnc/generate_bnc_models.py``). In T's coordinates (z points into the jack, the
lugs enter the axial slots at a_z = −90° and reach the slots' closed end at a_z = 0):

1. approach: from a random start above the board to a hover 10 mm above the seat (the
   sleeve mouth 3 mm above the jack), twisted to the slot entry;
2. land: down onto the jack's top face, where a person's hand puts it — not on the
   axis — slowing down before contact, and press lightly;
3. feel the way in: slide along the top face to the axis until the sleeve drops over
   the jack, then push down the axis to just past the seat;
4. lock: turn a_z from −90° to just past 0° along the circumferential slot, then hold.

**Variation model** (what differs between two demonstrations, seeded), chosen so that the
demonstrations vary where the task allows it and agree where it doesn't, like a person
hand-guiding the robot:

=====================  ====================================================================
start pose             x, y ~ U(±8 mm), z −30 ± 4 mm, twist −90° ± N(0, 5°), tilt N(0, 1°)
hover (alignment)      x, y ~ N(0, ``hover_sigma`` = 1.0 mm): a person lines the plug up by
                       eye, to about a millimetre
landing                x, y ~ N(0, ``landing_sigma`` = 0.7 mm): the plug lands where the
                       hand put it, as far off the axis as the setup's pose uncertainty
                       (0.7 mm per axis), and is slid onto the axis by feel
insertion, lock        on the axis (the sleeve's 0.2 mm clearance leaves nothing to vary),
                       the same 0.8 mm push past the seat: depth at the lock agrees
timing                 each phase ×U(0.85, 1.2), pauses U(0, 0.15 s), the turn's overshoot
                       U(0.2°, 1.0°)
=====================  ====================================================================

So the GMR variance of x, y is wide (≈ 1 mm) from the approach to the landing and narrow
once the sleeve is on the jack; depth and angles agree at the lock; the timing varies.
``generate_demonstrations`` (``kgrl_drake.tasks.bnc.demonstrations``) records the poses by
running this script in the simulated world (kinesthetic teaching).
"""
from __future__ import annotations

import math

import numpy as np

DEG = math.pi / 180.0
ENTRY_TWIST = -90.0 * DEG
HOVER_Z = -0.010          # 10 mm above the seat (the sleeve mouth 3 mm above the jack)
LAND_Z = -0.0065          # the mouth meets the jack's top at -7 mm: 0.5 mm press, ~1 N
SLIDE_Z = -0.0060         # the press while sliding onto the axis
PUSH_Z = 0.0008           # command 0.8 mm past the seat: ~1.6 N at 2000 N/m
HOVER_SIGMA = 0.0010      # m, per axis
LANDING_SIGMA = 0.0007    # m, per axis (the scenario's jack pose uncertainty)


def scripted_waypoints(seed: int | np.random.Generator = 0, *, variation: bool = True,
                       hover_sigma: float = HOVER_SIGMA, landing_sigma: float = LANDING_SIGMA):
    """Waypoints (times (K,), poses (K, 6)) of one demonstration in the TRUE target frame
    (first-order hold between them). ``variation=False``: the nominal script, on the axis,
    with mid-range timing."""
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(
        np.random.SeedSequence([int(seed), 0xDE40]))
    v = 1.0 if variation else 0.0

    def speed():  # duration factor of a phase
        return float(rng.uniform(0.85, 1.2)) if variation else 1.0

    def pause(hi=0.15):
        return float(rng.uniform(0.0, hi)) if variation else 0.5 * hi

    def lateral(sigma):
        return rng.normal(0.0, sigma, size=2) * v

    start = np.array([*(rng.uniform(-0.008, 0.008, size=2) * v),
                      -0.030 + float(rng.uniform(-0.004, 0.004)) * v,
                      ENTRY_TWIST + float(rng.normal(0.0, 5.0 * DEG)) * v,
                      float(rng.normal(0.0, 1.0 * DEG)) * v,
                      float(rng.normal(0.0, 1.0 * DEG)) * v])
    times, poses = [0.0], [start]

    def go(duration, pose):
        times.append(times[-1] + duration)
        poses.append(np.asarray(pose, dtype=float))

    # 1. approach: hover above the jack, twisted to the slot entry, upright.
    d = lateral(hover_sigma)
    go(1.0 * speed(), [d[0], d[1], HOVER_Z, ENTRY_TWIST, 0.0, 0.0])
    go(0.2 + pause(), poses[-1])
    # 2. land on the jack's top face, off the axis by the hand's error: quickly to just
    # above it, then slowly into contact.
    d = lateral(landing_sigma)
    go(0.25 * speed(), [d[0], d[1], LAND_Z - 0.001, ENTRY_TWIST, 0.0, 0.0])
    go(0.35 * speed(), [d[0], d[1], LAND_Z, ENTRY_TWIST, 0.0, 0.0])
    go(0.1 + pause(0.1), poses[-1])
    # 3. slide onto the axis, then push down it to just past the seat.
    go(0.4 * speed(), [0.0, 0.0, SLIDE_Z, ENTRY_TWIST, 0.0, 0.0])
    go(0.9 * speed(), [0.0, 0.0, PUSH_Z, ENTRY_TWIST, 0.0, 0.0])
    go(0.2 + pause(), poses[-1])
    # 4. lock: the quarter turn, to just past the slot's closed end; hold.
    overshoot = float(rng.uniform(0.2, 1.0)) * DEG if variation else 0.5 * DEG
    go(1.8 * speed(), [0.0, 0.0, PUSH_Z, overshoot, 0.0, 0.0])
    go(0.3 + pause(), poses[-1])
    return np.array(times), np.array(poses)
