"""One BNC episode: draw the uncertainty, build the world, run a policy, report.

``run_episode`` is what ``kgrl sim``, the benchmark, the demonstrator and ``kgrl run`` call.
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

POLICIES = ("scripted", "replay", "hold")


def make_policy(name: str, X_TnomT, *, seed: int = 0, demos=None, duration: float = 7.0):
    """The open-loop policies of ``kgrl sim``, as a ``PoseTrajectorySource`` in T_nom.

    scripted: the demonstrator's nominal script (no human variation), planned in the TRUE
        target frame (it knows the geometry) and re-expressed in T_nom.
    replay: the sample-wise mean of ``demos`` played in T_nom, unaware of the error
        (the paper's "LfD alone").
    hold: stays at the start pose.
    """
    from kgrl_drake.tasks.bnc.demonstrator import scripted_waypoints
    from kgrl_drake.tasks.bnc.policies import PoseTrajectorySource, change_frame, hold_policy

    if name == "scripted":
        times, poses = scripted_waypoints(seed, variation=False)
        return PoseTrajectorySource(times, change_frame(poses, X_TnomT))
    if name == "replay":
        if demos is None:
            raise ValueError("demos: the replay policy needs demonstrations")
        s, eta = demos.mean()
        return PoseTrajectorySource(s, eta)
    if name == "hold":
        times, poses = scripted_waypoints(seed, variation=False)
        return hold_policy(poses[0], duration)
    raise ValueError(f"policy: expected one of {list(POLICIES)}, got {name!r}")


def run_episode(scenario=None, *, policy="scripted", seed: int = 0,
                nominal: bool = False, jack_error=None, demos=None, duration: float | None = None,
                start_pose=None, record_html: str | Path | None = None, meshcat=None,
                log_period: float | None = None, chunk: float = 0.05, camera: str = "arm",
                progress=None) -> dict:
    """Simulate one episode and return its summary.

    policy: "scripted", "replay", "hold", a system with outputs ``desired_pose`` and
        ``desired_pose_rate`` (in T_nom), or a callable ``f(bnc: BncDiagram, jack_error)
        -> system`` (e.g. to plan in the true target frame via ``bnc.X_TnomT(jack_error)``).
    seed: draws the jack pose error and friction (unless ``nominal`` or ``jack_error``).
    record_html: write a self-contained meshcat HTML of the episode there.
    log_period: also return the plug's pose in T_nom sampled at this period
        (``log_times``, ``log_poses``).
    camera: the recording's initial view, ``"arm"`` (the whole arm) or ``"close"`` (the jack).
    progress: called with the simulated time after every chunk (e.g. a progress bar).

    Keys: success, locked, lock_time, max_force (N, net contact force on the plug,
    unfiltered), max_penetration (m), collision (the scenario's criterion, see
    ``CollisionMonitor``), max_filtered_force (N, the F/T sensor's), max_low_pass_force (N,
    the F/T force after the monitor's ``force_cutoff_hz`` low-pass, what its threshold
    judges; None without one), max_joint_torque_ratio (arm: the largest filtered external
    joint torque over its threshold), sim_time, wall_time, real_time_factor,
    contact_real_time_factor (over the chunks with plug contact), cpu_time,
    contact_cpu_real_time_factor (simulated time per CPU second in contact: independent of
    the machine's load), jack_error, final_pose, final_lock_status.
    """
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import VectorLogSink

    from kgrl_drake.tasks.bnc.builder import build_bnc_diagram
    from kgrl_drake.tasks.bnc.contact_stats import STATS_NAMES
    from kgrl_drake.tasks.bnc.scenario import load_scenario
    from kgrl_drake.tasks.bnc.uncertainty import NOMINAL, draw_jack_error

    scenario = load_scenario() if scenario is None else scenario
    if jack_error is None:
        jack_error = NOMINAL if nominal else draw_jack_error(scenario, seed)
    duration = float(scenario.episode.duration if duration is None else duration)
    if not duration > 0:
        raise ValueError(f"duration: must be > 0, got {duration!r}")
    if record_html is not None and meshcat is None:
        from pydrake.geometry import Meshcat, MeshcatParams

        meshcat = Meshcat(MeshcatParams(host="localhost"))

    bnc = build_bnc_diagram(scenario, meshcat=meshcat, start_pose=start_pose)
    if isinstance(policy, str):
        policy_system = make_policy(policy, bnc.X_TnomT(jack_error), seed=seed, demos=demos,
                                    duration=duration)
    elif callable(policy) and not hasattr(policy, "GetOutputPort"):
        policy_system = policy(bnc, jack_error)
    else:
        policy_system = policy
    if start_pose is None:
        start_pose = policy_system.poses[0] if hasattr(policy_system, "poses") else bnc.start_pose()

    builder = DiagramBuilder()
    world = builder.AddNamedSystem("bnc_world", bnc.diagram)
    pol = builder.AddNamedSystem("policy", policy_system)
    builder.Connect(pol.GetOutputPort("desired_pose"), world.GetInputPort("desired_pose"))
    builder.Connect(pol.GetOutputPort("desired_pose_rate"), world.GetInputPort("desired_pose_rate"))
    logger = None
    if log_period is not None:
        logger = builder.AddNamedSystem("pose_log", VectorLogSink(6, log_period))
        builder.Connect(world.GetOutputPort("plug_pose"), logger.get_input_port())
    diagram = builder.Build()

    simulator = Simulator(diagram)
    root = simulator.get_mutable_context()
    bnc.apply_jack_error(root, jack_error)
    bnc.set_initial_pose(root, start_pose)
    simulator.Initialize()
    world_ctx = world.GetMyContextFromRoot(root)
    stats_port = world.GetOutputPort("contact_stats")
    if bnc.visualizer is not None and record_html is not None:
        from kgrl_drake.tasks.bnc.render import camera_view, set_meshcat_camera

        set_meshcat_camera(meshcat, *camera_view(bnc, root, camera))
        bnc.visualizer.StartRecording(set_transforms_while_recording=False)

    wall_total = contact_wall = contact_sim = cpu_total = contact_cpu = 0.0
    t = 0.0
    while t < duration - 1e-9:
        t_next = min(duration, t + chunk)
        steps_before = stats_port.Eval(world_ctx)[STATS_NAMES.index("contact_steps")]
        w0, c0 = time.perf_counter(), time.process_time()
        simulator.AdvanceTo(t_next)
        if progress is not None:
            progress(t_next)
        dw, dc = time.perf_counter() - w0, time.process_time() - c0
        wall_total += dw
        cpu_total += dc
        if stats_port.Eval(world_ctx)[STATS_NAMES.index("contact_steps")] > steps_before:
            contact_wall += dw
            contact_cpu += dc
            contact_sim += t_next - t
        t = t_next

    stats = dict(zip(STATS_NAMES, stats_port.Eval(world_ctx)))
    locked = bool(world.GetOutputPort("locked").Eval(world_ctx)[0] > 0.5)
    collision = bool(world.GetOutputPort("collision").Eval(world_ctx)[0] > 0.5)
    lock_time = float(bnc.lock_monitor.GetOutputPort("lock_time").Eval(
        bnc.lock_monitor.GetMyContextFromRoot(root))[0])
    result = {
        "success": locked and not collision,
        "locked": locked,
        "lock_time": None if math.isnan(lock_time) else lock_time,
        "max_force": float(stats["max_force"]),
        "max_penetration": float(stats["max_penetration"]),
        "collision": collision,
        "max_filtered_force": float(bnc.collision_monitor.GetOutputPort("max_force").Eval(
            bnc.collision_monitor.GetMyContextFromRoot(root))[0]),
        "max_low_pass_force": (float(bnc.collision_monitor.GetOutputPort(
            "max_low_pass_force").Eval(bnc.collision_monitor.GetMyContextFromRoot(root))[0])
            if bnc.collision_monitor.HasOutputPort("max_low_pass_force") else None),
        "max_joint_torque_ratio": (float(bnc.collision_monitor.GetOutputPort(
            "max_joint_torque_ratio").Eval(bnc.collision_monitor.GetMyContextFromRoot(root))[0])
            if bnc.collision_monitor.HasOutputPort("max_joint_torque_ratio") else None),
        "sim_time": float(duration),
        "wall_time": float(wall_total),
        "real_time_factor": float(duration / wall_total) if wall_total > 0 else math.inf,
        "contact_real_time_factor": (float(contact_sim / contact_wall) if contact_wall > 0
                                     else None),
        # Simulated time per CPU second of this process: the real-time factor the same
        # code would reach on an otherwise idle core (the wall-clock one depends on load).
        "cpu_time": float(cpu_total),
        "contact_cpu_real_time_factor": (float(contact_sim / contact_cpu) if contact_cpu > 0
                                         else None),
        "driver": bnc.driver,
        "policy": policy if isinstance(policy, str) else type(policy_system).__name__,
        "seed": int(seed),
        "jack_error": jack_error.as_dict(),
        "final_pose": [float(v) for v in world.GetOutputPort("plug_pose").Eval(world_ctx)],
        "final_lock_status": [float(v) for v in world.GetOutputPort("lock_status").Eval(world_ctx)],
    }
    if bnc.visualizer is not None and record_html is not None:
        bnc.visualizer.StopRecording()
        bnc.visualizer.PublishRecording()
        path = Path(record_html)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(meshcat.StaticHtml())
        result["record_html"] = str(path)
    if logger is not None:
        log = logger.FindLog(root)
        result["log_times"] = np.asarray(log.sample_times())
        result["log_poses"] = np.asarray(log.data()).T
    return result
