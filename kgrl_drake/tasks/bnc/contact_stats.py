"""Contact statistics of the plug: net contact force, peak force, interpenetration.

Reads the plant's ``contact_results`` (point contact) every ``period`` and keeps, in the
Context's discrete state, the running maxima that the benchmark and ``kgrl sim`` report:

  state = [force_now, max_force, penetration_now, max_penetration, contact_steps]

* force: |net contact force on the plug| (N), summed over all its contact points
  (unfiltered: it spikes for a millisecond when the plug lands; the collision criterion
  is ``kgrl_drake.systems.CollisionMonitor``'s, on filtered signals);
* penetration: the largest point-pair depth (m) involving the plug;
* contact_steps: number of updates with at least one plug contact.
"""
from __future__ import annotations

import math

import numpy as np
from pydrake.multibody.plant import ContactResults
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

STATS_NAMES = ("force_now", "max_force", "penetration_now", "max_penetration",
               "contact_steps")


class PlugContactStats(LeafSystem):
    """Input ``contact_results`` (the plant's); output ``contact_stats`` (the 5 STATS_NAMES)."""

    def __init__(self, plug_body_indices, *, period: float = 0.001):
        super().__init__()
        self._plug = {int(i) for i in plug_body_indices}
        self._contacts = self.DeclareAbstractInputPort(
            "contact_results", AbstractValue.Make(ContactResults()))
        self._state = self.DeclareDiscreteState(np.zeros(len(STATS_NAMES)))
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareStateOutputPort("contact_stats", self._state)

    def measure(self, results: ContactResults) -> tuple[float, float, int]:
        """(|net force on the plug|, max depth, number of plug contacts) for one result."""
        fx = fy = fz = 0.0
        depth, n = 0.0, 0
        plug = self._plug
        for i in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(i)
            a_in, b_in = int(info.bodyA_index()) in plug, int(info.bodyB_index()) in plug
            if a_in == b_in:
                continue  # not the plug's, or internal to it
            f = info.contact_force()                # force on B
            if b_in:
                fx, fy, fz = fx + f[0], fy + f[1], fz + f[2]
            else:
                fx, fy, fz = fx - f[0], fy - f[1], fz - f[2]
            n += 1
            d = info.point_pair().depth
            if d > depth:
                depth = d
        return math.sqrt(fx * fx + fy * fy + fz * fz), depth, n

    def _update(self, context, discrete_state) -> None:
        # discrete_state starts as a copy of the current state: update it in place.
        x = discrete_state.get_mutable_vector(self._state).get_mutable_value()
        force, depth, n = self.measure(self._contacts.Eval(context))
        x[0] = force
        if force > x[1]:
            x[1] = force
        x[2] = depth
        if depth > x[3]:
            x[3] = depth
        if n > 0:
            x[4] += 1.0
