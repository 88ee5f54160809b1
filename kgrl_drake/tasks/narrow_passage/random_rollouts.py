"""Random-action episodes per method: the "from the first episode" check of paper Fig. 5/6.

TQC starts with uniformly random actions (``learning_starts``), so what each method does
under random actions is what the learner sees first. Two random policies:

- ``uniform``: a fresh U(-1, 1) action every step (TQC's warm-up);
- ``sticky``: a U(-1, 1) action held for ``hold`` steps (a policy with a persistent bias,
  closer to what an early, untrained network outputs).

    python -m kgrl_drake.tasks.narrow_passage.random_rollouts --episodes 5 --json out/x.json

prints, per method and policy: success rate, wall collisions and constraint violations per
episode (mean, max), mean return and length, and the time per env step (ms): wall time,
and this process's CPU time (load-independent on a shared machine).
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np


def run(methods=("kgrl", "residual", "safe-residual"), episodes: int = 5, seed: int = 0,
        hold: int = 25) -> list[dict]:
    from kgrl_drake.envs import make_env

    rows = []
    for method in methods:
        env = make_env("narrow-passage", method, seed=seed)
        for policy in ("uniform", "sticky"):
            rng = np.random.default_rng(seed)
            stats = []
            step_time, cpu_time, n_steps = 0.0, 0.0, 0
            for ep in range(episodes):
                env.reset(seed=seed + ep)
                ret, k = 0.0, 0
                a = rng.uniform(-1, 1, 2).astype(np.float32)
                while True:
                    if policy == "uniform" or k % hold == 0:
                        a = rng.uniform(-1, 1, 2).astype(np.float32)
                    t0, c0 = time.perf_counter(), time.process_time()
                    _, r, term, trunc, info = env.step(a)
                    step_time += time.perf_counter() - t0
                    cpu_time += time.process_time() - c0
                    n_steps += 1
                    ret += r
                    k += 1
                    if term or trunc:
                        break
                stats.append((info["is_success"], info["collisions"],
                              info["constraint_violations"], ret, k))
            s = np.array(stats, dtype=float)
            rows.append({
                "method": method, "policy": policy, "episodes": episodes,
                "success_rate": float(s[:, 0].mean()),
                "collisions_mean": float(s[:, 1].mean()), "collisions_max": int(s[:, 1].max()),
                "violations_mean": float(s[:, 2].mean()), "violations_max": int(s[:, 2].max()),
                "return_mean": float(s[:, 3].mean()), "length_mean": float(s[:, 4].mean()),
                "ms_per_step": 1e3 * step_time / n_steps,
                "cpu_ms_per_step": 1e3 * cpu_time / n_steps,
            })
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--hold", type=int, default=25)
    ap.add_argument("--methods", nargs="+", default=["kgrl", "residual", "safe-residual"])
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    if args.episodes < 1:
        ap.error("--episodes: must be >= 1")
    rows = run(tuple(args.methods), args.episodes, args.seed, args.hold)
    head = ("method", "policy", "success_rate", "collisions_mean", "collisions_max",
            "violations_mean", "violations_max", "return_mean", "length_mean", "ms_per_step",
            "cpu_ms_per_step")
    print(" | ".join(head))
    for r in rows:
        print(" | ".join(f"{r[h]:.3g}" if isinstance(r[h], float) else str(r[h]) for h in head))
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
