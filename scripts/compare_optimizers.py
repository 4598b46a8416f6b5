"""Which optimizer learns the DMP tasks with the fewest rollouts: every ``--optimizer``
on every task, with the same budgets and seeds.

    python scripts/compare_optimizers.py --out compare_optimizers.json --plot docs/figures/names.png

For each task (the toy RL task, the walker, the quadruped's trot, the 96-parameter
full quadruped and the via-point task) and each optimizer of
:data:`jaxdmp.es.NAMES`, it trains ``--seeds`` seeds with the task's
population size, step size and rollout budget (those of the tasks' 5-seed tables;
PGPE and OpenAI-ES sample in antithetic pairs, so an odd population gets one more
member and the generations shrink to stay within the budget). Each run reports the
rollouts at which the task's criterion was first met (the toy task, which has none,
counts a cost of at most 6.0: within 11% of its floor), the cost of its reported
parameters at the end, and its wall time. Each run is what ``jaxdmp-train --env TASK
--optimizer NAME --seed S`` with those settings runs (the population split over the
CPU's devices, but for native physics). Programs go through the program cache,
and each task and optimizer first runs one discarded generation, so the wall times
do not include compiling.

It prints a table (per task and optimizer: the seeds that met the criterion, the
median rollouts to it over those seeds, the median final cost and wall time), writes
the rows and the summary as JSON (re-running with the same ``--out`` skips the runs
already there), and plots the learning curves (median best cost so far against
rollouts) when ``--plot`` is given. ``--physics`` picks the robots' backend (native
by default: the fastest on a CPU; the results hold for MJX, which runs the same
physics).
"""

from __future__ import annotations

import sys

if __name__ == "__main__":
    from jaxdmp.cli import cpu_devices_flag
    from jaxdmp.cpu import accelerate_cpu
    accelerate_cpu()  # the CPU speed-ups, as jaxdmp-train does

    cpu_devices_flag(sys.argv[1:])  # one CPU device per core, as the training command

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import time  # noqa: E402

import jax  # noqa: E402
import numpy as np  # noqa: E402

from jaxdmp import es, tasks, training  # noqa: E402
from jaxdmp.cli import outputs, programs  # noqa: E402
from jaxdmp.es import strategies  # noqa: E402

BUDGETS = {  # task -> (popsize, sigma or None for the task's, generations)
    "toy": (12, None, 84),
    "walker": (12, 0.2, 50),
    "quadruped": (14, 0.05, 60),
    "quadruped_full": (14, 0.05, 60),
    "viapoint": (15, None, 40),
}
TOY_CRITERION = 6.0  # the toy task's cost floor is about 5.4 (docs/experiments/toy-rl.md)
ROBOTS = ("walker", "quadruped", "quadruped_full")


def make_task(name: str, physics: str):
    task = tasks.make(name, physics=physics) if name in ROBOTS else tasks.make(name)
    if name == "toy":
        task = dataclasses.replace(task, criterion=lambda m: m["cost"] <= TOY_CRITERION)
    return task


def settings(task_name: str, optimizer: str) -> tuple[int, float | None, int]:
    lam, sigma, generations = BUDGETS[task_name]
    if optimizer in strategies.EVEN_POPSIZE and lam % 2:
        budget = lam * generations
        lam += 1
        generations = budget // lam
    return lam, sigma, generations


def run_one(task, task_name, optimizer, seed, physics, generations=None) -> dict:
    lam, sigma, gens = settings(task_name, optimizer)
    # as the training command: the population split over the devices, but for native
    # physics (its own thread pool)
    native = task_name in ROBOTS and physics == "native"
    mesh = None if native or jax.device_count() == 1 else es.population_mesh()
    keys = dict(env=task_name, physics=physics, optimizer=optimizer, popsize=lam, sigma=sigma,
                devices=1 if mesh is None else mesh.size, script="compare_optimizers")
    cache = programs.ProgramCache(f"{task_name}-{optimizer}",
                                  dict(generation=keys, check=dict(keys, task=task.cache_key)))
    opt = training.optimizer(task, sigma=sigma, popsize=lam, name=optimizer, compiler=cache)
    t0 = time.perf_counter()
    r = training.train(task, generations=generations or gens, key=jax.random.key(seed),
                       opt=opt, compiler=cache, mesh=mesh)
    wall = time.perf_counter() - t0
    final = outputs.task_metrics(task, r.params, cache)
    h = r.history
    return dict(task=task_name, optimizer=optimizer, seed=seed, popsize=lam,
                generations=len(h), rollouts=len(h) * lam,
                criterion_rollouts=r.criterion_rollouts(lam),
                criterion_wall_s=None if r.criterion_generation is None
                else float(h.wall_s[r.criterion_generation - 1]),
                final_cost=final["cost"], wall_s=wall,
                best_so_far=[float(x) for x in h.generation.best_so_far])


def summarize(rows: list[dict]) -> dict:
    out = {}
    for r in rows:
        out.setdefault(r["task"], {}).setdefault(r["optimizer"], []).append(r)
    summary = {}
    for task_name, by_opt in out.items():
        summary[task_name] = {}
        for opt, runs in by_opt.items():
            hits = [r["criterion_rollouts"] for r in runs if r["criterion_rollouts"] is not None]
            summary[task_name][opt] = dict(
                seeds=len(runs), met=len(hits), met_fraction=len(hits) / len(runs),
                median_criterion_rollouts=float(np.median(hits)) if hits else None,
                median_final_cost=float(np.median([r["final_cost"] for r in runs])),
                median_wall_s=float(np.median([r["wall_s"] for r in runs])),
                budget=runs[0]["rollouts"])
    return summary


def table(summary: dict) -> str:
    lines = ["| task | optimizer | met | median rollouts to criterion | median final cost | "
             "median wall time (s) |", "|---|---|---|---|---|---|"]
    for task_name, by_opt in summary.items():
        for opt, s in by_opt.items():
            rollouts = "-" if s["median_criterion_rollouts"] is None else \
                f"{s['median_criterion_rollouts']:.0f}"
            lines.append(f"| {task_name} | {strategies.LABELS[opt]} | {s['met']}/{s['seeds']} | "
                         f"{rollouts} | {s['median_final_cost']:.3f} | {s['median_wall_s']:.1f} |")
    return "\n".join(lines)


def plot(rows: list[dict], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    task_names = list(dict.fromkeys(r["task"] for r in rows))
    fig, axes = plt.subplots(1, len(task_names), figsize=(4 * len(task_names), 3.4),
                             squeeze=False)
    for ax, task_name in zip(axes[0], task_names, strict=True):
        for opt in strategies.NAMES:
            runs = [r for r in rows if r["task"] == task_name and r["optimizer"] == opt]
            if not runs:
                continue
            n = min(len(r["best_so_far"]) for r in runs)
            curve = np.median([r["best_so_far"][:n] for r in runs], axis=0)
            ax.plot(np.arange(1, n + 1) * runs[0]["popsize"], curve, label=strategies.LABELS[opt],
                    lw=1.2)
        ax.set_title(task_name)
        ax.set_xlabel("rollouts")
        if task_name == "toy":
            ax.set_yscale("log")
    axes[0][0].set_ylabel("best cost so far (median of seeds)")
    axes[0][-1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", default=",".join(BUDGETS))
    ap.add_argument("--optimizers", default=",".join(strategies.NAMES))
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--physics", default="native", choices=("native", "mjx"))
    ap.add_argument("--out", default="compare_optimizers.json")
    ap.add_argument("--plot", default=None, help="write the learning curves here (png)")
    args = ap.parse_args(argv)
    task_names = args.tasks.split(",")
    optimizers = args.optimizers.split(",")
    for name in task_names:
        if name not in BUDGETS:
            ap.error(f"unknown task {name!r}; known: {', '.join(BUDGETS)}")
    for name in optimizers:
        if name not in strategies.NAMES:
            ap.error(f"unknown optimizer {name!r}; known: {', '.join(strategies.NAMES)}")
    rows = []
    if os.path.exists(args.out):
        with open(args.out) as f:
            rows = json.load(f)["rows"]
    done = {(r["task"], r["optimizer"], r["seed"]) for r in rows}
    for task_name in task_names:
        task = make_task(task_name, args.physics)
        for opt in optimizers:
            todo = [s for s in range(args.seeds) if (task_name, opt, s) not in done]
            if not todo:
                continue
            run_one(task, task_name, opt, 10_000, args.physics, generations=1)  # compile
            for seed in todo:
                row = run_one(task, task_name, opt, seed, args.physics)
                rows.append(row)
                print(f"{task_name} {opt} seed {seed}: criterion at {row['criterion_rollouts']} "
                      f"rollouts, final cost {row['final_cost']:.4g}, {row['wall_s']:.1f} s",
                      flush=True)
                with open(args.out, "w") as f:
                    json.dump(dict(physics=args.physics, budgets=BUDGETS, rows=rows,
                                   summary=summarize(rows)), f, indent=1)
    summary = summarize(rows)
    with open(args.out, "w") as f:
        json.dump(dict(physics=args.physics, budgets=BUDGETS, rows=rows, summary=summary), f,
                  indent=1)
    print(table(summary))
    if args.plot:
        plot(rows, args.plot)
        print(f"wrote {args.plot}")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
