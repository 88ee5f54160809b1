"""``build_kgrl_diagram``: the BNC world driven by receding-horizon LC-NS-KMP (Algorithm 1).

Diagram (``command_source="lc-ns-kmp"``, KGRL)::

    actions ─► action_to_xi (Gain) ─► lcns_kmp (LcNsKmpSystem, xi_offset = μ_n)
        ─► to_output_units (Gain) ─► command ─► command_interpolator ─► bnc_world
    bnc_world.{plug_pose, wrench, locked, lock_status, collision}, command, kmp status
        ─► bnc_kgrl_monitor ─► observations, reward, info

``command_source="vanilla-kmp"`` replaces the KMP branch by the vanilla KMP's trajectory
(a zero-order-hold ``TrajectorySource`` on the policy grid): the paper's "LfD alone"
baseline in the same world, with the same monitor. The robot acts in the nominal target
frame; the jack error of an episode is applied in the Context (``apply_jack_error``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, Gain, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from kgrl_drake.systems.lcnskmp_system import LcNsKmpSystem
from kgrl_drake.tasks.bnc.builder import BncDiagram, build_bnc_diagram
from kgrl_drake.tasks.bnc.kgrl import BncKgrlModels
from kgrl_drake.tasks.bnc.kgrl_systems import BncKgrlMonitor, CommandInterpolator

COMMAND_SOURCES = ("lc-ns-kmp", "vanilla-kmp")


@dataclass
class BncKgrlDiagram:
    """The built KGRL diagram and its handles."""

    diagram: Diagram
    world: BncDiagram
    models: BncKgrlModels
    command_source: str
    horizon_time: float       # the episode's time limit (s)
    start_pose: np.ndarray    # the plug's initial pose in T_nom

    @property
    def max_episode_steps(self) -> int:
        return int(round(self.horizon_time / self.models.period))


def build_kgrl_diagram(scenario, models: BncKgrlModels, *,
                       command_source: str = "lc-ns-kmp") -> BncKgrlDiagram:
    """Build the env's diagram (ports ``actions`` in; ``observations``, ``reward``,
    ``info``, ``command``, ``plug_pose`` out) over ``build_bnc_diagram(scenario)``."""
    if command_source not in COMMAND_SOURCES:
        raise ValueError(f"command_source: expected one of {list(COMMAND_SOURCES)}, "
                         f"got {command_source!r}")
    st = models.settings
    period = models.period
    reference_command = models.mean_command if command_source == "lc-ns-kmp" else models.kmp_mean
    start = np.asarray(reference_command[0], dtype=float)
    horizon_time = models.n_steps * period + float(st.settle_time)
    world = build_bnc_diagram(scenario, start_pose=start)

    builder = DiagramBuilder()
    bnc = builder.AddNamedSystem("bnc_world", world.diagram)
    interp = builder.AddNamedSystem("command_interpolator", CommandInterpolator(
        start, period, offset=scenario.plant_config.time_step, max_speed=st.max_speed))
    monitor = builder.AddNamedSystem("bnc_kgrl_monitor", BncKgrlMonitor(
        period, horizon_time, st.xy_limit, st.tracking_tolerance, st.action_cost, st.force_cost,
        st.pose_scale, st.wrench_scale))
    if command_source == "lc-ns-kmp":
        to_xi = builder.AddNamedSystem("action_to_xi", Gain(models.xi_scale / models.unit))
        kmp = builder.AddNamedSystem("lcns_kmp", LcNsKmpSystem(
            models.stepper, period, xi_offset=models.reference.mu))
        to_units = builder.AddNamedSystem("to_output_units", Gain(models.unit))
        builder.Connect(to_xi.get_output_port(), kmp.get_xi_input_port())
        builder.Connect(kmp.get_command_output_port(), to_units.get_input_port())
        actions_in = [to_xi.get_input_port()]
        command, status = to_units.get_output_port(), kmp.get_status_output_port()
    else:
        s = models.reference.s
        held = np.vstack([reference_command, reference_command[-1]])
        times = np.append(s, s[-1] + 1e6)  # held after the end
        source = builder.AddNamedSystem("vanilla_kmp", TrajectorySource(
            PiecewisePolynomial.ZeroOrderHold(times, held.T)))
        status_source = builder.AddNamedSystem("vanilla_kmp_status",
                                               ConstantVectorSource([1.0, 0.0, 0.0]))
        actions_in = []
        command, status = source.get_output_port(), status_source.get_output_port()
    builder.Connect(command, interp.GetInputPort("command"))
    builder.Connect(interp.GetOutputPort("desired_pose"), bnc.GetInputPort("desired_pose"))
    builder.Connect(interp.GetOutputPort("desired_pose_rate"), bnc.GetInputPort("desired_pose_rate"))
    builder.Connect(command, monitor.GetInputPort("command"))
    builder.Connect(status, monitor.GetInputPort("kmp_status"))
    actions = builder.ExportInput(monitor.GetInputPort("actions"), "actions")
    for port in actions_in:
        builder.ConnectInput(actions, port)
    for name in ("plug_pose", "wrench", "locked", "lock_status", "collision"):
        builder.Connect(bnc.GetOutputPort(name), monitor.GetInputPort(name))
    for name in ("observations", "reward", "info"):
        builder.ExportOutput(monitor.GetOutputPort(name), name)
    builder.ExportOutput(command, "command")
    builder.ExportOutput(bnc.GetOutputPort("plug_pose"), "plug_pose")
    diagram = builder.Build()
    diagram.set_name("bnc_kgrl")
    return BncKgrlDiagram(diagram, world, models, command_source, horizon_time, start)
