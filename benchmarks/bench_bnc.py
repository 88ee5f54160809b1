"""``kgrl bench bnc``: the BNC world's figures against their targets, peers in the same run.

    kgrl bench bnc [--seeds 20] [--json out/bench/bnc.json] [--driver arm|gantry] [--demos FILE]

Measures, per seed s = 0..seeds-1 (each seed draws the jack pose error σ 0.7 mm / 1° and
the friction factor):

* scripted: the demonstrator with the TRUE jack pose (it knows the geometry), with its
  seeded human-like variation → lock rate (target ≥ 19/20), peak force, interpenetration;
* replay (the peer, "LfD alone"): the mean of 5 demonstrations played in the NOMINAL
  frame under the same errors → lock rate (target < 1/2);
* replay with the nominal pose (no error), once: shows the replay itself is sound;
* the real-time factor over the contact phase (target ≥ 2) and overall.
"""
from __future__ import annotations

import json
import platform
import statistics
import sys
import time
from pathlib import Path

from kgrl_drake.commands.args import ArgumentParser, path_arg
from kgrl_drake.commands.paths import load_demonstrations, writable_file
from kgrl_drake.fileio import atomic_write_text


def _scripted_true_pose(seed):
    from kgrl_drake.tasks.bnc.demonstrator import scripted_waypoints
    from kgrl_drake.tasks.bnc.policies import PoseTrajectorySource, change_frame

    def make(bnc, jack_error):
        times, poses = scripted_waypoints(1000 + seed)
        return PoseTrajectorySource(times, change_frame(poses, bnc.X_TnomT(jack_error)))

    return make


def _summary(rows):
    forces = [r["max_force"] for r in rows]
    pens = [r["max_penetration"] for r in rows]
    crtf = [r["contact_real_time_factor"] for r in rows if r["contact_real_time_factor"]]
    cpu = [r["contact_cpu_real_time_factor"] for r in rows if r["contact_cpu_real_time_factor"]]
    return {
        "episodes": len(rows),
        "locked": sum(r["locked"] for r in rows),
        "success": sum(r["success"] for r in rows),
        "collision": sum(r["collision"] for r in rows),
        "peak_force_max": max(forces), "peak_force_median": statistics.median(forces),
        "max_penetration": max(pens),
        "rtf_overall_median": statistics.median(r["real_time_factor"] for r in rows),
        "rtf_contact_median": statistics.median(crtf) if crtf else None,
        "rtf_contact_min": min(crtf) if crtf else None,
        "cpu_rtf_contact_median": statistics.median(cpu) if cpu else None,
    }


def main(argv=None) -> int:
    parser = ArgumentParser(prog="kgrl bench bnc", description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20, help="seeds 0..N-1 (default 20)")
    parser.add_argument("--json", type=path_arg, default="out/bench/bnc.json")
    parser.add_argument("--driver", choices=("arm", "gantry"))
    parser.add_argument("--demos", type=path_arg, help="demonstrations file (default: generate 5, seed 0)")
    args = parser.parse_args(argv)
    if args.seeds < 1:
        parser.error(f"--seeds must be >= 1, got {args.seeds}")
    # Checked before the minutes of simulation, not after them.
    if args.json:
        args.json = writable_file(args.json, "--json", (".json",))

    from kgrl_drake.tasks.bnc import POSE_NAMES, generate_demonstrations, load_scenario, run_episode

    scenario = load_scenario(overrides={"driver": args.driver} if args.driver else None)
    t0 = time.perf_counter()
    demos = (load_demonstrations(args.demos, "--demos", POSE_NAMES) if args.demos
             else generate_demonstrations(n=5, seed=0, scenario=scenario))
    demo_wall = time.perf_counter() - t0
    if args.json and not args.demos:
        demos.save(Path(args.json).with_name(Path(args.json).stem + "_demos.npz"))
    scripted, replay = [], []
    for seed in range(args.seeds):
        r = run_episode(scenario, policy=_scripted_true_pose(seed), seed=seed)
        scripted.append(r)
        q = run_episode(scenario, policy="replay", seed=seed, demos=demos)
        replay.append(q)
        print(f"seed {seed:2d}  err ({r['jack_error']['dx'] * 1e3:+.2f}, "
              f"{r['jack_error']['dy'] * 1e3:+.2f}) mm {r['jack_error']['dyaw_deg']:+.2f} deg | "
              f"scripted locked={r['locked']!s:5} F={r['max_force']:6.2f} N "
              f"pen={r['max_penetration'] * 1e3:.3f} mm rtf_c={r['contact_real_time_factor'] or 0:.2f}"
              f" | replay locked={q['locked']!s:5} F={q['max_force']:6.2f} N", flush=True)
    replay_nominal = run_episode(scenario, policy="replay", nominal=True, demos=demos)

    S, R = _summary(scripted), _summary(replay)
    n = args.seeds
    table = [
        ("scripted, true jack pose: locked", f"{S['locked']}/{n}", ">= 19/20"),
        ("replay of demo mean, pose error: locked", f"{R['locked']}/{n}", "< 1/2"),
        ("replay of demo mean, pose error: locked w/o collision", f"{R['success']}/{n}", ""),
        ("replay of demo mean, nominal pose: locked", str(replay_nominal["locked"]), "(sanity)"),
        ("real-time factor in contact (median, min)",
         f"{S['rtf_contact_median']:.2f}, {S['rtf_contact_min']:.2f}", ">= 2"),
        ("real-time factor overall (median)", f"{S['rtf_overall_median']:.2f}", ""),
        ("sim time per CPU second in contact (median)",
         f"{S['cpu_rtf_contact_median']:.2f}", "(load-independent)"),
        ("max interpenetration, scripted", f"{S['max_penetration'] * 1e3:.3f} mm", "<= 0.5 mm"),
        ("max interpenetration, replay", f"{R['max_penetration'] * 1e3:.3f} mm", ""),
        ("peak force, scripted (max, median)",
         f"{S['peak_force_max']:.2f} N, {S['peak_force_median']:.2f} N", "report"),
        ("peak force, replay (max, median)",
         f"{R['peak_force_max']:.2f} N, {R['peak_force_median']:.2f} N", ""),
    ]
    import os

    load = os.getloadavg()
    print(f"\nBNC benchmark, driver={scenario.driver}, {n} seeds, load average {load[0]:.1f}, "
          f"{platform.node()} ({demo_wall:.1f} s to record 5 demonstrations)")
    w = max(len(a) for a, _, _ in table)
    print(f"{'figure'.ljust(w)}  {'measured':>22}  target")
    for a, b, c in table:
        print(f"{a.ljust(w)}  {b:>22}  {c}")
    out = {"driver": scenario.driver, "seeds": n, "scripted": S, "replay": R,
           "replay_nominal": {k: replay_nominal[k] for k in ("locked", "success", "max_force",
                                                             "max_penetration")},
           "per_seed": {"scripted": [{k: v for k, v in r.items() if k != "final_pose"}
                                     for r in scripted],
                        "replay": [{k: v for k, v in r.items() if k != "final_pose"}
                                   for r in replay]},
           "demo_record_wall_s": demo_wall, "load_average_at_end": os.getloadavg()}
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(args.json, json.dumps(out, indent=1))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
