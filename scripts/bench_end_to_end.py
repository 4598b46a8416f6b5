"""End to end: training to the criterion on each physics backend, against C MuJoCo from Python.

    python scripts/bench_end_to_end.py --seeds 3 --out bench_end_to_end.json
    python scripts/bench_end_to_end.py --robot envs/assets/dog.xml --seeds 3 --out dog.json

For each robot (the walker: lambda = 12, sigma = 0.1; the quadruped's trot:
lambda = 14, sigma = 0.05; a robot from its file, ``--robot PATH``: lambda = 16,
sigma = 0.1) and each seed, the same training (evosax CMA-ES with the
same constants, the same DMP gait, cost, starts and criterion) runs

- native: ``jaxdmp-train --physics native`` in this process (the DMP targets and
  the metrics in JAX, the episodes in ``mujoco.rollout`` on one thread per core);
- mjx: ``jaxdmp-train`` (MJX, the population split over the CPU's devices);
- sequential: what users of DMP libraries do today. Each generation asks evosax for
  a population, then runs its episodes one after another in C MuJoCo from Python
  (``mj_step``, the same tuned model, float64, stopping an episode at a fall), and
  computes the same metrics, cost and criterion with the same JAX functions.

The time of a run is the wall time from its start (the training command's ``main``
or the loop's set-up) to the end of the generation that first meets the criterion.
``--repeats N`` runs each seed's backends in turn N times and keeps each backend's
fastest run: on a shared virtual machine the same run can take twice as long a few
minutes later.
It prints a table and writes JSON with the rows and, per robot and backend, the
sequential loop's time over ours (mean over the seeds that met the criterion in
both). ``speedup_vs_sequential_c`` is the native backend's on the walker;
``speedup_vs_sequential_c_mjx`` MJX's.
"""

from __future__ import annotations

import sys

if __name__ == "__main__":
    from jaxdmp.cli import cpu_devices_flag
    from jaxdmp.cpu import accelerate_cpu
    accelerate_cpu()  # the CPU speed-ups, as jaxdmp-train does

    cpu_devices_flag(sys.argv[1:])
    import jaxdmp_envs  # noqa: F401  (the video's OpenGL backend, before mujoco loads)

import argparse  # noqa: E402
import csv  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from jaxdmp_envs import common, quadruped, walker  # noqa: E402
from jaxdmp_envs import task as gait_tasks  # noqa: E402
from jaxdmp_envs.robot import Robot  # noqa: E402

from jaxdmp import cli, es  # noqa: E402

SETTINGS = {  # env -> (popsize, sigma, generations): the 5-seed tables' budgets
    "walker": (12, 0.1, 50),
    "quadruped": (14, 0.05, 60),
    "robot": (16, 0.1, 62),  # --robot PATH
}
BACKENDS = ("native", "mjx", "sequential")


def sequential_episode(env, n_frames: int):
    """``episode(qpos0, qvel0, targets) -> Episode``: one episode in C MuJoCo, one
    ``mj_step`` at a time from Python, recording what :func:`common.run_episode` does
    (qpos and the sensors at every control instant) and stopping at a fall."""
    m = env.mj_model
    d = mujoco.MjData(m)

    def episode(qpos0, qvel0, targets):
        n = targets.shape[0]
        qpos = np.zeros((n, m.nq))
        sens = np.zeros((n, m.nsensordata))
        ok = np.ones(n, bool)
        mujoco.mj_resetData(m, d)
        d.qpos[:], d.qvel[:], d.ctrl[:] = qpos0, qvel0, targets[0]
        mujoco.mj_forward(m, d)
        for k in range(n):
            if k:
                d.ctrl[:] = targets[k]
                for _ in range(n_frames):
                    mujoco.mj_step(m, d)
            qpos[k], sens[k] = d.qpos, d.sensordata
            ok[k] = bool(np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel)))
            if not ok[k] or env.fallen(d.qpos, d.sensordata):  # the rest does not count
                qpos[k + 1:], sens[k + 1:], ok[k + 1:] = qpos[k], sens[k], ok[k]
                break
        return common.Episode(qpos.astype(np.float32), sens.astype(np.float32), ok)

    return episode


def sequential_task(name: str, robot_file: str | None = None):
    """(x0, cost(w, vx), criterion(w)): the task's cost and criterion over
    :func:`sequential_episode`, from the robot's own plan (its JAX targets, cost and
    metrics, :func:`jaxdmp_envs.task.plan_of`); ``name`` "robot": the robot in
    ``robot_file`` (the file's solver options, as ``--robot``)."""
    if name == "robot":
        robot = Robot.from_mjcf(robot_file)
    else:
        robot = walker.ROBOT if name == "walker" else quadruped.ROBOT
    p = gait_tasks.plan_of(robot, t_max=10.0)
    env, x0 = p.env, p.x0
    targets = jax.jit(p.targets)

    def score(ep, q):
        j, m = p.score(env.record(ep), q)
        return j, p.ok(m)

    score = jax.jit(score)
    reset = jax.jit(lambda q, v: (env.initial_qpos(q), env.initial_qvel(v)))
    run = sequential_episode(env, env.n_frames)

    def evaluate(w, vx=0.0):
        q = targets(jnp.asarray(w, jnp.float32))
        qpos0, qvel0 = jax.device_get(reset(q[0], vx))
        ep = run(np.float64(qpos0), np.float64(qvel0), np.asarray(q, np.float64))
        j, ok = score(ep, q)
        return float(j), bool(ok)

    def criterion(w):
        if not evaluate(w)[1]:
            return False
        return all(evaluate(w, v)[1] for v in np.linspace(-robot.push, robot.push, 4)
                   ) if robot.push > 0 else True

    return x0, evaluate, criterion


def sequential_run(name, seed, popsize, generations, sigma, robot_file=None):
    """CMA-ES (evosax, the training command's constants and keys) with sequential C
    MuJoCo episodes; the walker's starts are pushed as in training."""
    t0 = time.perf_counter()
    x0, evaluate, criterion = sequential_task(name, robot_file)
    x0 = jnp.asarray(x0)
    opt = es.cma_es(x0, sigma=sigma, popsize=popsize)
    key = jax.random.key(seed)
    state = es.init(opt, x0, key)
    ask = jax.jit(lambda k, s: opt.es.ask(k, s, opt.params))
    tell = jax.jit(lambda k, p, f, s: opt.es.tell(k, p, f, s, opt.params)[0])
    for g in range(generations):
        k = jax.random.fold_in(key, g)
        k_ask, k_tell = jax.random.split(k)
        pop, state = ask(k_ask, state)
        vx = 0.0
        if name == "walker":
            vx = walker.PUSH * float(jax.random.uniform(jax.random.fold_in(k, 0x5EED), (),
                                                        minval=-1.0, maxval=1.0))
        costs = jnp.asarray([evaluate(np.asarray(w), vx)[0] for w in np.asarray(pop)])
        best_before = float(state.best_fitness)
        state = tell(k_tell, pop, costs, state)
        if name == "walker":  # the reported parameters: the mean (walker), the best (quadruped)
            w = opt.es.get_mean(state)
        elif float(state.best_fitness) < best_before:
            w = es.unravel(opt)(state.best_solution)
        else:  # the training command checks only a new best
            continue
        if criterion(np.asarray(w)):
            return dict(criterion_rollouts=(g + 1) * popsize,
                        criterion_wall_s=time.perf_counter() - t0)
    return dict(criterion_rollouts=None, criterion_wall_s=None)


def task_flags(name, robot_file=None) -> list[str]:
    """The command's flags that name the task."""
    return ["--robot", robot_file] if name == "robot" else ["--env", name]


def first_generation_wall(history: str) -> float:
    """The first generation's ``wall_s`` (s) from a run's ``history.csv``. Read by column
    name: a generation that was not checked leaves ``criterion_passed`` empty, so the
    rows are not all numbers."""
    with open(history, newline="") as f:
        return float(next(csv.DictReader(f))["wall_s"])


def command_run(name, physics, seed, popsize, generations, sigma, robot_file=None):
    """``jaxdmp-train`` in this process, stopping at the criterion (as the sequential
    loop does); seconds from its start to the criterion."""
    with tempfile.TemporaryDirectory() as tmp:
        flags = [*task_flags(name, robot_file), "--popsize", str(popsize), "--generations",
                 str(generations),
                 "--sigma", str(sigma), "--seed", str(seed), "--out", tmp, "--no-progress",
                 "--physics", physics, "--stop-on", "criterion"]
        cli.main(flags)
        with open(os.path.join(tmp, "result.json")) as f:
            r = json.load(f)
        first_row_wall = first_generation_wall(os.path.join(tmp, "history.csv"))
    if r["criterion_wall_s"] is None:
        return dict(criterion_rollouts=None, criterion_wall_s=None)
    # criterion_wall_s counts from the training loop's start; add the set-up before it
    before_loop = r["startup"]["first_generation_s"] - first_row_wall
    return dict(criterion_rollouts=r["criterion_rollouts"],
                criterion_wall_s=before_loop + r["criterion_wall_s"])


def warm_up(name, physics, popsize, sigma, robot_file=None):
    """One generation, to fill the caches (programs, compiles) as any earlier run would."""
    with tempfile.TemporaryDirectory() as tmp:
        cli.main([*task_flags(name, robot_file), "--popsize", str(popsize), "--generations",
                  "1", "--sigma",
                    str(sigma), "--out", tmp, "--no-progress", "--physics", physics])


def fastest(runs: list[dict]) -> dict:
    """The run with the shortest time to the criterion, and every run's time: the
    repeats of a seed reach it at the same rollout count (same seed, same result), and
    the fastest is the least disturbed by the rest of the machine."""
    counts = {r["criterion_rollouts"] for r in runs}
    assert len(counts) == 1, f"repeats of a seed met the criterion at {counts} rollouts"
    walls = [r["criterion_wall_s"] for r in runs]
    best = None if None in walls else min(walls)
    return dict(criterion_rollouts=runs[0]["criterion_rollouts"], criterion_wall_s=best,
                repeats_wall_s=walls)


def speedup(rows, name, backend):
    both = [r for r in rows if r["env"] == name and r[backend]["criterion_wall_s"]
            and r["sequential"]["criterion_wall_s"]]
    if not both:
        return None
    return float(np.mean([r["sequential"]["criterion_wall_s"] / r[backend]["criterion_wall_s"]
                          for r in both]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--envs", nargs="+", default=["walker", "quadruped"],
                    choices=["walker", "quadruped"])
    ap.add_argument("--robot", default=None, metavar="PATH.xml",
                    help="a legged robot from its MJCF file instead of --envs")
    ap.add_argument("--backends", nargs="+", default=list(BACKENDS), choices=BACKENDS)
    ap.add_argument("--out", default="bench_end_to_end.json")
    ap.add_argument("--repeats", type=int, default=1,
                    help="run each seed's backends in turn this many times; time the fastest")
    ap.add_argument("--no-warm-up", action="store_true",
                    help="time the first seed with whatever the caches hold")
    args = ap.parse_args(argv)
    if args.robot:
        args.envs = ["robot"]
    rows = []
    empty = dict(criterion_rollouts=None, criterion_wall_s=None)
    for name in args.envs:
        popsize, sigma, generations = SETTINGS[name]
        if not args.no_warm_up:
            for physics in ("native", "mjx"):
                if physics in args.backends:
                    warm_up(name, physics, popsize, sigma, args.robot)
        for seed in range(args.seeds):
            row = dict(env=name, seed=seed)
            runs = {b: [] for b in args.backends}
            for _ in range(args.repeats):  # the backends in turn, then again
                for b in args.backends:
                    if b == "sequential":
                        runs[b].append(sequential_run(name, seed, popsize, generations, sigma,
                                                      args.robot))
                    else:
                        runs[b].append(command_run(name, b, seed, popsize, generations, sigma,
                                                   args.robot))
            for b in BACKENDS:
                row[b] = fastest(runs[b]) if b in runs else empty
            rows.append(row)
            print(f"{name} seed {seed} | " + " | ".join(
                f"{b}: {row[b]['criterion_rollouts']} rollouts, "
                f"{row[b]['criterion_wall_s'] and round(row[b]['criterion_wall_s'], 1)} s"
                for b in args.backends), flush=True)
    speedups = {f"{name}_{b}": speedup(rows, name, b) for name in args.envs
                for b in ("native", "mjx") if b in args.backends}
    out = dict(rows=rows, speedups=speedups, devices=jax.device_count(), repeats=args.repeats,
               robot=args.robot,
               threads=os.cpu_count(), settings={k: SETTINGS[k] for k in args.envs},
               speedup_vs_sequential_c=speedups.get("walker_native"),
               speedup_vs_sequential_c_mjx=speedups.get("walker_mjx"))
    with open(args.out, "w") as f:
        json.dump(out, f, indent=2)
    print("sequential C MuJoCo wall time to the criterion / ours (mean over seeds met in "
          "both): " + ", ".join(f"{k} {v and round(v, 2)}" for k, v in speedups.items()))
    print(f"speedup_vs_sequential_c (walker, native): {out['speedup_vs_sequential_c']}; "
          f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
