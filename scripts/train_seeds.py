"""Train a task over several seeds and tabulate rollouts to its criterion.

    python scripts/train_seeds.py --env walker --seeds 5 --popsize 12 --generations 50 \\
        --physics native --out runs/walker-seeds

Runs ``jaxdmp-train`` once per seed (in this process; the persistent compilation cache
makes every seed after the first start fast), then prints a table and writes
``OUT/summary.json``: per seed, the rollouts and wall time at which the criterion was
first met, which parameters the run reported (its champion, or the task's rule without
one) and their metrics, whether they meet the criterion as the run's ``result.json``
says, whether the saved ``best_params.npz``, evaluated again here by the task's
metrics, meets it (``saved_meets_criterion``), and whether the final CMA-ES mean does.

``--init`` may name each seed's own start: ``{seed}`` in it becomes the seed, so that
``--init runs/walker-seeds/seed{seed}`` goes on from each seed's earlier run.
"""

from __future__ import annotations

import sys

if __name__ == "__main__":  # before anything starts JAX's backends, as jaxdmp-train does
    from jaxdmp.cli import cpu_devices_flag
    from jaxdmp.cpu import accelerate_cpu

    cpu_devices_flag(sys.argv[1:])
    accelerate_cpu()

import argparse  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402

import jax  # noqa: E402

from jaxdmp import cli, tasks  # noqa: E402
from jaxdmp.cli import outputs  # noqa: E402


def init_for(init: str, seed: int) -> str:
    """``--init`` for one seed's run: ``{seed}`` replaced by the seed (the rest as is)."""
    return init.replace("{seed}", str(seed))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="walker")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--popsize", type=int, default=16)
    ap.add_argument("--generations", type=int, default=38)
    ap.add_argument("--sigma", type=float, default=None)
    ap.add_argument("--init", default=None,
                    help="as jaxdmp-train --init; {seed} in it becomes each run's seed")
    ap.add_argument("--physics", default="mjx", choices=("mjx", "native"))
    ap.add_argument("--feedback", default="none", metavar="TERM[,TERM...]",
                    help="as jaxdmp-train --feedback")
    ap.add_argument("--randomize", action="store_true")
    ap.add_argument("--conditions", type=int, default=1, help="as jaxdmp-train --conditions")
    ap.add_argument("--fall-penalty", type=float, default=0.0,
                    help="as jaxdmp-train --fall-penalty")
    ap.add_argument("--speed-cap", type=float, default=None, help="as jaxdmp-train --speed-cap")
    ap.add_argument("--friction-cap", type=float, default=None,
                    help="as jaxdmp-train --friction-cap")
    ap.add_argument("--condition-weights", default=None, metavar="GROUP=W[,...]",
                    help="as jaxdmp-train --condition-weights")
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    out = args.out or os.path.join("runs", f"{args.env}-seeds")
    rows = []
    verify = None  # the saved parameters' metrics and criterion, evaluated here
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        run_dir = os.path.join(out, f"seed{seed}")
        flags = ["--env", args.env, "--popsize", str(args.popsize), "--generations",
                 str(args.generations), "--seed", str(seed), "--out", run_dir, "--no-progress"]
        if args.sigma is not None:
            flags += ["--sigma", str(args.sigma)]
        if args.physics != "mjx":
            flags += ["--physics", args.physics]
        if args.init is not None:
            flags += ["--init", init_for(args.init, seed)]
        if args.feedback != "none":
            flags += ["--feedback", args.feedback]
        if args.randomize:
            flags += ["--randomize"]
        if args.conditions != 1:
            flags += ["--conditions", str(args.conditions)]
        if args.fall_penalty != 0.0:
            flags += ["--fall-penalty", str(args.fall_penalty)]
        if args.speed_cap is not None:
            flags += ["--speed-cap", str(args.speed_cap)]
        if args.friction_cap is not None:
            flags += ["--friction-cap", str(args.friction_cap)]
        if args.condition_weights is not None:
            flags += ["--condition-weights", args.condition_weights]
        if cli.main(flags) != 0:
            return 1
        with open(os.path.join(run_dir, "result.json")) as f:
            r = json.load(f)
        m = r["metrics"]
        row = dict(seed=seed, criterion_rollouts=r.get("criterion_rollouts"),
                   criterion_wall_s=r.get("criterion_wall_s"), rollouts=r["rollouts"],
                   wall_s=r["wall_s"], reported=r["reported_params"],
                   reported_generation=r["reported_generation"],
                   reported_meets_criterion=r["reported_meets_criterion"],
                   final_mean_meets_criterion=r["final_mean_meets_criterion"],
                   **{k: m[k] for k in m})
        if r["reported_meets_criterion"] is not None:
            verify = verify or saved_check(args)
            row["saved_meets_criterion"] = verify(os.path.join(run_dir, "best_params.npz"))
        rows.append(row)
    header = ["seed", "criterion_rollouts", "criterion_wall_s", "reported",
              "reported_generation", "reported_meets_criterion", "saved_meets_criterion",
              "final_mean_meets_criterion", "speed_mps", "fell", "step_frequency_hz", "wall_s"]
    if args.env.startswith("walker"):  # the gait-quality measures the criterion reads
        header[-1:-1] = ["alternation", "step_length_left_m", "step_length_right_m",
                         "limit_fraction_max", "targets_outside_fraction", "pitch_rms_rad",
                         "walks_pushed_fraction"]
    elif "speed_bl_s" in rows[0]:  # a robot from its file: the generic criterion's measures
        header[-4:-1] = ["speed_mps", "speed_bl_s", "fell", "phase_error_cycles", "tilt_rms_rad",
                         "duty_factor", "steps_per_cycle"]
    print(" | ".join(header))
    for row in rows:
        print(" | ".join("-" if row.get(k) is None else
                         (f"{row[k]:.3g}" if isinstance(row[k], float) else str(row[k]))
                         for k in header))
    hits = [r["criterion_rollouts"] for r in rows if r["criterion_rollouts"] is not None]
    handed = [r for r in rows if r["criterion_rollouts"] is not None]
    summary = dict(env=args.env, physics=args.physics, feedback=args.feedback,
                   randomize=args.randomize, popsize=args.popsize,
                   generations=args.generations,
                   seeds=args.seeds, met=len(hits), rows=rows,
                   mean_criterion_rollouts=sum(hits) / len(hits) if hits else None,
                   saved_meet_criterion=sum(bool(r.get("saved_meets_criterion"))
                                            for r in handed))
    with open(os.path.join(out, "summary.json"), "w") as f:
        json.dump(summary, f, indent=2)
    print(f"criterion met in {len(hits)}/{args.seeds} seeds; the saved parameters of "
          f"{summary['saved_meet_criterion']} of those {len(handed)} meet it; "
          f"wrote {out}/summary.json")
    return 0


def saved_check(args):
    """``check(path) -> bool``: whether the parameters saved at ``path`` (a run's
    ``best_params.npz``) meet the task's criterion, from the task's metrics evaluated
    here (not the training's programs)."""
    kwargs = {k: v for k, v in dict(init=args.init, physics=args.physics,
                                    feedback=args.feedback, randomize=args.randomize,
                                    conditions=args.conditions,
                                    fall_penalty=args.fall_penalty,
                                    speed_cap=args.speed_cap).items()
              if v not in (None, "mjx", "none", False) and not (k == "conditions" and v == 1)
              and not (k == "fall_penalty" and v == 0.0)}
    task = tasks.make(args.env, **kwargs)
    metrics = jax.jit(task.metrics)

    def check(path):
        x = outputs.read_params(path, task.x0)
        return bool(task.criterion(jax.device_get(metrics(x))))

    return check


if __name__ == "__main__":
    sys.exit(main())
