"""``kgrl sim``: simulate a task's diagram with a policy, optionally recording meshcat HTML.

    kgrl sim --task bnc --policy {scripted,replay,hold} --seed S [--demos FILE] [--nominal]
             [--record FILE.html] [--camera {arm,close}] [--json] [--driver {arm,gantry}]
             [--duration T] [--quiet]

By default each seed draws the jack pose error and friction of the scenario's
``uncertainty``; ``--nominal`` uses the true pose. ``replay`` plays the mean of the
demonstrations in ``--demos FILE`` (default: generated with seed 0) in the nominal frame.

``--record`` is checked before simulating (a writable folder, a ``.html`` name, not a
folder) and written atomically: the HTML goes to a temporary file beside the target and
is renamed over it, so a failed write (disk full, size limit) leaves an existing
recording intact.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from kgrl_drake.commands.args import path_arg, positive_number, seed_arg
from kgrl_drake.commands.paths import load_demonstrations, readable_file, writable_file
from kgrl_drake.commands.progress import add_quiet_argument, progress_bar

TASKS = ("bnc",)
# max_low_pass_force, max_joint_torque_ratio: what the collision criterion's thresholds
# judge (the sustained F/T force, N; the filtered joint torques over their thresholds).
JSON_KEYS = ("success", "locked", "max_force", "collision", "max_low_pass_force",
             "max_joint_torque_ratio", "sim_time", "wall_time", "real_time_factor")


def add_arguments(parser) -> None:
    parser.add_argument("--task", choices=TASKS, default="bnc", help="the world (default: bnc)")
    parser.add_argument("--policy", choices=("scripted", "replay", "hold"), default="scripted")
    parser.add_argument("--seed", type=seed_arg, default=0, help="draws the jack pose error")
    parser.add_argument("--demos", type=path_arg, help="demonstrations file (.npz/.csv) for --policy replay")
    parser.add_argument("--nominal", action="store_true", help="no jack pose error")
    parser.add_argument("--record", type=path_arg, metavar="FILE.html", help="save a meshcat HTML recording")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.add_argument("--scenario", type=path_arg, help="scenario YAML (default diagrams/bnc_insertion.yaml)")
    parser.add_argument("--driver", choices=("arm", "gantry"),
                        help="override the scenario's driver (arm: iiwa14; gantry: 6-DoF)")
    parser.add_argument("--duration", type=positive_number, help="simulated seconds (default: scenario)")
    parser.add_argument("--camera", choices=("arm", "close"), default=None,
                        help="the recording's initial view: the whole arm (default), or close on "
                             "the jack")
    add_quiet_argument(parser)


def record_atomically(target: Path, write):
    """``write(tmp)`` to a temporary ``.html`` beside ``target``, renamed over it on success
    (``kgrl_drake.fileio.atomic_path``): a failed write leaves ``target`` as it was.
    Returns what ``write`` returns."""
    from kgrl_drake.fileio import atomic_path

    try:
        with atomic_path(target) as tmp:
            return write(tmp)
    except OSError as err:
        if err.filename is None:  # a failed write() names no file: name the target
            raise OSError(err.errno, f"{err.strerror}; {target} is unchanged", str(target)) from err
        raise


def main(args) -> int:
    from kgrl_drake.tasks.bnc import POSE_NAMES, generate_demonstrations, load_scenario, run_episode

    record = None
    if args.record is not None:
        record = writable_file(args.record, "--record", (".html",))
        record.parent.mkdir(parents=True, exist_ok=True)
    if args.demos is not None and args.policy != "replay":
        raise ValueError("--demos: only used with --policy replay")
    if args.camera is not None and args.record is None:
        raise ValueError("--camera: only used with --record")
    camera = args.camera or "arm"
    overrides = {"driver": args.driver} if args.driver else {}
    if args.scenario is not None:
        readable_file(args.scenario, "--scenario")
    scenario = load_scenario(args.scenario, overrides=overrides)
    demos = None
    if args.policy == "replay":
        if args.demos:
            demos = load_demonstrations(args.demos, "--demos", POSE_NAMES)
        else:
            print("kgrl sim: generating 5 demonstrations (seed 0) for replay ...", file=sys.stderr)
            demos = generate_demonstrations(n=5, seed=0, scenario=scenario)

    duration = float(scenario.episode.duration if args.duration is None else args.duration)

    def simulate(record_html=None):
        with progress_bar(duration, "simulating", quiet=args.quiet, unit="s") as bar:
            return run_episode(scenario, policy=args.policy, seed=args.seed, nominal=args.nominal,
                               demos=demos, duration=args.duration, record_html=record_html,
                               camera=camera, progress=lambda t: bar.update(t - bar.n))

    if record is None:
        result = simulate()
    else:
        result = {**record_atomically(record, simulate), "record_html": str(record)}
    if args.json:
        print(json.dumps({k: result[k] for k in JSON_KEYS}))
    else:
        err = result["jack_error"]
        print(f"bnc  policy={args.policy}  seed={args.seed}  driver={result['driver']}  "
              f"jack error dx={err['dx'] * 1e3:+.2f} mm dy={err['dy'] * 1e3:+.2f} mm "
              f"dyaw={err['dyaw_deg']:+.2f} deg friction x{err['friction_scale']:.2f}")
        print(f"  locked={result['locked']}  success={result['success']}  "
              f"collision={result['collision']}  max_force={result['max_force']:.2f} N  "
              f"max_penetration={result['max_penetration'] * 1e3:.3f} mm")
        print(f"  sim {result['sim_time']:.2f} s in {result['wall_time']:.2f} s wall "
              f"(real-time factor {result['real_time_factor']:.2f})")
        if record is not None:
            print(f"  recording: {record}")
    return 0
