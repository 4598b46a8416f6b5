"""What the constraint solve does per physics step, in C MuJoCo and in MJX's vmapped step.

    python scripts/solver_work.py --env quadruped --out solver_work.json
    python scripts/solver_work.py --env quadruped --tolerances 1e-8 1e-6   # and a looser one
    python scripts/solver_work.py --robot envs/assets/dog.xml [--tuned]

For one robot's population (the task's initial gait plus noise, each member from its
training episode's start with its own DMP servo targets, as ``bench_rollouts.py`` and
``profile_step.py`` use), and for each solver tolerance (``opt.tolerance``; default the
model's own: the walker's and the quadruped's tuned models have 1e-8), it counts, per
physics step of ``--steps``:

- C MuJoCo (``mj_step``, the tuned model, float64): Newton iterations
  (``solver_niter``), line-search cost evaluations (the iterations' ``neval``), and the
  constraint rows (``nefc``: only the contacts and limits that are there at that step)
  and the active ones (``nactive``), of the robot's one constraint island. Each step
  stops when it has converged.
- MJX (``mjx.step``, float32, vmapped in the training chunks of ``EVAL_BATCH``): each
  member's Newton iterations, and those its chunk runs (the largest of the chunk: under
  ``vmap`` the ``while_loop`` runs until every member has converged). Under ``vmap`` the
  line search runs all its ``ls_iterations`` (a fixed-length ``scan`` of ``cond``, a
  select), each evaluating three points, after two to start: (2 + 3 ls_iterations)
  evaluations per Newton iteration the chunk runs. Its rows are every row the model can
  have, at every step.

MJX's iterations are counted with :func:`counting_solve`, MJX's own ``solve`` whose
result also carries the iteration count (the same source, one dict entry added; its
states are bit for bit ``mjx.step``'s, tested). Then it times ``--steps`` steps of the
population (best of ``--repeats``, in turn): MJX on one CPU device as the episodes lower
it (inside :func:`jaxdmp.cpu.scope`), and ``mujoco.rollout`` with one thread per core,
each at each tolerance, so that ``ratio_estimate`` (cores x C's microseconds over MJX's,
per step and member) says what MJX on one device per core would reach. It prints a
table and writes JSON.
"""

from __future__ import annotations

if __name__ == "__main__":  # before anything starts JAX's backends, as jaxdmp-train does
    from jaxdmp.cpu import accelerate_cpu

    accelerate_cpu()

import argparse
import contextlib
import copy
import functools
import json
import os
import time

import jax
import jax.numpy as jnp
import mujoco
import mujoco.rollout
import numpy as np
import profile_step  # this folder's step profile: the same population and models
from jaxdmp_envs import common
from jaxdmp_envs import task as gait_tasks
from jaxdmp_envs.robot import Robot, RobotFileError
from mujoco import mjx
from mujoco.mjx._src import solver

_RESULT = "'_impl.efc_force': ctx.efc_force,"


def counting_solve():
    """MJX's ``solve`` that also writes its Newton iteration count into the data it
    returns (``d._impl.solver_niter``, which MJX's leaves at 0)."""
    return profile_step.solve_replacing(
        _RESULT, _RESULT + " '_impl.solver_niter': ctx.solver_niter,")


@contextlib.contextmanager
def counted():
    """Trace ``mjx.step`` with :func:`counting_solve` in place of MJX's ``solve``."""
    saved = solver.solve
    solver.solve = counting_solve()
    try:
        yield
    finally:
        solver.solve = saved


def model(robot, tolerance: float | None = None, tuned: bool = False) -> mujoco.MjModel:
    """A copy of the model that ``robot`` ("walker" or "quadruped", or a
    :class:`jaxdmp_envs.robot.Robot`) trains on (the walker's and the quadruped's are
    tuned; a robot file's has its own solver options, or the tuned ones with ``tuned``),
    with solver tolerance ``tolerance`` (None: the model's own)."""
    m = copy.deepcopy(gait_tasks.plan_of(profile_step.robot_of(robot)).env.mj_model)
    if tuned:
        common.tune(m)
    if tolerance is not None:
        m.opt.tolerance = tolerance
    return m


def c_counts(m: mujoco.MjModel, s0: np.ndarray, ctrl: np.ndarray) -> dict:
    """C MuJoCo's solver work per step, mean over the members' steps, from the initial
    states ``s0`` (pop, nstate) under the targets ``ctrl`` (pop, steps, nu)."""
    d = mujoco.MjData(m)
    iters, evals, rows, active = [], [], [], []
    for start, u in zip(s0, ctrl, strict=True):
        mujoco.mj_setState(m, d, start, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        for u_t in u:
            d.ctrl[:] = u_t
            mujoco.mj_step(m, d)
            if d.nisland > 1:  # the stats below are island 0's
                raise ValueError(f"a step with {d.nisland} constraint islands: the counts "
                                 "are those of one robot's single island")
            n = int(d.solver_niter[0])
            iters.append(n)
            evals.append(sum(int(d.solver[i].neval) for i in range(n)))
            rows.append(d.nefc)
            active.append(int(d.solver[n - 1].nactive) if n else 0)
    return dict(newton_iterations=float(np.mean(iters)), line_search_evals=float(np.mean(evals)),
                rows=float(np.mean(rows)), active_rows=float(np.mean(active)))


def mjx_counts(m: mujoco.MjModel, inputs, chunk: int, count: bool = True
               ) -> tuple[dict, np.ndarray]:
    """MJX's solver work per step, and the final qpos (pop, nq), of the population
    ``inputs`` (qpos0, qvel0, ctrl) vmapped in chunks of ``chunk``; ``count=False``
    traces MJX's own ``solve`` (whose counts read 0) instead of :func:`counting_solve`."""
    mx = mjx.put_model(m)
    d0 = mjx.make_data(mx)

    def one(q, qd, u):
        def body(d, u_t):
            d = mjx.step(mx, d.replace(ctrl=u_t))
            return d, d._impl.solver_niter

        d, n = jax.lax.scan(body, d0.replace(qpos=q, qvel=qd), u)
        return d.qpos, n

    def chunked(q, qd, u):  # as training vmaps the population: consecutive chunks
        return jax.lax.map(lambda a: one(*a), (q, qd, u), batch_size=chunk)

    with counted() if count else contextlib.nullcontext():
        qpos, n = jax.jit(chunked)(*(jnp.asarray(a) for a in inputs))
    n = np.asarray(n).reshape((-1, chunk) + n.shape[1:])  # (chunks, chunk, steps)
    ran = n.max(axis=1)  # (chunks, steps): the iterations each chunk's loop ran
    per_iteration = 2 + 3 * m.opt.ls_iterations
    return dict(newton_iterations=float(n.mean()), chunk_iterations=float(ran.mean()),
                line_search_evals=float(ran.mean() * per_iteration),
                rows=int(d0._impl.efc_J.shape[0]), chunk=chunk), np.asarray(qpos)


def timings(models: dict, inputs, s0, ctrl, chunk: int, repeats: int) -> dict:
    """Microseconds per step and member: MJX on one device (as the episodes lower it)
    and ``mujoco.rollout`` with a thread per core, at each tolerance, best of
    ``repeats`` rounds that run every call in turn, for each of ``models`` (tolerance ->
    model)."""
    args = tuple(jnp.asarray(a) for a in inputs)
    threads = os.cpu_count() or 1
    calls = {}
    for tol, m in models.items():
        calls[("mjx", tol)] = functools.partial(
            profile_step._steps_fn(m, False, chunk, "fused"), *args)
        calls[("c", tol)] = functools.partial(
            mujoco.rollout.rollout, m, [mujoco.MjData(m) for _ in range(threads)], s0, ctrl)
    for fn in calls.values():
        jax.block_until_ready(fn())  # compile, warm up
    best = dict.fromkeys(calls, np.inf)
    for _ in range(repeats):
        for k, fn in calls.items():
            t0 = time.perf_counter()
            jax.block_until_ready(fn())
            best[k] = min(best[k], time.perf_counter() - t0)
    n = ctrl.shape[0] * ctrl.shape[1]
    return {k: 1e6 * t / n for k, t in best.items()}


def solver_work(robot, popsize: int, steps: int, tolerances=(None,), repeats: int = 3,
                time_steps: bool = True, tuned: bool = False) -> list[dict]:
    """One row per tolerance (None: the model's own) of :func:`model`'s ``robot`` and
    ``tuned``: C MuJoCo's and MJX's counts (and times, with ``time_steps``)."""
    chunk = min(gait_tasks.EVAL_BATCH, popsize)
    if popsize % chunk:
        raise ValueError(f"the population ({popsize}) must be a multiple of {chunk}")
    models = {}
    for tol in tolerances:
        m = model(robot, tol, tuned)
        models[m.opt.tolerance] = m
    inputs, (s0, ctrl) = profile_step._population(robot, popsize, steps)
    times = timings(models, inputs, s0, ctrl, chunk, repeats) if time_steps else {}
    name = robot if isinstance(robot, str) else robot.name
    rows = []
    for tol, m in models.items():
        mj, _ = mjx_counts(m, inputs, chunk)
        row = dict(env=name, tuned=tuned, popsize=popsize, steps=steps, tolerance=tol,
                   ls_iterations=m.opt.ls_iterations, iterations=m.opt.iterations,
                   c=c_counts(m, s0, ctrl), mjx=mj)
        if times:
            cores = os.cpu_count() or 1
            row.update(mjx_us=times[("mjx", tol)], c_us=times[("c", tol)],
                       ratio_estimate=cores * times[("c", tol)] / times[("mjx", tol)])
        rows.append(row)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="quadruped", choices=["walker", "quadruped"])
    ap.add_argument("--robot", default=None, metavar="PATH.xml",
                    help="a legged robot from its MJCF file, instead of --env (its own "
                         "solver options, as jaxdmp-train --robot trains it)")
    ap.add_argument("--tuned", action="store_true",
                    help="with --robot: the tuned solver options (Newton, 4 iterations, 8 "
                         "line-search steps) instead of the file's")
    ap.add_argument("--popsize", type=int, default=256)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--tolerances", type=float, nargs="+", default=[None],
                    help="solver tolerances (opt.tolerance) to count and time (default the "
                         "model's own; the tuned models' is 1e-8)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-timing", action="store_true", help="count only")
    ap.add_argument("--out", default="solver_work.json")
    args = ap.parse_args(argv)
    if any(t is not None and t <= 0 for t in args.tolerances):
        ap.error(f"--tolerances must be positive; got {args.tolerances}")
    if args.tuned and args.robot is None:
        ap.error("--tuned is a robot file's choice (the built-in robots are tuned): give --robot")
    try:
        robot = args.env if args.robot is None else Robot.from_mjcf(args.robot)
        rows = solver_work(robot, args.popsize, args.steps, args.tolerances, args.repeats,
                           not args.no_timing, args.tuned)
    except (ValueError, RobotFileError) as exc:
        ap.error(str(exc))
    print(f"{rows[0]['env']}{' (tuned)' if args.tuned else ''}, population {args.popsize}, "
          f"{args.steps} steps, {rows[0]['iterations']} iterations of at most "
          f"{rows[0]['ls_iterations']} line-search steps: per physics step")
    print("tolerance | C: Newton its  line-search evals  rows (active) | MJX: its per member"
          "  its the chunk runs  line-search evals  rows"
          + ("" if args.no_timing else " | MJX us  C us  ratio estimate"))
    for r in rows:
        c, mj = r["c"], r["mjx"]
        timed = (f" | {r['mjx_us']:6.2f} {r['c_us']:5.2f} {r['ratio_estimate']:5.2f}"
                 if "mjx_us" in r else "")
        print(f"{r['tolerance']:9.0e} | {c['newton_iterations']:13.2f} "
              f"{c['line_search_evals']:18.2f} {c['rows']:5.1f} ({c['active_rows']:.1f}) | "
              f"{mj['newton_iterations']:19.2f} {mj['chunk_iterations']:19.2f} "
              f"{mj['line_search_evals']:18.1f} {mj['rows']:5d}{timed}")
    with open(args.out, "w") as f:
        json.dump(dict(rows=rows), f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
