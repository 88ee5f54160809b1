"""``kgrl record-demos``: demonstrate a task by hand in the browser and save the demonstrations.

    kgrl record-demos --task bnc --out FILE [--port P] [--samples 400] [--keep-unlocked]
                      [--driver {arm,gantry}]

Opens the BNC world in meshcat (the URL is printed) with six sliders for the plug's desired
pose in the target frame and three buttons: **record** starts a demonstration, **stop**
ends it (kept if the connector locked, or always with ``--keep-unlocked``), **finish**
writes the kept demonstrations to ``FILE`` (``.npz`` or ``.csv``), each resampled to
``--samples`` points, and exits.
"""
from __future__ import annotations

from kgrl_drake.commands.args import path_arg
from kgrl_drake.commands.paths import writable_file

TASKS = ("bnc",)


def add_arguments(parser) -> None:
    parser.add_argument("--task", choices=TASKS, required=True)
    parser.add_argument("--out", type=path_arg, required=True, help="output file (.npz or .csv)")
    parser.add_argument("--port", type=int, default=None,
                        help="meshcat's port (default: the first free one from 7000)")
    parser.add_argument("--samples", type=int, default=400, help="samples per demonstration")
    parser.add_argument("--keep-unlocked", action="store_true",
                        help="keep demonstrations that did not lock the connector")
    parser.add_argument("--driver", choices=("arm", "gantry"),
                        help="override the scenario's driver (default: the scenario's)")


def main(args) -> int:
    out = writable_file(args.out, "--out", (".npz", ".csv"))
    if args.samples < 2:
        raise ValueError(f"--samples: must be >= 2, got {args.samples}")
    if args.port is not None and not 1 <= args.port <= 65535:
        raise ValueError(f"--port: must be in 1..65535, got {args.port}")
    from kgrl_drake.tasks.bnc import load_scenario
    from kgrl_drake.tasks.bnc.recorder import record_interactively

    scenario = load_scenario(overrides={"driver": args.driver} if args.driver else None)
    try:
        record_interactively(out, scenario=scenario, port=args.port, n_samples=args.samples,
                             keep_unlocked=args.keep_unlocked)
    except ValueError as err:
        if str(err).startswith("port:"):
            raise ValueError(f"--{err}") from None
        raise
    return 0
