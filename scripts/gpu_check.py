"""The GPU check: MJX episode throughput and training to the criterion on one
accelerator, beside the native backend of the same machine's CPUs, in one short run.

    python scripts/gpu_check.py --out gpu_check.json            # on a GPU, within --budget (420 s)
    python scripts/gpu_check.py --tiny --out gpu_check.json     # the same steps, tiny sizes

It measures, in this order, and writes JSON (``device`` names the card):

1. ``throughput``: each robot's MJX population cost (the training task's: DMP targets,
   physics, metrics and cost of ``--seconds`` episodes) for the walker, the quadruped
   (trot) and the dog, at populations 1,024, 8,192 and 32,768. Each population is vmapped
   whole (``batch_size`` None: one program over the population) and, at the smallest
   size, also in the task's own chunks of 32 (``lax.map``), as the training command runs
   it. Physics steps per second, best of ``--repeats`` after a first call (reported:
   tracing and compiling).
2. ``training``: ``jaxdmp-train --physics mjx --stop-on criterion`` for the walker and
   the quadruped at populations 256 and 4,096, with each run's rollouts and seconds to
   the criterion (or None), generations and wall time.
3. ``native``: the same population costs on the native backend (C MuJoCo's rollout on
   every core) at population 256, for the ratio ``mjx_over_native`` of each robot (MJX's
   best steps/s over the native backend's).

Each part has its share of ``--budget`` (throughput up to 45% of it, training up to
85%, native the rest): a row that would start past its part's share is skipped, and a
training run still going then is stopped, each recorded as such, so that the run ends
in time on a slower card (every population size is a compile of its own).

``--tiny`` runs every part with populations of 8 (no chunked rows), 0.05 s episodes and
one generation of 16 (the README command's population), and ``--robots`` picks the
robots (the tests run ``--tiny --robots walker`` on a CPU).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import tempfile
import time

import bench_rollouts  # this folder's population benchmark: the same population and timing
import jax
from jaxdmp_envs import quadruped, walker
from jaxdmp_envs import task as gait_tasks
from jaxdmp_envs.robot import Robot

from jaxdmp import es

ROBOTS = ("walker", "quadruped", "dog")
TRAINED = ("walker", "quadruped")  # the robots whose training part runs
# each part ends at this fraction of --budget (a row that would start later is skipped,
# a training run still going then is stopped); the native part takes the rest
THROUGHPUT_END, TRAINING_END = 0.45, 0.85


def robots(names) -> list[tuple[str, Robot, dict]]:
    """(name, description, task options) of each robot of ``names`` (:data:`ROBOTS`)."""
    known = {"walker": lambda: (walker.ROBOT, {}), "quadruped": lambda: (quadruped.ROBOT, {}),
             "dog": lambda: (Robot.from_mjcf(gait_tasks.DOG_XML), {"tuned": True})}
    return [(name, *known[name]()) for name in names]


def cost_rows(name: str, task, env, seconds: float, pops, chunked_pops, repeats: int,
              backend: str, over_budget) -> list[dict]:
    """One row per population size (and chunking) of ``task``'s population cost, whose
    episodes are ``seconds`` long on ``env`` (its control step and physics steps)."""
    key = jax.random.key(0)
    n_phys = round(seconds / env.dt) * env.n_frames
    rows = []
    variants = [(pop, None) for pop in pops] + [(pop, task.cost.batch_size)
                                                for pop in chunked_pops]
    for pop, chunk in variants:
        row = dict(env=name, backend=backend, popsize=pop, batch_size=chunk)
        if over_budget():
            rows.append(dict(row, skipped="over the time budget"))
            continue
        cost = task.cost if backend == "native" else dataclasses.replace(task.cost,
                                                                          batch_size=chunk)
        fn = jax.jit(lambda w, c=cost: es.evaluate(c, w, key))
        w = bench_rollouts.population(task.x0, pop)
        t0 = time.perf_counter()
        jax.block_until_ready(fn(w))
        first = time.perf_counter() - t0
        t = bench_rollouts.best_of(repeats, fn, w)
        steps = pop * n_phys
        rows.append(dict(row, physics_steps_per_episode=n_phys, seconds=t,
                         steps_per_s=steps / t, first_call_s=first))
        print(f"{name:9s} {backend:6s} pop {pop:6d} chunk {chunk or 'all':>4} | "
              f"{steps / t:12.0f} steps/s | {t:.3f} s | first call {first:.1f} s", flush=True)
    return rows


def train_row(env: str, popsize: int, generations: int, over_budget, left) -> dict:
    """``jaxdmp-train --env ENV --physics mjx --stop-on criterion`` at ``popsize``, stopped
    after ``left()`` seconds (the part's budget)."""
    row = dict(env=env, popsize=popsize, generations_max=generations)
    if over_budget():
        return dict(row, skipped="over the time budget")
    with tempfile.TemporaryDirectory() as out:
        cmd = [sys.executable, "-m", "jaxdmp.cli", "--env", env, "--physics", "mjx",
               "--popsize", str(popsize), "--generations", str(generations), "--stop-on",
               "criterion", "--seed", "0", "--no-progress", "--video", "none", "--out", out]
        t0 = time.perf_counter()
        try:
            done = subprocess.run(cmd, capture_output=True, text=True, timeout=left())
        except subprocess.TimeoutExpired:
            return dict(row, skipped="stopped at the time budget",
                        wall_s=time.perf_counter() - t0)
        wall = time.perf_counter() - t0
        if done.returncode != 0:
            return dict(row, error=done.stderr.strip().splitlines()[-1:], wall_s=wall)
        with open(os.path.join(out, "result.json")) as f:
            r = json.load(f)
    row.update(generations=r["generations"], criterion_rollouts=r.get("criterion_rollouts"),
               criterion_wall_s=r.get("criterion_wall_s"), training_wall_s=r["wall_s"],
               first_generation_s=r["startup"]["first_generation_s"], wall_s=wall)
    print(f"train {env:9s} pop {popsize:5d} | criterion after {row['criterion_rollouts']} "
          f"rollouts, {row['criterion_wall_s']} s | {row['generations']} generations, "
          f"{wall:.0f} s in all", flush=True)
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="gpu_check.json")
    ap.add_argument("--tiny", action="store_true",
                    help="populations of 8, 0.05 s episodes, one generation of 16 (a CPU test)")
    ap.add_argument("--seconds", type=float, default=2.0, help="episode length, s")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--robots", nargs="+", default=list(ROBOTS), choices=ROBOTS)
    ap.add_argument("--budget", type=float, default=420.0,
                    help="skip the parts that would start after this many seconds")
    args = ap.parse_args(argv)
    t_start = time.perf_counter()

    def until(fraction: float):  # a part's budget: it ends at this fraction of --budget
        return lambda: time.perf_counter() - t_start > fraction * args.budget

    def left(fraction: float):
        return lambda: max(10.0, fraction * args.budget - (time.perf_counter() - t_start))

    if args.tiny:
        # training at the README command's population, whose programs it has cached
        pops, chunked, train_pops, generations, seconds, native_pop = [8], [], [16], 1, 0.05, 8
    else:
        pops, chunked, train_pops, generations, seconds, native_pop = (
            [1024, 8192, 32768], [1024], [256, 4096], 100, args.seconds, 256)
    dev = jax.devices()[0]
    out = dict(device=getattr(dev, "device_kind", str(dev)), platform=dev.platform,
               jax=jax.__version__, seconds=seconds, throughput=[], training=[], native=[])
    print(f"{out['platform']}: {out['device']}", flush=True)
    described = robots(args.robots)
    for name, robot, options in described:
        task = gait_tasks.gait_task(robot, physics="mjx", t_max=seconds, **options)
        env = gait_tasks.plan_of(robot, t_max=seconds, **options).env
        out["throughput"] += cost_rows(name, task, env, seconds, pops, chunked, args.repeats,
                                       "mjx", until(THROUGHPUT_END))
    for env in (name for name in args.robots if name in TRAINED):
        for pop in train_pops:
            out["training"].append(train_row(env, pop, generations, until(TRAINING_END),
                                             left(TRAINING_END)))
    with jax.default_device(jax.devices("cpu")[0]):
        for name, robot, options in described:
            task = gait_tasks.gait_task(robot, physics="native", t_max=seconds, **options)
            env = gait_tasks.plan_of(robot, t_max=seconds, **options).env
            out["native"] += cost_rows(name, task, env, seconds, [native_pop], [],
                                       args.repeats, "native", until(1.0))
    ratios = {}
    for name, _, _ in described:
        mjx_best = max((r["steps_per_s"] for r in out["throughput"]
                        if r["env"] == name and "steps_per_s" in r), default=None)
        nat = next((r["steps_per_s"] for r in out["native"]
                    if r["env"] == name and "steps_per_s" in r), None)
        ratios[name] = None if mjx_best is None or nat is None else mjx_best / nat
    out["mjx_over_native"] = ratios
    out["wall_s"] = time.perf_counter() - t_start
    with open(args.out, "w") as f:
        json.dump(out, f, indent=1)
    print("MJX's best steps/s over the native backend's: "
          + ", ".join(f"{k} {v:.2f}" if v is not None else f"{k} -" for k, v in ratios.items()))
    print(f"{out['wall_s']:.0f} s in all; wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
