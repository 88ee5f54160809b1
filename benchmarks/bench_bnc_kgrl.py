"""``kgrl bench bnc-kgrl``: KGRL (TQC) learning the BNC insertion vs the KMP mean alone.

    kgrl bench bnc-kgrl [--episodes 45] [--seed 0] [--out out/bench/bnc_kgrl] [--skip-peer]
                        [--skip-train] [--peer-episodes N] [--fixed-error-seed K]
                        [--set key=value ...]

Paper §IV-B / Fig. 7: "LfD alone fails, KGRL succeeds (in 45 episodes on average) while
reducing the interaction force". Both arms of the comparison use the same env
(``kgrl_drake.envs.bnc.BncKgrlEnv``: same demonstrations, same seed, hence the same
sequence of per-episode jack pose errors and friction factors):

* peer, "LfD alone": the KGRL mean, a = 0 (ξ_n = μ_n: the LC-KMP command of the
  demonstrations' GMR), replayed for ``--episodes`` episodes; no learning. Its wall time
  per episode is the env's cost without learning.
* KGRL: TQC with ``hyperparams/bnc.yml`` (the paper's settings) through
  ``kgrl_drake.rl.train.train`` for ``--episodes`` episodes.

With ``--fixed-error-seed K`` every episode of both arms has the same jack error,
``draw_jack_error(scenario, K)``: the paper's setting, a systematic error of the real setup
that the demonstrations did not see, instead of a fresh draw per episode.

Reports per arm: success per episode, success rate, episodes to the first success and to
5 successes in a row, mean |f| and peak |f| per episode (the plug's tared wrench, N),
return, length, collisions, constraint violations (must be 0), wall time. The jack errors
of both arms are recorded so that the pairing can be checked. Results:
``<out>/seed_<S>[_fixed_<K>]/{peer.jsonl, train/, train_forces.jsonl, summary.json}``.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

TASK_NAME = "bnc-kgrl-bench"


class _EpisodeLog:
    """Per-episode force/jack-error rows, appended to a JSON-lines file."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)

    def append(self, row: dict) -> None:
        with open(self.path, "a") as f:
            f.write(json.dumps(row) + "\n")


def _recording_factory(log: _EpisodeLog, fixed_error=None):
    import gymnasium as gym

    from kgrl_drake.envs.bnc import make_bnc_env

    class ForceRecorder(gym.Wrapper):
        def reset(self, **kw):
            obs, info = self.env.reset(**kw)
            self._forces, self._err = [], info.get("jack_error")
            self._t0 = time.perf_counter()
            return obs, info

        def step(self, action):
            obs, r, term, trunc, info = self.env.step(action)
            self._forces.append(info["force"])
            if term or trunc:
                log.append(_row(self._forces, info, term, trunc, self._err,
                                time.perf_counter() - self._t0))
            return obs, r, term, trunc, info

    def factory(method, *, seed=None, **kw):
        return ForceRecorder(make_bnc_env(method, seed=seed, jack_error=fixed_error, **kw))

    return factory


def _row(forces, info, term, trunc, err, wall):
    return {"success": int(bool(info["is_success"])), "collision": int(info["collisions"]),
            "constraint_violations": int(info["constraint_violations"]),
            "qp_failures": int(info["qp_failures"]), "length": len(forces),
            "mean_force": sum(forces) / max(len(forces), 1), "peak_force": max(forces, default=0.0),
            "max_xy_excursion_mm": info["max_xy_excursion_mm"],
            "terminated": bool(term), "truncated": bool(trunc), "jack_error": err,
            "wall_time_s": wall}


def run_peer(seed: int, episodes: int, path: Path, env_kwargs: dict) -> list[dict]:
    """The KMP mean alone (a = 0) for ``episodes`` episodes of the seeded env."""
    import numpy as np

    from kgrl_drake.envs.bnc import make_bnc_env

    from kgrl_drake.rl.envs import ResumableResets

    # The same per-episode reset seeds as kgrl train (ResumableResets draws them from the
    # run's seed), hence the same jack errors episode by episode.
    env = ResumableResets(make_bnc_env("kgrl", seed=seed, **env_kwargs))
    log = _EpisodeLog(path)
    rows = []
    zero = np.zeros(6, dtype=np.float32)
    for ep in range(episodes):
        t0 = time.perf_counter()
        _, info0 = env.reset(seed=seed if ep == 0 else None)
        forces, ret = [], 0.0
        while True:
            _, r, term, trunc, info = env.step(zero)
            forces.append(info["force"])
            ret += r
            if term or trunc:
                break
        row = _row(forces, info, term, trunc, info0["jack_error"], time.perf_counter() - t0)
        row.update(episode=ep, ret=ret)
        log.append(row)
        rows.append(row)
        print(f"peer  ep {ep:3d} success={row['success']} len={row['length']:3d} "
              f"mean|f|={row['mean_force']:.2f} N peak={row['peak_force']:.1f} N "
              f"wall={row['wall_time_s']:.1f} s err={_err_str(row['jack_error'])}", flush=True)
    return rows


def _err_str(err):
    if not err:
        return "-"
    return f"({1e3 * err['dx']:+.2f}, {1e3 * err['dy']:+.2f}) mm {err['dyaw_deg']:+.2f} deg"


def _first_success(successes):
    return next((i + 1 for i, s in enumerate(successes) if s), None)


def _first_streak(successes, n=5):
    run = 0
    for i, s in enumerate(successes):
        run = run + 1 if s else 0
        if run >= n:
            return i + 1
    return None


def summarize(rows: list[dict], wall_key="wall_time_s") -> dict:
    succ = [int(r["success"]) for r in rows]
    n = len(rows)
    return {
        "episodes": n, "successes": sum(succ), "success_rate": sum(succ) / n if n else math.nan,
        "success_per_episode": "".join(str(s) for s in succ),
        "episodes_to_first_success": _first_success(succ),
        "episodes_to_5_in_a_row": _first_streak(succ, 5),
        "success_rate_last_10": sum(succ[-10:]) / min(10, n) if n else math.nan,
        "collisions": sum(int(r["collision"]) for r in rows),
        "constraint_violations": sum(int(r["constraint_violations"]) for r in rows),
        "qp_failures": sum(int(r.get("qp_failures", 0)) for r in rows),
        "mean_force_N": sum(r["mean_force"] for r in rows) / n if n else math.nan,
        "mean_force_last_10_N": (sum(r["mean_force"] for r in rows[-10:]) / min(10, n)
                                 if n else math.nan),
        "peak_force_max_N": max((r["peak_force"] for r in rows), default=math.nan),
        "mean_length": sum(r["length"] for r in rows) / n if n else math.nan,
        "wall_time_per_episode_s": sum(r[wall_key] for r in rows) / n if n else math.nan,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="kgrl bench bnc-kgrl", description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=45)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="out/bench/bnc_kgrl")
    parser.add_argument("--skip-peer", action="store_true",
                        help="only train (an existing <out>/peer.jsonl is summarised; it must "
                             "come from the same world: compare world_fingerprint)")
    parser.add_argument("--skip-train", action="store_true", help="only replay the KMP mean")
    parser.add_argument("--peer-episodes", type=int, help="default: --episodes")
    parser.add_argument("--fixed-error-seed", type=int, metavar="K",
                        help="the same jack error, draw_jack_error(scenario, K), every episode")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="TQC hyperparameter override (as kgrl train --set)")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes: must be >= 1, got {args.episodes}")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    fixed = None
    suffix = ""
    if args.fixed_error_seed is not None:
        from kgrl_drake.tasks.bnc import draw_jack_error, load_scenario

        fixed = draw_jack_error(load_scenario(), args.fixed_error_seed)
        suffix = f"_fixed_{args.fixed_error_seed}"
    out = Path(args.out) / f"seed_{args.seed}{suffix}"
    out.mkdir(parents=True, exist_ok=True)
    print(f"kgrl bench bnc-kgrl: episodes={args.episodes} seed={args.seed} out={out} "
          f"host={platform.node()} cpus={os.cpu_count()} load={os.getloadavg()[0]:.1f}", flush=True)
    summary: dict = {"episodes": args.episodes, "seed": args.seed,
                     "fixed_jack_error": None if fixed is None else fixed.as_dict(),
                     "load_average_start": os.getloadavg()[0]}

    from kgrl_drake.tasks.bnc.demonstrations import world_fingerprint

    summary["git_commit"] = _git_commit()
    summary["world_fingerprint"] = world_fingerprint()
    if not args.skip_peer:
        (out / "peer.jsonl").unlink(missing_ok=True)
        t0 = time.perf_counter()
        peer = run_peer(args.seed, args.peer_episodes or args.episodes, out / "peer.jsonl",
                        {"jack_error": fixed})
        summary["peer_kmp_mean"] = summarize(peer)
        summary["peer_kmp_mean"]["total_wall_time_s"] = time.perf_counter() - t0
        _write(out / "summary.json", summary)
    elif (out / "peer.jsonl").is_file():  # reuse an earlier peer run of the same seed
        peer = [json.loads(line) for line in (out / "peer.jsonl").read_text().splitlines()]
        peer = peer[:args.peer_episodes or args.episodes]
        summary["peer_kmp_mean"] = summarize(peer)
        summary["peer_kmp_mean"]["reused_from_peer_jsonl"] = True

    if not args.skip_train:
        from kgrl_drake.rl.envs import register_task
        from kgrl_drake.rl.train import train

        hp = Path(__file__).resolve().parents[1] / "hyperparams" / "bnc.yml"
        log = _EpisodeLog(out / "train_forces.jsonl")
        if not (out / "train" / "checkpoints").exists():
            (out / "train_forces.jsonl").unlink(missing_ok=True)
        register_task(TASK_NAME, _recording_factory(log, fixed))
        t0 = time.perf_counter()
        train(TASK_NAME, "kgrl", args.episodes, args.seed, out / "train", hyperparams=hp,
              overrides=args.set, progress=False, checkpoint_every=5)
        wall = time.perf_counter() - t0
        rows = [json.loads(line) for line in (out / "train_forces.jsonl").read_text().splitlines()]
        rows = rows[-args.episodes:]
        kgrl = summarize(rows)
        kgrl["total_wall_time_s"] = wall  # this invocation (a resumed run adds to the earlier one)
        from kgrl_drake.rl.episodes import read_episodes

        eps = read_episodes(out / "train" / "episodes.csv")
        kgrl["mean_return"] = sum(float(r["return"]) for r in eps) / len(eps)
        kgrl["force_cost_sum_mean"] = sum(float(r["obstacle_cost"]) for r in eps) / len(eps)
        summary["kgrl_tqc"] = kgrl
        # Files edited on disk during the run. This process imported its Python modules
        # once at the start, so only the SDF models (re-read per env build) could differ
        # between the arms; a reused peer.jsonl must match world_fingerprint.
        summary["world_fingerprint_after"] = world_fingerprint()
        summary["files_unchanged_during_run"] = (summary["world_fingerprint_after"]
                                                 == summary["world_fingerprint"])
        if "peer_kmp_mean" in summary:
            peer_errs = [json.loads(line)["jack_error"] for line in
                         (out / "peer.jsonl").read_text().splitlines()]
            summary["same_jack_errors"] = peer_errs == [r["jack_error"] for r in rows][:len(peer_errs)]
        _write(out / "summary.json", summary)

    print(json.dumps(summary, indent=1))
    return 0


def _git_commit() -> str | None:
    import subprocess

    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                              cwd=Path(__file__).resolve().parents[1], check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


def _write(path: Path, data: dict) -> None:
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(data, indent=1))
    tmp.replace(path)


if __name__ == "__main__":
    sys.exit(main())
