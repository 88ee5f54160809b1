"""``kgrl plot DIR... [--out FILE_OR_DIR]``: Fig. 5/6-style plots of training runs.

Runs are grouped by the method in each DIR's ``config.yaml``; each curve is the mean ±
std over the seeds (DIRs) of one method.
"""
from __future__ import annotations

import sys
from kgrl_drake.commands.args import path_arg


def add_arguments(parser) -> None:
    parser.add_argument("run_dirs", nargs="+", type=path_arg, metavar="DIR",
                        help="`kgrl train` run folders (one per method and seed)")
    parser.add_argument("--out", type=path_arg, default=None,
                        help="output folder, or a .png path used as a prefix "
                             "(default: the first DIR's parent / plots)")
    parser.add_argument("--smooth", type=int, default=1, metavar="W",
                        help="trailing mean over W episodes per seed before averaging (default 1)")


def main(args) -> int:
    from kgrl_drake.commands.paths import writable_dir, writable_file
    from kgrl_drake.rl.plot import plot_runs

    out = args.out if args.out is not None else args.run_dirs[0].parent / "plots"
    # Checked before the runs are read: a folder, or a .png prefix in a writable folder.
    if out.suffix.lower() == ".png":
        writable_file(out, "--out", (".png",))
    else:
        writable_dir(out, "--out")
    try:
        paths = plot_runs(args.run_dirs, out, smooth=args.smooth)
    except OSError as err:
        if isinstance(err, FileNotFoundError):
            raise
        print(f"kgrl plot: error: cannot write {err.filename or out}: {err.strerror or err}",
              file=sys.stderr)
        return 1
    for path in paths:
        print(f"wrote {path}")
    return 0
