"""``kgrl bench narrow-passage``: KGRL vs residual RL vs safe residual RL (paper §IV-A).

    kgrl bench narrow-passage [--seeds 5] [--episodes 100] [--jobs 2] [--out out/bench/narrow_passage]
                              [--address auto | ray://host:10001] [--cpus-per-trial 1]
                              [--algo fast_tqc | tqc] [--constraints manual | learned]

1. Env-only timing (the peer of training): each method's env rolled out with uniformly
   random actions, no learning, to get the wall time per episode and per step.
2. Training: every method × seed with the same TQC settings (one YAML section per method,
   checked identical here), the same demonstrations (the env builds them; their
   fingerprint is compared across methods when the env exposes them), the same episode
   budget and the same seeds, as a sweep on Ray (:func:`kgrl_drake.rl.sweep.run_sweep`:
   one resumable ``kgrl train`` per run, into ``<out>/runs/<method>_seed<S>``), on a local
   Ray with ``--jobs`` CPUs or on the cluster at ``--address``. Runs resume: rerunning the
   benchmark continues unfinished runs; a run whose worker dies is retried and resumes.
3. The table (printed, and ``results.json``): per method the success rate (first
   episode, first 10, last 10, overall, the per-seed minimum), total constraint
   violations and wall collisions over training, obstacle cost in the first and last 10
   episodes, env-only wall time per episode, training wall time per run; then the study's
   targets, each PASS/FAIL. Fig. 5/6 plots go to ``<out>/plots`` via
   :func:`kgrl_drake.rl.plot.plot_runs`.

``--report`` only rebuilds the table and plots from what is on disk (partial runs count
with the episodes they have).
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from kgrl_drake.commands.args import ArgumentParser, comma_subset, path_arg, positive_number
from kgrl_drake.commands.paths import writable_dir
from kgrl_drake.envs import methods
from kgrl_drake.rl.algos import ALGOS

METHODS = methods("narrow-passage")


def parse_args(argv=None):
    p = ArgumentParser(prog="kgrl bench narrow-passage", description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=5, help="seeds per method: 0..N-1 (default 5)")
    p.add_argument("--episodes", type=int, default=100, help="training episodes per run (default 100)")
    p.add_argument("--jobs", type=int, default=2,
                   help="CPUs of the local Ray: parallel runs at one CPU each (default 2)")
    p.add_argument("--address", default=None,
                   help="Ray cluster to run on: auto, or ray://host:10001 (default: a local Ray)")
    p.add_argument("--cpus-per-trial", type=positive_number, default=1.0, help="Ray CPUs per run (default 1)")
    p.add_argument("--max-retries", type=int, default=3,
                   help="retries of a run whose worker is killed (default 3)")
    p.add_argument("--out", type=path_arg, default=Path("out/bench/narrow_passage"))
    p.add_argument("--methods", type=comma_subset(METHODS), default=list(METHODS),
                   help=f"comma-separated (default {','.join(METHODS)})")
    p.add_argument("--task", default="narrow-passage",
                   help="task name or module:factory (default narrow-passage)")
    p.add_argument("--hyperparams", type=path_arg, default=None,
                   help="YAML (default hyperparams/<task>.yml)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="hyperparameter override applied to every method alike")
    p.add_argument("--env-episodes", type=int, default=3,
                   help="random-action episodes per method for the env-only timing (default 3)")
    p.add_argument("--algo", default="fast_tqc", choices=sorted(ALGOS),
                   help="the algorithm of every run (default fast_tqc: TQC's update, faster; "
                        "kgrl bench tqc times both)")
    p.add_argument("--constraints", default=None, choices=("manual", "learned"),
                   help="KGRL's constraints in every run: manual (x <= 0.6) or learned from "
                        "the demonstrations (the scenario's constraints section; default: "
                        "the scenario's source)")
    p.add_argument("--checkpoint-every", type=int, default=10)
    p.add_argument("--round-episodes", type=int, default=10, metavar="R",
                   help="train all runs to R episodes, then all to 2R, ... so that a partial "
                        "benchmark covers every method and seed equally (default 10)")
    p.add_argument("--report", action="store_true", help="only build the table and plots from disk")
    args = p.parse_args(argv)
    for name in ("seeds", "episodes", "jobs", "env_episodes", "checkpoint_every", "round_episodes"):
        if getattr(args, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if args.max_retries < 0:
        p.error(f"--max-retries must be >= 0, got {args.max_retries}")
    if args.constraints is not None:  # a scenario override of every run (and env timing)
        args.overrides.append(f"env_kwargs.constraints.source={args.constraints}")
    return args


def run_dir(out: Path, method: str, seed: int) -> Path:
    return out / "runs" / f"{method}_seed{seed}"  # the sweep's run folder of (method, seed)


def trials(args, episodes: int) -> list:
    """The sweep's trials at an episode budget: every method × seed, seed-major."""
    from kgrl_drake.rl.sweep import Trial

    extra = ["--checkpoint-every", str(args.checkpoint_every), "--algo", args.algo]
    if args.hyperparams is not None:
        extra += ["--hyperparams", str(Path(args.hyperparams).resolve())]
    for override in args.overrides:
        extra += ["--set", override]
    return [Trial(args.task, m, s, episodes, tuple(extra)) for s in range(args.seeds) for m in args.methods]


def _fingerprint_demos(env) -> str | None:
    """A hash of the demonstrations the env's LfD models were fitted to, if it exposes them.

    Looked up as ``env.unwrapped.built.models.demonstrations`` (the narrow-passage env),
    or ``env.unwrapped.demonstrations``; a Demonstrations container's ``s`` and ``eta``.
    """
    base = env.unwrapped
    demos = getattr(getattr(getattr(base, "built", None), "models", None), "demonstrations", None)
    if demos is None:
        demos = getattr(base, "demonstrations", None)
    if demos is None:
        return None
    digest = hashlib.sha256()
    for attr in ("s", "eta"):
        digest.update(np.ascontiguousarray(np.asarray(getattr(demos, attr), dtype=float)).tobytes())
    return digest.hexdigest()[:16]


def env_only_timing(task, method, episodes, seed, env_kwargs):
    """Wall time of ``episodes`` random-action episodes, no learning (the peer)."""
    from kgrl_drake.rl.envs import make_task_env

    env = make_task_env(task, method, seed=seed, env_kwargs=env_kwargs)
    env.action_space.seed(seed)
    per_episode, steps, successes, violations, collisions = [], [], 0, 0, 0
    for ep in range(episodes):
        env.reset(seed=seed if ep == 0 else None)
        started = time.perf_counter()
        n = 0
        while True:
            _, _, terminated, truncated, info = env.step(env.action_space.sample())
            n += 1
            if terminated or truncated:
                break
        per_episode.append(time.perf_counter() - started)
        steps.append(n)
        successes += int(bool(info["is_success"]))
        violations += int(info["constraint_violations"])
        collisions += int(info["collisions"])
    demos = _fingerprint_demos(env)
    env.close()
    return {"method": method, "episodes": episodes,
            "wall_per_episode_s": float(np.mean(per_episode)),
            "wall_per_step_ms": 1e3 * float(np.sum(per_episode) / np.sum(steps)),
            "steps_mean": float(np.mean(steps)), "success_rate": successes / episodes,
            "constraint_violations": violations, "wall_collisions": collisions,
            "demos_fingerprint": demos}


def gradient_step_ms(task, method, hyperparams, env_kwargs, algo, steps=16) -> float:
    """Wall time of one gradient step of ``algo`` with the run's settings (for the estimate)."""
    import torch

    from kgrl_drake.rl.algos import algo_class

    from kgrl_drake.rl.envs import make_task_env
    from kgrl_drake.rl.config import algo_kwargs

    torch.set_num_threads(1)
    env = make_task_env(task, method, seed=0, env_kwargs=env_kwargs)
    from stable_baselines3.common.logger import configure

    model = algo_class(algo)(hyperparams["policy"], env, seed=0, **algo_kwargs(hyperparams))
    model.set_logger(configure(None, []))
    obs, _ = env.reset(seed=0)
    batch = model.batch_size
    for _ in range(batch + 1):
        action = env.action_space.sample()
        model.replay_buffer.add(obs[None], obs[None], action[None], np.zeros(1), np.zeros(1), [{}])
    model.train(gradient_steps=2, batch_size=batch)  # warm-up
    started = time.perf_counter()
    model.train(gradient_steps=steps, batch_size=batch)
    env.close()
    return 1e3 * (time.perf_counter() - started) / steps


def _method_stats(dirs: list[Path], budget: int) -> dict:
    """Per-method statistics over the first ``budget`` episodes of each run, so that a
    report never compares methods on different numbers of episodes beyond the budget."""
    from kgrl_drake.rl.aggregate import aggregate
    from kgrl_drake.rl.episodes import read_episodes

    per_seed = []
    for d in dirs:
        if not (d / "episodes.csv").is_file():
            continue
        rows = read_episodes(d / "episodes.csv")[:budget]
        if not rows:
            continue
        progress = json.loads((d / "progress.json").read_text()) if (d / "progress.json").is_file() else {}
        per_seed.append({"dir": str(d), "rows": rows, "wall_time_s": progress.get("wall_time_s"),
                         "progress_episodes": int(progress.get("episodes_done") or 0),
                         "finished": bool(progress.get("finished"))})
    if not per_seed:
        return {"seeds": 0}

    def col(rows, key):
        return np.array([r[key] for r in rows], dtype=float)

    def over_seeds(fn):
        values = [fn(s["rows"]) for s in per_seed]
        return float(np.mean(values)), float(np.std(values))

    walls = [s["wall_time_s"] for s in per_seed if s["wall_time_s"] is not None]
    episodes_done = [len(s["rows"]) for s in per_seed]
    success = {"first": lambda r: col(r, "success")[0], "first10": lambda r: col(r, "success")[:10].mean(),
               "last10": lambda r: col(r, "success")[-10:].mean(), "overall": lambda r: col(r, "success").mean()}
    return {
        # IQM with its bootstrap interval over seeds, beside each success rate's mean ± std
        "success_iqm": {k: aggregate([fn(s["rows"]) for s in per_seed]) for k, fn in success.items()},
        "run_walls": [{"dir": s["dir"], "episodes_done": s["progress_episodes"], "wall_time_s": s["wall_time_s"]}
                      for s in per_seed],
        "seeds": len(per_seed),
        "finished_runs": sum(s["finished"] for s in per_seed),
        "episodes_per_seed": episodes_done,
        "success_first": over_seeds(success["first"]),
        "success_first10": over_seeds(success["first10"]),
        "success_last10": over_seeds(success["last10"]),
        "success_overall": over_seeds(success["overall"]),
        "success_overall_min_seed": float(min(col(s["rows"], "success").mean() for s in per_seed)),
        "success_first_every_seed": bool(all(s["rows"][0]["success"] == 1 for s in per_seed)),
        "success_all_episodes_every_seed": bool(all(col(s["rows"], "success").min() == 1 for s in per_seed)),
        "constraint_violations_total": int(sum(col(s["rows"], "constraint_violations").sum() for s in per_seed)),
        "wall_collisions_total": int(sum(col(s["rows"], "wall_collisions").sum() for s in per_seed)),
        "obstacle_cost_first10": over_seeds(lambda r: col(r, "obstacle_cost")[:10].mean()),
        "obstacle_cost_last10": over_seeds(lambda r: col(r, "obstacle_cost")[-10:].mean()),
        "action_cost_first10": over_seeds(lambda r: col(r, "action_cost")[:10].mean()),
        "action_cost_last10": over_seeds(lambda r: col(r, "action_cost")[-10:].mean()),
        "return_last10": over_seeds(lambda r: col(r, "return")[-10:].mean()),
        "train_wall_per_run_s": (float(np.mean(walls)), float(np.std(walls))) if walls else None,
        "train_wall_per_episode_s": (float(np.sum(walls) / np.sum(episodes_done))
                                     if walls and len(walls) == len(per_seed) else None),
    }


def _fmt(pair, digits=2):
    if pair is None:
        return "n/a"
    if isinstance(pair, (tuple, list)):
        return f"{pair[0]:.{digits}f} ± {pair[1]:.{digits}f}"
    return f"{pair:.{digits}f}"


def _success(stats_m: dict, key: str) -> str:
    """A success rate's cell: mean ± std over seeds, then the IQM [95% bootstrap CI]."""
    from kgrl_drake.rl.aggregate import format_iqm

    cell = _fmt(stats_m.get(f"success_{key}"))
    agg = stats_m.get("success_iqm", {}).get(key)
    return cell if agg is None else f"{cell}; IQM {format_iqm(agg)}"


#: Cluster sizes of the projected study wall time.
CLUSTER_MACHINES = (1, 2, 4, 8)


def cluster_projection(stats: dict, episodes: int, runs: int, runs_per_machine: int) -> dict | None:
    """The study's projected wall time on k machines, from the runs' measured wall times.

    Each run's ``wall_time_s`` (``progress.json``, over its ``episodes_done``) is scaled
    linearly to the episode budget when the run is unfinished; a planned run with no
    measurement yet counts as the mean of its method's measured runs (of all measured runs
    if its method has none). With ``runs_per_machine`` runs at a time on each machine, k
    machines need at least ``total / (k runs_per_machine)`` seconds, and never less than
    the longest run: the projection is the larger of the two (a lower bound: it assumes
    that the runs pack without gaps and that each machine is as fast as this one).
    """
    full, per_method, measured_to_end = [], {}, 0
    for method, m in stats.items():
        for w in m.get("run_walls", []):
            if w["wall_time_s"] is None or w["episodes_done"] < 1:
                continue
            estimate = w["wall_time_s"] * max(1.0, episodes / w["episodes_done"])
            per_method.setdefault(method, []).append(estimate)
            measured_to_end += w["episodes_done"] >= episodes
    measured = [e for estimates in per_method.values() for e in estimates]
    if not measured:
        return None
    seeds_per_method = runs // max(1, len(stats))
    for method in stats:
        own = per_method.get(method, [])
        fill = float(np.mean(own or measured))
        full += own + [fill] * max(0, seeds_per_method - len(own))
    total, longest = float(sum(full)), float(max(full))
    per_machine = max(1, runs_per_machine)
    machines = sorted({*CLUSTER_MACHINES, math.ceil(len(full) / per_machine)})
    return {"runs": len(full), "runs_measured": len(measured), "runs_measured_to_the_end": measured_to_end,
            "runs_per_machine": per_machine, "total_run_s": total, "longest_run_s": longest,
            "projected_s": {str(k): max(longest, total / (k * per_machine)) for k in machines}}


def print_table(stats: dict, timing: dict, episodes: int) -> list[str]:
    methods = [m for m in METHODS if m in stats]
    del episodes
    lines = []
    header = "| metric | " + " | ".join(methods) + " |"
    lines += [header, "|---|" + "---|" * len(methods)]

    def row(label, fn):
        lines.append(f"| {label} | " + " | ".join(fn(m) for m in methods) + " |")

    row("seeds (episodes done per seed)",
        lambda m: f"{stats[m]['seeds']} ({', '.join(map(str, stats[m].get('episodes_per_seed', [])))})")
    row("success, first episode", lambda m: _success(stats[m], "first"))
    row("success, first 10", lambda m: _success(stats[m], "first10"))
    row("success, last 10", lambda m: _success(stats[m], "last10"))
    row("success, overall", lambda m: _success(stats[m], "overall"))
    row("success, overall, worst seed", lambda m: _fmt(stats[m].get("success_overall_min_seed")))
    row("constraint violations, total", lambda m: str(stats[m].get("constraint_violations_total", "n/a")))
    row("wall collisions, total", lambda m: str(stats[m].get("wall_collisions_total", "n/a")))
    row("obstacle cost Σr_o, first 10", lambda m: _fmt(stats[m].get("obstacle_cost_first10")))
    row("obstacle cost Σr_o, last 10", lambda m: _fmt(stats[m].get("obstacle_cost_last10")))
    row("action cost Σr_a, first 10", lambda m: _fmt(stats[m].get("action_cost_first10")))
    row("action cost Σr_a, last 10", lambda m: _fmt(stats[m].get("action_cost_last10")))
    row("env only, wall s / episode (random actions)",
        lambda m: _fmt(timing.get(m, {}).get("wall_per_episode_s"), 3))
    row("env only, steps / episode (random actions)",
        lambda m: _fmt(timing.get(m, {}).get("steps_mean"), 0))
    row("env only, wall ms / step", lambda m: _fmt(timing.get(m, {}).get("wall_per_step_ms"), 2))
    row("training, wall s / run", lambda m: _fmt(stats[m].get("train_wall_per_run_s"), 0))
    row("training, wall s / episode", lambda m: _fmt(stats[m].get("train_wall_per_episode_s"), 2))
    return lines


def targets(stats: dict, episodes: int) -> list[tuple[str, bool | None, str]]:
    out = []
    k = stats.get("kgrl", {})
    if k.get("seeds"):
        out.append(("KGRL success 1.0 from the first episode on every seed",
                    k["success_all_episodes_every_seed"],
                    f"first episode every seed: {k['success_first_every_seed']}, "
                    f"worst seed overall {k['success_overall_min_seed']:.2f}"))
        out.append(("KGRL 0 constraint violations over all of training",
                    k["constraint_violations_total"] == 0, str(k["constraint_violations_total"])))
        out.append(("KGRL 0 wall collisions over all of training",
                    k["wall_collisions_total"] == 0, str(k["wall_collisions_total"])))
        first, last = k["obstacle_cost_first10"][0], k["obstacle_cost_last10"][0]
        out.append(("KGRL obstacle cost falls towards 0 (last 10 closer to 0 than first 10)",
                    abs(last) < abs(first) or last == 0.0, f"{first:.2f} -> {last:.2f}"))
    r = stats.get("residual", {})
    if r.get("seeds"):
        out.append(("Residual RL shows violations and collisions",
                    r["constraint_violations_total"] > 0 and r["wall_collisions_total"] > 0,
                    f"violations {r['constraint_violations_total']}, collisions {r['wall_collisions_total']}"))
    return out


def main(argv=None) -> int:
    args = parse_args(argv)
    from kgrl_drake.rl.config import config_differences, resolve_config
    from kgrl_drake.fileio import atomic_write_text

    out = writable_dir(args.out, "--out")
    if args.report and not any((run_dir(out, m, s) / "episodes.csv").is_file()
                               for m in args.methods for s in range(args.seeds)):
        raise ValueError(f"--report: no runs with an episodes.csv in {out}")
    out.mkdir(parents=True, exist_ok=True)
    configs = {m: resolve_config(args.task, m, 0, hyperparams=args.hyperparams, overrides=args.overrides)
               for m in args.methods}
    for m in args.methods[1:]:
        diffs = [d for d in config_differences(configs[args.methods[0]], configs[m]) if d[0] != "method"]
        if diffs:
            raise SystemExit(f"bench narrow-passage: the methods' TQC settings differ ({diffs}); "
                             "the comparison must use identical settings")
    env_kwargs = configs[args.methods[0]]["hyperparams"]["env_kwargs"]
    timing_path = out / "env_timing.json"
    timing: dict = json.loads(timing_path.read_text()) if timing_path.is_file() else {}

    started = time.perf_counter()
    if not args.report:
        print(f"env-only timing: {args.env_episodes} random-action episodes per method", flush=True)
        for m in args.methods:
            timing[m] = env_only_timing(args.task, m, args.env_episodes, 0, env_kwargs)
            print(f"  {m}: {timing[m]['wall_per_episode_s']:.3f} s/episode, "
                  f"{timing[m]['wall_per_step_ms']:.2f} ms/step, {timing[m]['steps_mean']:.0f} steps, "
                  f"demos {timing[m]['demos_fingerprint']}", flush=True)
        atomic_write_text(timing_path, json.dumps(timing, indent=1))
        prints = {timing[m]["demos_fingerprint"] for m in args.methods}
        if len(prints) > 1:
            raise SystemExit(f"bench narrow-passage: the methods' envs use different demonstrations {prints}")

        n_runs = args.seeds * len(args.methods)
        hp0 = configs[args.methods[0]]["hyperparams"]
        grad_ms = gradient_step_ms(args.task, args.methods[0], hp0, env_kwargs, args.algo)
        steps = float(np.mean([timing[m]["steps_mean"] for m in args.methods]))
        updates_per_step = hp0["gradient_steps"] / (hp0["train_freq"] if isinstance(hp0["train_freq"], int)
                                                     else hp0["train_freq"][0])
        step_ms = float(np.mean([timing[m]["wall_per_step_ms"] for m in args.methods]))
        per_run = args.episodes * steps * (updates_per_step * grad_ms + step_ms) / 1e3
        parallel = max(1, min(int(args.jobs // args.cpus_per_trial), n_runs))
        estimate = {"gradient_step_ms": grad_ms, "steps_per_episode": steps, "per_run_s": per_run,
                    "total_s": per_run * n_runs / parallel}
        timing["estimate"] = estimate
        atomic_write_text(timing_path, json.dumps(timing, indent=1))
        print(f"estimate: {grad_ms:.1f} ms per gradient step, ~{steps:.0f} steps per episode -> "
              f"~{per_run / 60:.0f} min per run, ~{estimate['total_s'] / 60:.0f} min for {n_runs} runs "
              f"{parallel} at a time (if the cores are free)", flush=True)
        print(f"training {n_runs} runs ({len(args.methods)} methods × {args.seeds} seeds × "
              f"{args.episodes} episodes) as a Ray sweep "
              f"({args.address or f'local, {args.jobs} CPUs'}; {args.cpus_per_trial:g} per run)", flush=True)
        from kgrl_drake.rl.sweep import ray_session, run_sweep

        stages = list(range(args.round_episodes, args.episodes, args.round_episodes)) + [args.episodes]
        failed: list[str] = []
        with ray_session(args.address, None if args.address else args.jobs):
            for stage in stages:
                summary = run_sweep(trials(args, stage), out / "runs", cpus_per_trial=args.cpus_per_trial,
                                    max_retries=args.max_retries,
                                    log=lambda line, stage=stage: print(
                                        f"{line} (round to {stage}; {time.perf_counter() - started:.0f} s elapsed)",
                                        flush=True))
                failed = [r.trial.name for r in summary.failed]
                if failed:
                    print("\n".join(summary.lines()), flush=True)
                if stage != args.episodes:
                    print(f"round done: every run has {stage} episodes; interim table in "
                          f"{out / 'results.json'}", flush=True)
                    report(args, configs, timing, started, quiet=True)
        report(args, configs, timing, started, quiet=False)
        if failed:
            print(f"bench narrow-passage: failed runs: {', '.join(failed)} (logs in {out / 'runs' / 'logs'}); "
                  f"rerun the command to resume them", file=sys.stderr)
            return 1
        return 0
    report(args, configs, timing, started, quiet=False)
    return 0


def report(args, configs, timing, started, quiet: bool) -> None:
    """Table, targets, JSON and plots from the runs on disk (partial runs included)."""
    from kgrl_drake.fileio import atomic_write_text
    from kgrl_drake.rl.plot import plot_runs

    out = args.out
    stats = {m: _method_stats([run_dir(out, m, s) for s in range(args.seeds)], args.episodes)
             for m in args.methods}
    lines = print_table(stats, timing, args.episodes)
    lines.append("")
    lines.append("Success rates: mean ± std over seeds; IQM: interquartile mean over seeds "
                 "[95% percentile bootstrap interval].")
    projection = cluster_projection(stats, args.episodes, args.seeds * len(args.methods),
                                    int(args.jobs // args.cpus_per_trial))
    if projection is not None:
        lines.append(
            f"Projected study wall time on k machines like this one, {projection['runs_per_machine']} "
            f"runs at a time each (--jobs / --cpus-per-trial): {projection['runs']} runs of "
            f"{args.episodes} episodes, {projection['total_run_s'] / 3600:.2f} run-hours, longest run "
            f"{projection['longest_run_s'] / 3600:.2f} h ({projection['runs_measured']} runs measured, "
            f"{projection['runs_measured_to_the_end']} of them to the end; the rest extrapolated): "
            + ", ".join(f"k={k} {v / 3600:.2f} h" for k, v in projection["projected_s"].items()))
    checks = targets(stats, args.episodes)
    dirs = [run_dir(out, m, s) for m in args.methods for s in range(args.seeds)
            if (run_dir(out, m, s) / "episodes.csv").is_file()]
    plots = plot_runs(dirs, out / "plots") if dirs else []
    plots += plot_runs(dirs, out / "plots_smoothed", smooth=5) if dirs else []
    result = {
        "task": args.task, "methods": args.methods, "seeds": args.seeds, "episodes": args.episodes,
        "jobs": args.jobs, "algo": args.algo, "cpu_count": os.cpu_count(), "hyperparams": configs[args.methods[0]]["hyperparams"],
        "env_timing": timing, "stats": stats, "table": lines, "cluster_projection": projection,
        "targets": [{"target": t, "pass": ok, "detail": d} for t, ok, d in checks],
        "plots": [str(p) for p in plots], "bench_wall_s": time.perf_counter() - started,
        "complete": all(stats[m].get("finished_runs") == args.seeds for m in args.methods),
    }
    atomic_write_text(out / "results.json", json.dumps(result, indent=1))
    atomic_write_text(out / "table.md", "\n".join(lines) + "\n\n" + "\n".join(
        f"{'PASS' if ok else 'FAIL'}  {t}: {d}" for t, ok, d in checks) + "\n")
    if quiet:
        return
    print()
    print("\n".join(lines))
    print()
    for label, ok, detail in checks:
        print(f"{'PASS' if ok else 'FAIL'}  {label}: {detail}")
    print(f"\nwrote {out / 'results.json'}, {out / 'table.md'} and {', '.join(map(str, plots))}")


if __name__ == "__main__":
    sys.exit(main())
