"""Collision monitor: the event that gives the terminal reward r_T = −50 in the BNC task
(paper §IV-B) and the per-episode collision counts.

A collision, at one instant, is any of
  (a) a contact between any "forbidden" body (e.g. every arm link) and any "environment"
      body (e.g. the task board), read from the plant's contact results (point-pair and
      hydroelastic);
  (b) anomalous joint torques, as a torque-controlled arm detects collisions: the arm's
      external joint torques (connect the plant's ``generalized_contact_forces`` output of
      the arm's model instance to ``external_joint_torques``), first-order low-pass
      filtered at ``torque_cutoff_hz``, above ``joint_torque_thresholds`` on any joint;
  (c) a force on the tool above ``force_threshold``: the norm of the force part of the
      ``wrench`` input (a WrenchSensor's tared, filtered output) and/or the norm of the
      net contact force on the ``tool_bodies``; with ``force_cutoff_hz``, that norm first
      goes through a first-order low-pass at that cutoff, so only a *sustained* force
      counts (a tool pressing on an obstacle), not a short impact spike.

Both low-passes (joint torques, tool force) are the same first-order discrete filter,
y_k = y_{k-1} + alpha (u_k - y_{k-1}) with alpha = 1 - exp(-2 pi f_c T) at the update
period T (a step of height H crosses a threshold F < H after about
-ln(1 - F / H) / (2 pi f_c) seconds).

The latched flag, the event count, the largest force seen and the filters' states live
in the discrete state, updated periodically, so a Simulator reset (``SetDefaultContext``)
clears them.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import ContactResults
from pydrake.multibody.tree import BodyIndex, ModelInstanceIndex
from pydrake.systems.framework import BasicVector, LeafSystem

__all__ = ["CollisionMonitor", "resolve_bodies"]

# Discrete state: [latched, count, max force, previous hit, max torque ratio,
#   max low-passed force, then the filters' states: low-passed force (1, with
#   force_cutoff_hz), low-passed joint torques (n, with joint_torque_thresholds)].
_LATCHED, _COUNT, _MAXF, _PREV, _TAU_RATIO, _MAX_LPF, _FILTERS = 0, 1, 2, 3, 4, 5, 6


def low_pass_gain(cutoff_hz, period: float, field: str) -> float:
    """alpha of the first-order discrete low-pass y += alpha (u - y) at ``cutoff_hz``
    sampled every ``period`` (the exact discretization of 1 / (1 + s / (2 pi f_c)))."""
    if isinstance(cutoff_hz, bool) or not isinstance(cutoff_hz, (int, float, np.floating)) \
            or not (cutoff_hz > 0 and math.isfinite(cutoff_hz)):
        raise ValueError(f"{field}: must be > 0, got {cutoff_hz!r}")
    return 1.0 - math.exp(-2.0 * math.pi * float(cutoff_hz) * period)


def resolve_bodies(plant, spec, field: str) -> set[int]:
    """Body indices from a list of: body names (str), ``(name, model_instance)``,
    RigidBody objects, BodyIndex, or ModelInstanceIndex (all bodies of that instance)."""
    if spec is None:
        return set()
    if isinstance(spec, (str, ModelInstanceIndex, BodyIndex)) or hasattr(spec, "body_frame"):
        spec = [spec]
    out: set[int] = set()
    for item in spec:
        try:
            if isinstance(item, ModelInstanceIndex):
                out.update(int(b) for b in plant.GetBodyIndices(item))
            elif isinstance(item, BodyIndex):
                out.add(int(plant.get_body(item).index()))
            elif isinstance(item, str):
                out.add(int(plant.GetBodyByName(item).index()))
            elif isinstance(item, tuple) and len(item) == 2 and isinstance(item[0], str):
                out.add(int(plant.GetBodyByName(item[0], item[1]).index()))
            elif hasattr(item, "body_frame"):
                out.add(int(item.index()))
            else:
                raise TypeError(f"unsupported entry type {type(item).__name__}")
        except (RuntimeError, TypeError) as exc:
            raise ValueError(f"{field}: cannot resolve {item!r} to plant bodies ({exc})") from exc
    return out


class CollisionMonitor(LeafSystem):
    """Flags forbidden contacts and excessive tool force; latches them in the Context.

    Args:
        plant: the finalized MultibodyPlant whose contact results are read.
        forbidden_bodies: bodies that must not touch the environment (names, RigidBody,
            BodyIndex, or a ModelInstanceIndex for all of its bodies).
        environment_bodies: the bodies they must not touch (same forms).
        force_threshold: a tool force above this [N] counts as a collision (``inf``:
            disabled).
        force_cutoff_hz: optional; low-pass the tool force at this cutoff [Hz] before the
            threshold (None: the instantaneous force is compared, no filter).
        tool_bodies: optional; the net contact force on these bodies is compared with the
            threshold (besides the ``wrench`` input, if connected).
        period: update period of the latched state [s] (default: the plant's time step).

    Ports:
        contact_results (input, abstract ContactResults): connect
            ``plant.get_contact_results_output_port()``.
        wrench (input, 6, optional): [torque; force] on the tool, e.g. a WrenchSensor's
            ``wrench`` output (tared); its force norm is compared with the threshold.
        collision (output, 1): 1.0 if a collision holds at this instant, else 0.0.
        force (output, 1): the tool force magnitude at this instant [N].
        collision_latched (output, 1): 1.0 once any periodic update saw a collision.
        collision_count (output, 1): number of collision events (rising edges of
            ``collision`` across updates).
        max_force (output, 1): the largest tool force seen by the updates [N] (before
            the ``force_cutoff_hz`` low-pass).
        low_pass_force, max_low_pass_force (outputs, 1, only with ``force_cutoff_hz``):
            the low-passed tool force that is compared with ``force_threshold`` [N], now
            and the largest seen so far.
        external_joint_torques (input, n, only with ``joint_torque_thresholds``): the
            arm's external joint torques [N m].
        filtered_joint_torques (output, n, only with ``joint_torque_thresholds``): their
            low-pass filtered value [N m]; ``max_joint_torque_ratio`` (output, 1): the
            largest |filtered torque| / threshold seen so far (>= 1 is a collision).
    """

    def __init__(self, plant, *, forbidden_bodies=None, environment_bodies=None,
                 force_threshold: float = math.inf, tool_bodies=None, period=None,
                 joint_torque_thresholds=None, torque_cutoff_hz: float = 10.0,
                 force_cutoff_hz: float | None = None):
        super().__init__()
        if not plant.is_finalized():
            raise ValueError("plant must be finalized before building the CollisionMonitor")
        if period is None:
            period = plant.time_step()
        if not (period > 0 and math.isfinite(period)):
            raise ValueError(f"period must be > 0 (a continuous plant needs an explicit period), got {period}")
        if not (force_threshold > 0):
            raise ValueError(f"force_threshold must be > 0 (inf disables it), got {force_threshold}")
        self._forbidden = resolve_bodies(plant, forbidden_bodies, "forbidden_bodies")
        self._environment = resolve_bodies(plant, environment_bodies, "environment_bodies")
        self._tool = resolve_bodies(plant, tool_bodies, "tool_bodies")
        if bool(self._forbidden) != bool(self._environment):
            raise ValueError("forbidden_bodies and environment_bodies must be given together")
        if self._forbidden & self._environment:
            raise ValueError("forbidden_bodies and environment_bodies overlap: "
                             f"{sorted(self._forbidden & self._environment)}")
        self._threshold = float(force_threshold)
        # The low-passed signals, in the state from _FILTERS on: [force (1)?, torques (n)?],
        # one filter with one gain per entry.
        gains = []
        self._lp_force = force_cutoff_hz is not None
        if self._lp_force:
            gains.append(low_pass_gain(force_cutoff_hz, period, "force_cutoff_hz"))
        self._tau_thr = None
        if joint_torque_thresholds is not None:
            thr = np.asarray(joint_torque_thresholds, dtype=float)
            if thr.ndim != 1 or thr.size < 1 or not np.all(thr > 0):
                raise ValueError(f"joint_torque_thresholds: expected positive numbers, got "
                                 f"{joint_torque_thresholds!r}")
            self._tau_thr = thr
            gains += [low_pass_gain(torque_cutoff_hz, period, "torque_cutoff_hz")] * thr.size
        self._alpha = np.array(gains)
        self._tau = _FILTERS + int(self._lp_force)  # first filtered joint torque
        # Hydroelastic contacts report geometry ids; map them to bodies once.
        self._geometry_body: dict = {}
        for b in range(plant.num_bodies()):
            body = plant.get_body(BodyIndex(b))
            for gid in plant.GetCollisionGeometriesForBody(body):
                self._geometry_body[gid] = int(body.index())

        self._contact_port = self.DeclareAbstractInputPort(
            "contact_results", AbstractValue.Make(ContactResults()))
        self._wrench_port = self.DeclareVectorInputPort("wrench", 6)
        n_tau = 0 if self._tau_thr is None else self._tau_thr.size
        self._state_index = self.DeclareDiscreteState(np.zeros(_FILTERS + self._alpha.size))
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareVectorOutputPort("collision", 1, self._calc_collision)
        self.DeclareVectorOutputPort("force", 1, self._calc_force)
        xd = {self.xd_ticket()}
        self.DeclareVectorOutputPort("collision_latched", 1, self._calc_latched, prerequisites_of_calc=xd)
        self.DeclareVectorOutputPort("collision_count", 1, self._calc_count, prerequisites_of_calc=xd)
        self.DeclareVectorOutputPort("max_force", 1, self._calc_max_force, prerequisites_of_calc=xd)
        if self._lp_force:
            self.DeclareVectorOutputPort("low_pass_force", 1, self._calc_lp_force,
                                         prerequisites_of_calc=xd)
            self.DeclareVectorOutputPort("max_low_pass_force", 1, self._calc_max_lp_force,
                                         prerequisites_of_calc=xd)
        if self._tau_thr is not None:
            self._tau_port = self.DeclareVectorInputPort("external_joint_torques", n_tau)
            self.DeclareVectorOutputPort("filtered_joint_torques", n_tau, self._calc_tau,
                                         prerequisites_of_calc=xd)
            self.DeclareVectorOutputPort("max_joint_torque_ratio", 1, self._calc_tau_ratio,
                                         prerequisites_of_calc=xd)

    def get_contact_results_input_port(self):
        return self._contact_port

    def get_wrench_input_port(self):
        return self._wrench_port

    # -- instantaneous evaluation --------------------------------------------------------
    def _pairs_and_tool_force(self, context):
        """Yields ((body_a, body_b), force on b in W) for every contact."""
        results: ContactResults = self._contact_port.Eval(context)
        for i in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(i)
            yield int(info.bodyA_index()), int(info.bodyB_index()), np.asarray(info.contact_force())
        for i in range(results.num_hydroelastic_contacts()):
            info = results.hydroelastic_contact_info(i)
            surface = info.contact_surface()
            a = self._geometry_body.get(surface.id_M(), -1)
            b = self._geometry_body.get(surface.id_N(), -1)
            # F_Ac_W is the force on body A (geometry M); B gets its negative.
            yield a, b, -np.asarray(info.F_Ac_W().translational())

    def _evaluate(self, context) -> tuple[bool, float]:
        """(a forbidden contact, the tool force [N]) at this instant."""
        # The same sums as iterating ``_pairs_and_tool_force``, inlined: this runs every
        # update (once per plant step), and each pybind accessor call counts.
        results: ContactResults = self._contact_port.Eval(context)
        forbidden, environment, tool = self._forbidden, self._environment, self._tool
        forbidden_contact = False
        fx = fy = fz = 0.0
        for i in range(results.num_point_pair_contacts()):
            info = results.point_pair_contact_info(i)
            a, b = int(info.bodyA_index()), int(info.bodyB_index())
            if (a in forbidden and b in environment) or (b in forbidden and a in environment):
                forbidden_contact = True
            if tool:
                b_tool, a_tool = b in tool, a in tool
                if b_tool != a_tool:
                    f = info.contact_force()          # on B
                    if a_tool:
                        fx, fy, fz = fx - f[0], fy - f[1], fz - f[2]
                    else:
                        fx, fy, fz = fx + f[0], fy + f[1], fz + f[2]
        for i in range(results.num_hydroelastic_contacts()):
            info = results.hydroelastic_contact_info(i)
            surface = info.contact_surface()
            a = self._geometry_body.get(surface.id_M(), -1)
            b = self._geometry_body.get(surface.id_N(), -1)
            if (a in forbidden and b in environment) or (b in forbidden and a in environment):
                forbidden_contact = True
            if tool:
                b_tool, a_tool = b in tool, a in tool
                if b_tool != a_tool:
                    # F_Ac_W is the force on body A (geometry M); B gets its negative.
                    f = info.F_Ac_W().translational()
                    if a_tool:
                        fx, fy, fz = fx + f[0], fy + f[1], fz + f[2]
                    else:
                        fx, fy, fz = fx - f[0], fy - f[1], fz - f[2]
        force = math.sqrt(fx * fx + fy * fy + fz * fz) if tool else 0.0
        if self._wrench_port.HasValue(context):
            w = self._wrench_port.Eval(context)
            force = max(force, math.sqrt(w[3] * w[3] + w[4] * w[4] + w[5] * w[5]))
        return forbidden_contact, force

    def _filtered_over(self, x) -> bool:
        """The low-passed signals in the state ``x`` over their thresholds."""
        if self._lp_force and x[_FILTERS] > self._threshold:
            return True
        return self._tau_thr is not None and bool(np.any(np.abs(x[self._tau:]) > self._tau_thr))

    def _calc_collision(self, context, output: BasicVector):
        forbidden, force = self._evaluate(context)
        hit = (forbidden or (not self._lp_force and force > self._threshold)
               or self._filtered_over(self._state(context)))
        output.SetAtIndex(0, 1.0 if hit else 0.0)

    def _calc_force(self, context, output: BasicVector):
        output.SetAtIndex(0, self._evaluate(context)[1])

    def _state(self, context):
        return context.get_discrete_state(self._state_index).get_value()

    def _calc_latched(self, context, output: BasicVector):
        output.SetAtIndex(0, self._state(context)[_LATCHED])

    def _calc_count(self, context, output: BasicVector):
        output.SetAtIndex(0, self._state(context)[_COUNT])

    def _calc_max_force(self, context, output: BasicVector):
        output.SetAtIndex(0, self._state(context)[_MAXF])

    def _calc_lp_force(self, context, output: BasicVector):
        output.SetAtIndex(0, self._state(context)[_FILTERS])

    def _calc_max_lp_force(self, context, output: BasicVector):
        output.SetAtIndex(0, self._state(context)[_MAX_LPF])

    def _calc_tau(self, context, output: BasicVector):
        output.SetFromVector(self._state(context)[self._tau:])

    def _calc_tau_ratio(self, context, output: BasicVector):
        output.SetAtIndex(0, self._state(context)[_TAU_RATIO])

    def _update(self, context, discrete_state):
        # discrete_state starts as a copy of the current state: update it in place.
        x = discrete_state.get_mutable_vector(self._state_index).get_mutable_value()
        hit, force = self._evaluate(context)
        if self._alpha.size:
            u = ([force] if self._lp_force else []) + (
                [] if self._tau_thr is None else list(self._tau_port.Eval(context)))
            y = x[_FILTERS:]
            y += self._alpha * (np.asarray(u) - y)
            if self._lp_force and y[0] > x[_MAX_LPF]:
                x[_MAX_LPF] = y[0]
            if self._tau_thr is not None:
                ratio = float(np.max(np.abs(x[self._tau:]) / self._tau_thr))
                if ratio > x[_TAU_RATIO]:
                    x[_TAU_RATIO] = ratio
            hit = hit or self._filtered_over(x)
        if not self._lp_force:
            hit = hit or force > self._threshold
        if hit:
            x[_LATCHED] = 1.0
            if x[_PREV] == 0.0:
                x[_COUNT] += 1.0
        x[_PREV] = 1.0 if hit else 0.0
        if force > x[_MAXF]:
            x[_MAXF] = force
