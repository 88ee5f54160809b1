"""``kgrl bench bnc-kgrl``: KGRL (TQC) learning the BNC insertion vs the vanilla KMP alone.

    kgrl bench bnc-kgrl --runs 8 [--episodes 45] [--jobs 2] [--out out/bench/bnc_kgrl]
                        [--address auto | ray://host:10001] [--cpus-per-trial 1]
                        [--max-retries 3] [--vanilla-episodes 5] [--algo fast_tqc | tqc]
    kgrl bench bnc-kgrl --fixed-error-seed K --seed S [--episodes 45]     # one run
    kgrl bench bnc-kgrl --fresh-errors --runs 3 --episodes 100             # beyond the paper
    kgrl bench bnc-kgrl --report [--out DIR]                               # table of saved runs

Paper §IV-B / Fig. 7: "a vanilla KMP learned from the demonstrations fails; KGRL learns to
insert and lock within 45 episodes, reducing the interaction force and the episode length,
with no constraint violation". A **run** is one systematic jack pose error, drawn from the
scenario's distribution (``draw_jack_error(scenario, K)``, ``--fixed-error-seed K``), plus
one training seed ``S``; with ``--fresh-errors`` every episode draws a new error instead.
Both arms of a run see the same errors:

* ``lfd_vanilla_kmp``: the vanilla KMP (no constraints, no null space) learned from the
  same demonstrations, played in the same env (``command_source="vanilla-kmp"``); with a
  fixed error the world is deterministic and its episodes repeat, so it plays
  ``--vanilla-episodes`` of them; with fresh errors, one per training episode, the same draws;
* ``kgrl_tqc``: ``kgrl train --task bnc --method kgrl`` (the id ``kgrl/Bnc-KGRL-v0``) with
  ``hyperparams/bnc.yml`` (the paper's TQC settings), resumable; ``--algo`` (default
  ``fast_tqc``: the same update as stock TQC, faster; ``tqc`` for stock).

``--runs R`` picks R runs: training seeds ``--seed`` .. ``--seed + R - 1``; with fixed errors,
half of them with errors where the vanilla KMP fails and half where it succeeds, taken in
order from the error seeds ``--error-seed-base``, ``--error-seed-base + 1``, ... (each
candidate classified by one vanilla episode). Runs go to ``<out>/<run>/`` with
``summary.json`` (sections ``lfd_vanilla_kmp`` and ``kgrl_tqc``), ``lfd.jsonl`` and ``train/``.

The R runs go through the project's Ray sweep (:mod:`kgrl_drake.rl.sweep`), on a local Ray
with ``--jobs`` CPUs or on the cluster at ``--address``: each run's vanilla arm is a Ray
task, and its ``kgrl_tqc`` arm a sweep trial (one resumable ``kgrl train`` into
``<run>/train``; the sweep's summary is ``<out>/sweep.json``, its logs ``<out>/logs/``).
Rerunning the command resumes every run: the vanilla arm from the episodes in
``lfd.jsonl``, the training from its last checkpoint. One run's failure does not stop the
others; its ``summary.json`` names the failed arm under ``failed``. The table over runs is
checked against the targets, with the interquartile mean and its bootstrap interval over
runs (:mod:`kgrl_drake.rl.aggregate`) beside the mean ± std of the success rates.

A single run (``--fixed-error-seed K`` or ``--fresh-errors`` without ``--runs``) runs in
this process, without Ray.
"""
from __future__ import annotations

import json
import math
import os
import platform
import sys
import time
from pathlib import Path

from kgrl_drake.commands.args import (ArgumentParser, path_arg, positive_number, seed_arg,
                                     usage_error)
from kgrl_drake.commands.paths import PathError, writable_dir
from kgrl_drake.rl.algos import ALGOS

TASK, METHOD = "bnc", "kgrl"  # the gymnasium id kgrl/Bnc-KGRL-v0
#: Episodes between the training's checkpoints (what a resumed run can lose at most).
CHECKPOINT_EVERY = 5


def _fail(message: str) -> None:
    usage_error("kgrl bench bnc-kgrl", message)  # every use names an option


def _write_json(path: Path, data) -> None:
    from kgrl_drake.fileio import atomic_write_text

    atomic_write_text(path, json.dumps(data, indent=1) + "\n")


def _run_name(error_seed: int | None, seed: int) -> str:
    return f"fresh_seed{seed}" if error_seed is None else f"error{error_seed}_seed{seed}"


# ---- the vanilla KMP arm -----------------------------------------------------------------
def _vanilla_env(error_seed: int | None, seed: int):
    from kgrl_drake.envs.bnc import make_bnc_env
    from kgrl_drake.rl.envs import ResumableResets

    # kgrl train wraps its env in ResumableResets and seeds the first reset with the run's
    # seed: the same per-episode reset seeds, hence the same jack errors, episode by episode.
    return ResumableResets(make_bnc_env("kgrl", seed=seed, fixed_error_seed=error_seed,
                                        command_source="vanilla-kmp"))


def _play(env, seed: int, first: bool):
    import numpy as np

    _, info0 = env.reset(seed=seed if first else None)
    zero = np.zeros(6, dtype=np.float32)
    forces, steps = [], 0
    while True:
        _, _, term, trunc, info = env.step(zero)
        forces.append(float(info["force"]))
        steps += 1
        if term or trunc:
            return {"success": int(bool(info["is_success"])), "collision": int(info["collisions"]),
                    "constraint_violations": int(info["constraint_violations"]),
                    "max_xy_excursion_mm": float(info["max_xy_excursion_mm"]),
                    "length": steps, "mean_force": sum(forces) / steps,
                    "peak_force": max(forces), "jack_error": info0["jack_error"]}


def classify_error(env, error_seed: int) -> bool:
    """Does the vanilla KMP lock with this systematic error? (one episode: the world is
    deterministic for a fixed error). ``env``: a vanilla env, reused between candidates."""
    from kgrl_drake.tasks.bnc import draw_jack_error

    env.unwrapped.fixed_jack_error = draw_jack_error(env.unwrapped.scenario, error_seed)
    return bool(_play(env, 0, True)["success"])


def _read_lfd(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()] if path.is_file() else []


def vanilla_budget(error_seed: int | None, episodes: int, fixed_error_episodes: int) -> int:
    """Episodes of the vanilla arm: with one fixed error the world and the vanilla KMP are
    deterministic, so its episodes repeat (measured: 45 identical rows per error) and a few
    show the rate; with a fresh error every episode, one per training episode."""
    return episodes if error_seed is None else min(episodes, fixed_error_episodes)


def run_vanilla(error_seed: int | None, seed: int, episodes: int, path: Path) -> dict:
    """The vanilla KMP for ``episodes`` episodes into ``path`` (one JSON row per episode,
    the file rewritten atomically after each; a rerun resumes after the rows it finds).
    Returns ``{"rows", "wall_s"}`` (the wall time of this call)."""
    from kgrl_drake.fileio import atomic_write_text

    started = time.perf_counter()
    path.parent.mkdir(parents=True, exist_ok=True)
    rows = _read_lfd(path)[:episodes]
    if len(rows) < episodes:
        env = _vanilla_env(error_seed, seed)
        for ep in range(episodes):
            if ep < len(rows):  # replay the reset draws of the episodes already done
                env.reset(seed=seed if ep == 0 else None)
                continue
            row = _play(env, seed, ep == 0)
            row["episode"] = ep
            rows.append(row)
            atomic_write_text(path, "".join(json.dumps(r) + "\n" for r in rows))
        env.close()
    return {"rows": rows, "wall_s": time.perf_counter() - started}


# ---- one run -----------------------------------------------------------------------------
def _per_episode(rows, key):
    return [r[key] for r in rows]


def summarize_run(lfd: list[dict], train_dir: Path, error_seed, seed) -> dict:
    from kgrl_drake.rl.episodes import read_episodes

    eps = read_episodes(train_dir / "episodes.csv") if (train_dir / "episodes.csv").is_file() else []
    lfd_succ = _per_episode(lfd, "success")
    kgrl_succ = [int(r["success"]) for r in eps]
    out = {
        "run": _run_name(error_seed, seed), "fixed_error_seed": error_seed, "seed": seed,
        "jack_error": lfd[0]["jack_error"] if (lfd and error_seed is not None) else None,
        "lfd_vanilla_kmp": {
            "success_rate": sum(lfd_succ) / len(lfd_succ) if lfd_succ else math.nan,
            "success_per_episode": "".join(str(s) for s in lfd_succ),
            "collisions": sum(_per_episode(lfd, "collision")),
            "constraint_violations": sum(_per_episode(lfd, "constraint_violations")),
            "mean_force_per_episode": _per_episode(lfd, "mean_force"),
            "length_per_episode": _per_episode(lfd, "length"),
        },
        "kgrl_tqc": {
            "episodes": len(eps),
            "success_per_episode": "".join(str(s) for s in kgrl_succ),
            "success_rate": sum(kgrl_succ) / len(kgrl_succ) if kgrl_succ else math.nan,
            "first_success": next((i + 1 for i, s in enumerate(kgrl_succ) if s), None),
            "collisions": sum(int(r["collisions"]) for r in eps),
            "constraint_violations": sum(int(r["constraint_violations"]) for r in eps),
            "command_violations": sum(int(r["command_violations"]) for r in eps),
            "max_xy_excursion_mm": max((float(r["max_xy_excursion_mm"]) for r in eps), default=math.nan),
            "qp_failures": sum(int(r["qp_failures"]) for r in eps),
            "mean_force_per_episode": [float(r["mean_force"]) for r in eps],
            "peak_force_per_episode": [float(r["peak_force"]) for r in eps],
            "length_per_episode": [int(r["length"]) for r in eps],
            "return_per_episode": [float(r["return"]) for r in eps],
        },
    }
    return out


def train_overrides(error_seed: int | None, sets: list[str]) -> list[str]:
    """The ``kgrl train --set`` overrides of a run: its fixed error, then the user's."""
    return ([] if error_seed is None else [f"env_kwargs.fixed_error_seed={error_seed}"]) + list(sets)


def write_summary(run_dir: Path, error_seed, seed, lfd: list[dict], lfd_wall_s: float | None,
                  train_wall_s: float | None, failed: dict[str, str]) -> dict:
    """``<run>/summary.json`` from the run's folder; ``failed`` maps a failed arm
    (``lfd_vanilla_kmp``, ``kgrl_tqc``) to its error."""
    from kgrl_drake.tasks.bnc.demonstrations import world_fingerprint

    summary = summarize_run(lfd, run_dir / "train", error_seed, seed)
    summary.update(world_fingerprint=world_fingerprint(), host=platform.node(),
                   load_average=os.getloadavg()[0], lfd_wall_s=lfd_wall_s,
                   train_wall_s_this_invocation=train_wall_s, failed=dict(failed))
    _write_json(run_dir / "summary.json", summary)
    return summary


def run_one(error_seed: int | None, seed: int, episodes: int, out: Path, sets: list[str],
            vanilla_episodes: int, algo: str) -> dict:
    """One run in this process: the vanilla arm, then ``kgrl train``'s own function."""
    from kgrl_drake.rl.train import train

    out.mkdir(parents=True, exist_ok=True)
    lfd = run_vanilla(error_seed, seed, vanilla_budget(error_seed, episodes, vanilla_episodes),
                      out / "lfd.jsonl")
    t0 = time.perf_counter()
    train(TASK, METHOD, episodes, seed, out / "train", overrides=train_overrides(error_seed, sets),
          progress=False, checkpoint_every=CHECKPOINT_EVERY, algo=algo)
    return write_summary(out, error_seed, seed, lfd["rows"], lfd["wall_s"],
                         time.perf_counter() - t0, {})


# ---- many runs ---------------------------------------------------------------------------
def pick_fixed_errors(runs: int, base: int) -> list[tuple[int, bool]]:
    """``runs`` error seeds from ``base`` on: half where the vanilla KMP fails (the first
    ones found), the rest where it succeeds."""
    want_fail, want_ok = (runs + 1) // 2, runs // 2
    fails, oks, k = [], [], base
    env = _vanilla_env(None, 0)
    while len(fails) < want_fail or len(oks) < want_ok:
        if k > base + 50 * runs + 100:
            _fail(f"--runs: found only {len(fails)} failing and {len(oks)} succeeding errors "
                  f"for the vanilla KMP among error seeds {base}..{k - 1}")
        ok = classify_error(env, k)
        print(f"error seed {k}: vanilla KMP {'locks' if ok else 'fails'}", flush=True)
        if ok and len(oks) < want_ok:
            oks.append(k)
        elif not ok and len(fails) < want_fail:
            fails.append(k)
        k += 1
    return [(k, False) for k in fails] + [(k, True) for k in oks]


def sweep_trials(plan: list[tuple[int | None, int]], episodes: int, sets: list[str],
                 algo: str) -> list:
    """The ``kgrl_tqc`` arm of every run as a sweep trial: ``kgrl train --task bnc --method
    kgrl`` into ``<run>/train``, with the run's overrides."""
    from kgrl_drake.rl.sweep import Trial

    trials = []
    for error_seed, seed in plan:
        extra = ["--checkpoint-every", str(CHECKPOINT_EVERY), "--algo", algo]
        for override in train_overrides(error_seed, sets):
            extra += ["--set", override]
        trials.append(Trial(TASK, METHOD, seed, episodes, tuple(extra),
                            name=f"{_run_name(error_seed, seed)}/train"))
    return trials


def run_many(plan: list[tuple[int | None, int]], args) -> list[str]:
    """Every run of ``plan`` on Ray; returns the names of the runs with a failed arm.

    The vanilla arms are submitted first as Ray tasks (retried if their worker dies), then
    the training runs as one sweep; both draw on the same CPUs, so the first trials start
    while the last vanilla arms finish.
    """
    import ray

    from kgrl_drake.rl.sweep import ray_session, run_sweep

    out = Path(args.out).resolve()
    names = [_run_name(e, s) for e, s in plan]
    trials = sweep_trials(plan, args.episodes, args.set, args.algo)
    print(f"{len(plan)} runs as a Ray sweep ({args.address or f'local, {args.jobs} CPUs'}; "
          f"{args.cpus_per_trial:g} per run): {', '.join(names)}", flush=True)
    with ray_session(args.address, None if args.address else args.jobs):
        vanilla = ray.remote(run_vanilla).options(num_cpus=args.cpus_per_trial,
                                                  max_retries=args.max_retries)
        lfd_refs = {name: vanilla.remote(e, s, vanilla_budget(e, args.episodes, args.vanilla_episodes),
                                         out / name / "lfd.jsonl")
                    for name, (e, s) in zip(names, plan)}
        sweep = run_sweep(trials, out, cpus_per_trial=args.cpus_per_trial,
                          max_retries=args.max_retries,
                          log=lambda line: print(line, flush=True))
        lfd = {}
        for name, ref in lfd_refs.items():
            try:
                lfd[name] = ray.get(ref)
            except Exception as err:  # a Ray error or the env's own; the run names it
                lfd[name] = {"error": f"{type(err).__name__}: {str(err).strip().splitlines()[-1][:300]}"}
    failed = []
    for name, (error_seed, seed), result in zip(names, plan, sweep.results):
        errors = {}
        if "error" in lfd[name]:
            errors["lfd_vanilla_kmp"] = lfd[name]["error"]
        if not result.ok:
            errors["kgrl_tqc"] = result.error
        rows = lfd[name].get("rows") or _read_lfd(out / name / "lfd.jsonl")
        write_summary(out / name, error_seed, seed, rows, lfd[name].get("wall_s"),
                      result.wall_s if result.ok else None, errors)
        if errors:
            failed.append(name)
            for arm, error in errors.items():
                print(f"failed: {name}: {arm}: {error}", flush=True)
    if failed:
        print(f"failed runs: {', '.join(failed)} (logs in {out / 'logs'}); rerun the command "
              "to resume them", flush=True)
    return failed


# ---- the report --------------------------------------------------------------------------
def _mean(values):
    values = [v for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))]
    return sum(values) / len(values) if values else math.nan


def _rate(succ: str, lo: int, hi: int) -> float:
    part = succ[lo - 1:hi]
    return sum(int(c) for c in part) / len(part) if part else math.nan


#: The per-run success rates aggregated over runs, with their labels.
SUCCESS_METRICS = {"vanilla_success": "vanilla KMP, all episodes", "success_1_10": "KGRL, episodes 1-10",
                   "success_11_20": "KGRL, episodes 11-20", "success_36_45": "KGRL, episodes 36-45",
                   "success_81_100": "KGRL, episodes 81-100", "success_1_45": "KGRL, episodes 1-45"}


def success_over_runs(rows: list[dict]) -> dict:
    """Mean ± std and the IQM with its bootstrap interval over runs of each success rate in
    :data:`SUCCESS_METRICS`, over the runs that have those episodes (none: left out)."""
    from kgrl_drake.rl.aggregate import aggregate

    out = {}
    for key in SUCCESS_METRICS:
        values = [r[key] for r in rows if not math.isnan(r[key])]
        if values:
            out[key] = aggregate(values)
    return out


def report(out: Path, fresh: bool) -> dict:
    from kgrl_drake.rl.aggregate import format_iqm

    summaries = [json.loads(p.read_text()) for p in sorted(out.glob("*/summary.json"))]
    summaries = [s for s in summaries if (s["fixed_error_seed"] is None) == fresh]
    if not summaries:
        _fail(f"--report: no {'fresh-error' if fresh else 'fixed-error'} runs with a summary.json in {out}")
    rows = []
    print(f"\n{'run':<22} {'error (mm, deg)':<24} {'KMP':>5} {'first':>5} {'1-10':>5} {'11-20':>5} "
          f"{'36-45':>5} {'81-100':>6} {'viol':>4} {'exc mm':>6} {'F5→F5 N':>12} {'len5→len5':>10}")
    for s in summaries:
        k = s["kgrl_tqc"]
        succ = k["success_per_episode"]
        f, L = k["mean_force_per_episode"], k["length_per_episode"]
        row = {"run": s["run"], "vanilla_success": s["lfd_vanilla_kmp"]["success_rate"],
               "episodes": k["episodes"], "first_success": k["first_success"],
               "success_1_10": _rate(succ, 1, 10), "success_11_20": _rate(succ, 11, 20),
               "success_36_45": _rate(succ, 36, 45), "success_81_100": _rate(succ, 81, 100),
               "success_1_45": _rate(succ, 1, 45),
               "violations": k["constraint_violations"], "max_xy_excursion_mm": k["max_xy_excursion_mm"],
               "force_first5": _mean(f[:5]), "force_last5": _mean(f[-5:]),
               "length_first5": _mean(L[:5]), "length_last5": _mean(L[-5:])}
        rows.append(row)
        e = s.get("jack_error")
        err = "fresh" if e is None else f"({1e3 * e['dx']:+.2f}, {1e3 * e['dy']:+.2f}) {e['dyaw_deg']:+.2f}"
        print(f"{row['run']:<22} {err:<24} {row['vanilla_success']:5.2f} {str(row['first_success']):>5} "
              f"{row['success_1_10']:5.2f} {row['success_11_20']:5.2f} {row['success_36_45']:5.2f} "
              f"{row['success_81_100']:6.2f} {row['violations']:4d} {row['max_xy_excursion_mm']:6.2f} "
              f"{row['force_first5']:5.2f}→{row['force_last5']:5.2f} "
              f"{row['length_first5']:4.0f}→{row['length_last5']:4.0f}")
    agg = {"runs": len(rows),
           "vanilla_fails_in": sum(r["vanilla_success"] < 0.5 for r in rows),
           "min_success_11_20": min(r["success_11_20"] for r in rows),
           "min_success_36_45": min(r["success_36_45"] for r in rows),
           "min_success_81_100": min(r["success_81_100"] for r in rows),
           "max_first_success": max((r["first_success"] or 10**9) for r in rows),
           "total_violations": sum(r["violations"] for r in rows),
           "max_xy_excursion_mm": max(r["max_xy_excursion_mm"] for r in rows),
           "mean_force_first5": _mean([r["force_first5"] for r in rows]),
           "mean_force_last5": _mean([r["force_last5"] for r in rows]),
           "mean_length_first5": _mean([r["length_first5"] for r in rows]),
           "mean_length_last5": _mean([r["length_last5"] for r in rows]),
           "min_success_1_45_where_vanilla_succeeds": min(
               (r["success_1_45"] for r in rows if r["vanilla_success"] >= 0.5), default=math.nan)}
    agg["force_reduction"] = 1.0 - agg["mean_force_last5"] / agg["mean_force_first5"]
    print("\nover runs:", json.dumps(agg, indent=1))
    over_runs = success_over_runs(rows)
    print("\nsuccess over runs (runs with the episodes): mean ± std | IQM [95% bootstrap CI]")
    for key, a in over_runs.items():
        print(f"  {SUCCESS_METRICS[key]:<28} n={a['runs']:<3} {a['mean']:.2f} ± {a['std']:.2f} | "
              f"{format_iqm(a)}")
    failed = {s["run"]: s["failed"] for s in summaries if s.get("failed")}
    for run, arms in failed.items():
        print(f"failed: {run}: " + "; ".join(f"{arm}: {error}" for arm, error in arms.items()))
    if fresh:
        checks = [("success over episodes 81-100, every run >= 0.8", agg["min_success_81_100"] >= 0.8)]
    else:
        checks = [
            ("success episodes 11-20, every run >= 0.9", agg["min_success_11_20"] >= 0.9),
            ("success episodes 36-45, every run = 1.0", agg["min_success_36_45"] >= 1.0),
            ("first success by episode 10 in every run", agg["max_first_success"] <= 10),
            ("physical XY-box violations over all training = 0", agg["total_violations"] == 0),
            ("mean force last 5 vs first 5 >= 30% lower", agg["force_reduction"] >= 0.3),
            ("episode length last 5 < first 5", agg["mean_length_last5"] < agg["mean_length_first5"]),
            ("where the vanilla KMP succeeds: KGRL success 1-45 >= 0.9",
             agg["min_success_1_45_where_vanilla_succeeds"] >= 0.9),
            ("half the runs or more with errors where the vanilla KMP fails",
             2 * agg["vanilla_fails_in"] >= agg["runs"])]
    print()
    for text, ok in checks:
        print(f"  [{'x' if ok else ' '}] {text}")
    result = {"runs": rows, "aggregate": agg, "success_over_runs": over_runs, "failed": failed,
              "targets": {t: bool(ok) for t, ok in checks}}
    _write_json(out / ("report_fresh.json" if fresh else "report.json"), result)
    return result


def main(argv=None) -> int:
    parser = ArgumentParser(prog="kgrl bench bnc-kgrl", description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=45)
    parser.add_argument("--vanilla-episodes", type=int, default=5, metavar="V",
                        help="episodes of the vanilla KMP per fixed error (deterministic, so its "
                             "episodes repeat; default 5); with --fresh-errors, --episodes")
    parser.add_argument("--seed", type=seed_arg, default=0, help="training seed (the first, with --runs)")
    parser.add_argument("--runs", type=int, help="pick this many runs and run them")
    parser.add_argument("--fixed-error-seed", type=seed_arg, metavar="K",
                        help="one run with the systematic error draw_jack_error(scenario, K)")
    parser.add_argument("--fresh-errors", action="store_true",
                        help="a fresh jack error every episode instead of a fixed one")
    parser.add_argument("--error-seed-base", type=seed_arg, default=1000,
                        help="first candidate error seed for --runs (default 1000)")
    parser.add_argument("--jobs", type=int, default=max(1, (os.cpu_count() or 1)),
                        help="CPUs of the local Ray for --runs: runs in parallel at one CPU each "
                             "(default: the number of cores)")
    parser.add_argument("--address", default=None,
                        help="Ray cluster for --runs: auto, or ray://host:10001 (default: a local "
                             "Ray); --out must be a folder every node sees")
    parser.add_argument("--cpus-per-trial", type=positive_number, default=1.0,
                        help="Ray CPUs per run with --runs (default 1)")
    parser.add_argument("--max-retries", type=int, default=3,
                        help="retries of a run whose Ray worker is killed (default 3)")
    parser.add_argument("--out", type=path_arg, default="out/bench/bnc_kgrl")
    parser.add_argument("--report", action="store_true", help="only print the table of saved runs")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="hyperparameter override, as kgrl train --set")
    parser.add_argument("--algo", default="fast_tqc", choices=sorted(ALGOS),
                        help="the algorithm of every run (default fast_tqc: TQC's update, "
                             "faster; kgrl bench tqc times both)")
    args = parser.parse_args(argv)
    if args.fixed_error_seed is not None and args.fresh_errors:
        _fail("--fixed-error-seed: cannot be combined with --fresh-errors (one fixed error, or a "
              "fresh one every episode)")
    if args.fixed_error_seed is not None and args.runs is not None:
        _fail("--fixed-error-seed: names one run; --runs picks its own errors")
    for name in ("episodes", "jobs", "vanilla_episodes") + (("runs",) if args.runs is not None else ()):
        if getattr(args, name) < 1:
            _fail(f"--{name.replace('_', '-')}: must be >= 1, got {getattr(args, name)}")
    if args.max_retries < 0:
        _fail(f"--max-retries: must be >= 0, got {args.max_retries}")
    if args.address is not None and args.runs is None and not args.report:
        _fail("--address: runs on Ray only with --runs R (a single run runs in this process)")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    try:
        out = writable_dir(args.out, "--out")  # not a file, nor inside one, and writable
    except PathError as err:
        _fail(str(err))
    if args.report:
        report(out, args.fresh_errors)
        return 0
    print(f"kgrl bench bnc-kgrl: episodes={args.episodes} out={out} host={platform.node()} "
          f"cpus={os.cpu_count()} load={os.getloadavg()[0]:.1f}", flush=True)
    if args.runs is None:
        if args.fixed_error_seed is None and not args.fresh_errors:
            _fail("give --runs R, --fixed-error-seed K or --fresh-errors")
        error_seed = None if args.fresh_errors else args.fixed_error_seed
        summary = run_one(error_seed, args.seed, args.episodes, out / _run_name(error_seed, args.seed),
                          args.set, vanilla_episodes=args.vanilla_episodes, algo=args.algo)
        k = summary["kgrl_tqc"]
        print(f"{summary['run']}: vanilla KMP {summary['lfd_vanilla_kmp']['success_per_episode']}\n"
              f"{'':>{len(summary['run'])}}  KGRL        {k['success_per_episode']} "
              f"(violations {k['constraint_violations']}, max excursion {k['max_xy_excursion_mm']:.2f} mm)")
        return 0
    seeds = [args.seed + i for i in range(args.runs)]
    if args.fresh_errors:
        plan = [(None, s) for s in seeds]
    else:
        picked = pick_fixed_errors(args.runs, args.error_seed_base)
        plan = [(k, s) for (k, _), s in zip(picked, seeds)]
    failed = run_many(plan, args)
    report(out, args.fresh_errors)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
