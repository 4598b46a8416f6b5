"""Train a task over several seeds and tabulate rollouts to its criterion.

    python scripts/train_seeds.py --env walker --seeds 5 --popsize 12 --generations 50 \\
        --physics native --out runs/walker-seeds

Runs ``jaxdmp-train`` once per seed (in this process; the persistent compilation cache
makes every seed after the first start fast), then prints a table and writes
``OUT/summary.json``: per seed, the rollouts and wall time at which the criterion was
first met, and the reported parameters' metrics at the end.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

from jaxdmp import cli


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="walker")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--popsize", type=int, default=16)
    ap.add_argument("--generations", type=int, default=38)
    ap.add_argument("--sigma", type=float, default=None)
    ap.add_argument("--init", default=None)
    ap.add_argument("--physics", default="mjx", choices=("mjx", "native"))
    ap.add_argument("--feedback", default="none",
                    choices=("none", "phase_reset", "phase_coupling"))
    ap.add_argument("--randomize", action="store_true")
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    out = args.out or os.path.join("runs", f"{args.env}-seeds")
    rows = []
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        run_dir = os.path.join(out, f"seed{seed}")
        flags = ["--env", args.env, "--popsize", str(args.popsize), "--generations",
                 str(args.generations), "--seed", str(seed), "--out", run_dir, "--no-progress"]
        if args.sigma is not None:
            flags += ["--sigma", str(args.sigma)]
        if args.physics != "mjx":
            flags += ["--physics", args.physics]
        if args.init is not None:
            flags += ["--init", args.init]
        if args.feedback != "none":
            flags += ["--feedback", args.feedback]
        if args.randomize:
            flags += ["--randomize"]
        if cli.main(flags) != 0:
            return 1
        with open(os.path.join(run_dir, "result.json")) as f:
            r = json.load(f)
        m = r["metrics"]
        rows.append(dict(seed=seed, criterion_rollouts=r.get("criterion_rollouts"),
                         criterion_wall_s=r.get("criterion_wall_s"), rollouts=r["rollouts"],
                         wall_s=r["wall_s"], **{k: m[k] for k in m}))
    header = ["seed", "criterion_rollouts", "criterion_wall_s", "speed_mps", "fell",
              "step_frequency_hz", "wall_s"]
    if args.env.startswith("walker"):  # the gait-quality measures the criterion reads
        header[-1:-1] = ["alternation", "step_length_left_m", "step_length_right_m",
                         "limit_fraction_max", "targets_outside_fraction", "pitch_rms_rad",
                         "walks_pushed_fraction"]
    print(" | ".join(header))
    for row in rows:
        print(" | ".join("-" if row.get(k) is None else
                         (f"{row[k]:.3g}" if isinstance(row[k], float) else str(row[k]))
                         for k in header))
    hits = [r["criterion_rollouts"] for r in rows if r["criterion_rollouts"] is not None]
    summary = dict(env=args.env, physics=args.physics, feedback=args.feedback,
                   randomize=args.randomize, popsize=args.popsize,
                   generations=args.generations,
                   seeds=args.seeds, met=len(hits), rows=rows,
                   mean_criterion_rollouts=sum(hits) / len(hits) if hits else None)
    with open(os.path.join(out, "summary.json"), "w") as f:
        json.dump(summary, f, indent=2)
    print(f"criterion met in {len(hits)}/{args.seeds} seeds; wrote {out}/summary.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
