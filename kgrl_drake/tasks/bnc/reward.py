"""The BNC task's reward (paper Eq. 22-23).

    r_t = r_a + r_f + r_T,  r_a = −w_a aᵀa,  r_f = −0.01 fᵀf,
    r_T = +60 at the step the connector locks, −50 at the step a collision is detected.

One deviation from Eq. 22: the action cost is on the agent's normalised action a ∈ [−1, 1]⁶
rather than on ξ. ξ is a pose target in metres and radians, so −0.01 ξᵀξ would weigh a
2 mm shift at 4e-8 per step — nothing — and would weigh the twist angle (−90°) more than
any position; on a the cost is scale-free, bounded (|r_a| ≤ 6 w_a per step) and, since
ξ_n = μ_n + diag(xi_scale) a, zero at the demonstrations' mean, as the paper's is for ξ = 0.
The weight on a is this project's (the scenario's ``kgrl.action_cost``, default
``W_ACTION``; why that value is measured in ``diagrams/bnc_insertion.yaml``), the force
weight the paper's.
f is the tared, filtered 6D wrench [torque (N m); force (N)] at the compliance centre.
"""
from __future__ import annotations

import numpy as np

R_SUCCESS = 60.0
R_COLLISION = -50.0
# The scenario's defaults for kgrl.action_cost and kgrl.force_cost (the only place they
# are defaulted: the monitor and step_reward take the scenario's values).
W_ACTION = 0.3
W_FORCE = 0.01


def step_reward(action, wrench, *, locked: bool, collided: bool, w_action: float,
                w_force: float) -> tuple[float, float, float]:
    """(r_a, r_f, r_T) of one step (Eq. 22-23); a collision outranks a lock. The weights
    are the scenario's ``kgrl.action_cost`` and ``kgrl.force_cost``."""
    a = np.asarray(action, dtype=float)
    f = np.asarray(wrench, dtype=float)
    r_T = R_COLLISION if collided else (R_SUCCESS if locked else 0.0)
    return -w_action * float(a @ a), -w_force * float(f @ f), r_T
