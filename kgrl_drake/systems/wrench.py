"""A simulated 6-axis force/torque sensor at a weld: the wrench f_t at the compliance centre
(paper §IV-B: the RL state q_t = [t, p_t, f_t] uses "the 6D wrench measured at the center of
compliance").

Drake has no F/T sensor system. ``MultibodyPlant.get_reaction_forces_output_port()`` gives,
per joint, ``F_CJc_Jc``: the spatial force the joint applies on its child body C, at the
child frame Jc, expressed in Jc. For a tool welded to the flange (child = tool), the sensor
reading is its negative: the wrench the tool applies on the flange, which at quasi-static
equilibrium is the sum of all external wrenches on the tool (its weight and any contact),
shifted to the sensor frame S and expressed in S. At rest and out of contact it equals the
tool's weight; after taring (bias removal) it is the contact wrench alone.

Order of every 6-vector here: [torque (N·m); force (N)], Drake's SpatialForce order.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

__all__ = ["WrenchSensor"]

_F, _BIAS, _TARED, _SEEDED = slice(0, 6), slice(6, 12), 12, 13


class WrenchSensor(LeafSystem):
    """F/T sensor at a weld joint, first-order low-pass filtered, optional tare.

    Args:
        plant: the finalized (discrete) MultibodyPlant whose reaction forces are read.
        weld_joint: the joint to sense (typically the WeldJoint flange → tool, made by
            ``plant.WeldFrames(flange, tool_frame)``); its child body is the tool.
        sensor_frame: a frame fixed on the joint's child body, where the wrench is
            expressed and about whose origin torques are taken (default: the joint's
            child frame Jc, i.e. the weld = the compliance centre).
        period: update period of the filter [s] (default: the plant's time step).
        cutoff_hz: −3 dB frequency of the first-order filter; ``None`` disables filtering.
            Discretised exactly: y ← y + α (u − y), α = 1 − exp(−2π f_c period).
        tare_time: if given, the first update at or after this time (and after the plant's
            first step, before which the sampled reaction port reads zeros) stores the raw
            wrench as the bias, like zeroing a real sensor at rest.
        bias: a constant 6-vector subtracted from the reading (e.g. a known tool weight).
            Mutually exclusive with ``tare_time``.

    Ports:
        reaction_forces (input, abstract): connect ``plant.get_reaction_forces_output_port()``.
        wrench (output, 6): filtered reading minus bias, from the discrete state (no
            direct feedthrough, so it can be fed back to a controller or policy).
        wrench_raw (output, 6): the unfiltered, un-tared reading at this instant.
    """

    def __init__(self, plant, weld_joint, *, sensor_frame=None, period=None,
                 cutoff_hz: float | None = 30.0, tare_time: float | None = None, bias=None):
        super().__init__()
        if not plant.is_finalized():
            raise ValueError("plant must be finalized before building the WrenchSensor")
        if period is None:
            period = plant.time_step()
        if not (period > 0 and math.isfinite(period)):
            raise ValueError(f"period must be > 0 (a continuous plant needs an explicit period), got {period}")
        if cutoff_hz is not None and not (cutoff_hz > 0):
            raise ValueError(f"cutoff_hz must be > 0 or None, got {cutoff_hz}")
        if tare_time is not None and bias is not None:
            raise ValueError("give either tare_time or bias, not both")
        if tare_time is not None and not (tare_time >= 0):
            raise ValueError(f"tare_time must be >= 0, got {tare_time}")

        self._joint_index = int(weld_joint.index())
        child = weld_joint.child_body()
        Jc = weld_joint.frame_on_child()
        S = Jc if sensor_frame is None else sensor_frame
        if S.body().index() != child.index():
            raise ValueError(
                f"sensor_frame '{S.name()}' must be fixed on the weld's child body "
                f"'{child.name()}', not on '{S.body().name()}'")
        ctx = plant.CreateDefaultContext()
        X_SJc = S.CalcPose(ctx, Jc)  # both fixed on the child body, so constant
        R, p = X_SJc.rotation().matrix(), X_SJc.translation()
        p_skew = np.array([[0.0, -p[2], p[1]], [p[2], 0.0, -p[0]], [-p[1], p[0], 0.0]])
        # [τ_So; f]_S = A [τ_Jc; f]_Jc with τ_So = R τ_Jc + p_SoJc × (R f)  (shift + re-express).
        self._A = np.block([[R, p_skew @ R], [np.zeros((3, 3)), R]])
        self._period = float(period)
        self._alpha = 1.0 if cutoff_hz is None else 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * period)
        self._tare_time = tare_time

        b = np.zeros(6) if bias is None else np.asarray(bias, dtype=float).reshape(-1)
        if b.shape != (6,) or not np.all(np.isfinite(b)):
            raise ValueError(f"bias must be 6 finite numbers [torque; force], got {bias}")

        self._reaction_port = self.DeclareAbstractInputPort(
            "reaction_forces", plant.get_reaction_forces_output_port().Allocate())
        x0 = np.concatenate([np.zeros(6), b, [0.0, 0.0]])
        self._state_index = self.DeclareDiscreteState(x0)
        # The published reading (filtered − bias) is kept as its own state group, so the
        # ``wrench`` output is a state output port (no Python call per evaluation).
        self._wrench_index = self.DeclareDiscreteState(-b)
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._update)
        self.DeclareStateOutputPort("wrench", self._wrench_index)
        self.DeclareVectorOutputPort("wrench_raw", 6, self._calc_raw)

    def get_reaction_forces_input_port(self):
        return self._reaction_port

    def get_wrench_output_port(self):
        return self.GetOutputPort("wrench")

    def _raw(self, context) -> np.ndarray:
        """−F_CJc shifted to So and expressed in S: [τ; f]."""
        F = self._reaction_port.Eval(context)[self._joint_index]
        return self._A.dot(F.get_coeffs()) * -1.0

    def _calc_raw(self, context, output: BasicVector):
        output.SetFromVector(self._raw(context))

    def _update(self, context, discrete_state):
        # discrete_state starts as a copy of the current state: update it in place.
        x = discrete_state.get_mutable_vector(self._state_index).get_mutable_value()
        t = context.get_time()
        # The sampled reaction port reads zeros until the plant's first step.
        if t < self._period * (1.0 - 1e-9):
            return
        u = self._raw(context)
        if x[_SEEDED] == 0.0:
            x[_F] = u          # seed the filter with the first valid sample: no start-up ramp
            x[_SEEDED] = 1.0
        else:
            x[_F] += self._alpha * (u - x[_F])
        if self._tare_time is not None and x[_TARED] == 0.0 and t >= self._tare_time - 1e-12:
            x[_BIAS] = x[_F]
            x[_TARED] = 1.0
        discrete_state.get_mutable_vector(self._wrench_index).SetFromVector(x[_F] - x[_BIAS])
