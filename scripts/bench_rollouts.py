"""Population costs on each physics backend against C MuJoCo's raw rollout.

    python scripts/bench_rollouts.py --out bench_rollouts.json [--startup]
    python scripts/bench_rollouts.py --robot envs/assets/dog.xml --pops 256 --out dog.json
    python scripts/bench_rollouts.py --envs walker quadruped --robot envs/assets/dog.xml --pops 256

For the walker and the quadruped (trot), or a legged robot from its file (``--robot
PATH``, the file's solver options as ``jaxdmp-train --robot`` trains it, and its
``--contacts``; with ``--envs``
too, after them, in the same run), and each population size, the training task's
cost of a whole population (the initial gait plus noise: DMP targets, physics,
metrics and cost, from the same initial states) runs through

- mjx: the episodes under ``jit``, through :func:`jaxdmp.es.evaluate` exactly as
  training evaluates a population: split over every device (one CPU device per core,
  as ``jaxdmp-train`` sets up; ``--no-shard`` for one device) and vmapped in chunks of
  32 (``lax.map``) on each;
- native_full: the native backend as training runs it: the DMP targets of the
  population (jitted), every episode whole in ``mujoco.rollout`` on a persistent pool
  of one thread per core, then the metrics and costs (jitted). The same physics steps
  as raw, so its ratio is the backend's overhead;
- native: the same with ``Native(segment=SEGMENT)``: the episodes in 0.5 s segments,
  stopping those that fell (what stopping saves on this population);
- mjx_lapack (with ``--lapack``): mjx compiled with jaxlib's LAPACK calls for its
  Cholesky factorizations and triangular solves instead of the unrolled small-matrix
  kernels that :mod:`jaxdmp.cpu.lapack` installs (what those kernels gain);
- mjx_library (with ``--library-ops``): mjx compiled with XLA's own lowering of the
  physics step's small dots and sums (YNNPACK library calls) instead of the fused loop
  code that :mod:`jaxdmp.cpu.fused` installs (what that lowering gains);
- mjx_chunk_C (with ``--mjx-chunks C ...``): mjx vmapped in chunks of C episodes
  instead of the task's own (32);

each timed (best of ``--repeats``) after a first call (reported separately), beside
- raw: ``mujoco.rollout`` alone on the same pool size, with the same controls (each
  target held for the environment's 2 physics steps) and initial states, recording
  the state and sensors, on the same tuned model. The mjx rows, native_full
  and raw run in turn, one call of each per round, so that a slow spell of the machine
  weighs on them all.

It prints a table and writes JSON with the rows, ``ratio_vs_native`` (MJX over raw
rollout, steps/s, walker (or, without it, the first robot), population 256) and
``native_backend_ratio`` (native_full over raw rollout, the same), and both for every
robot at population 256 as ``ratio_vs_native_<robot>`` and
``native_backend_ratio_<robot>`` (``ratio_vs_native_quadruped``, ``ratio_vs_native_dog``).
Steps/s count every episode's full length, so a native row that stops at falls shows
what stopping saves on this population. ``--startup`` also times the README's main
command (``jaxdmp-train --env walker --popsize 16 --generations 5``) from its launch to
the end of its first generation, from the end of its last generation to its exit, and
in all, with cold and then warm caches (``startup_cold_s``, ``startup_warm_s``,
``warm_end_s``, ``warm_total_s``).

It runs with the CPU speed-ups on, as ``jaxdmp-train`` does (:func:`jaxdmp.accelerate_cpu`:
small loops, MJX's line search among them, as one kernel each, and the physics step's
fused dots and sums and small-matrix kernels). ``JAXDMP_CPU_SPEEDUPS=off`` times MJX
with XLA's own lowering; ``--lapack`` and ``--library-ops`` add rows without one of
the lowerings each.
"""

from __future__ import annotations

import os
import sys

if __name__ == "__main__":  # one CPU device per core, before JAX starts (as training does)
    from jaxdmp.cli import cpu_devices_flag
    from jaxdmp.cpu import accelerate_cpu
    accelerate_cpu()  # the CPU speed-ups, as jaxdmp-train does

    cpu_devices_flag(sys.argv[1:])

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import functools  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

import jax  # noqa: E402
import mujoco  # noqa: E402
import mujoco.rollout  # noqa: E402
import numpy as np  # noqa: E402
from jaxdmp_envs import common, native, quadruped, walker  # noqa: E402
from jaxdmp_envs import task as gait_tasks  # noqa: E402
from jaxdmp_envs.robot import CONTACTS, Robot  # noqa: E402

from jaxdmp import es  # noqa: E402
from jaxdmp.cpu import fused, lapack  # noqa: E402


def _best_of_each(repeats, *calls):
    """Shortest wall times of ``repeats`` rounds over the ``calls`` (each ``(fn, *args)``),
    run in turn within each round, so that a slow spell of the machine falls on all of
    them alike."""
    best = [float("inf")] * len(calls)
    for _ in range(repeats):
        for i, (fn, *args) in enumerate(calls):
            t0 = time.perf_counter()
            jax.block_until_ready(fn(*args))
            best[i] = min(best[i], time.perf_counter() - t0)
    return best


def best_of(repeats, fn, *args):
    """Shortest wall time of ``repeats`` calls of ``fn(*args)``."""
    return _best_of_each(repeats, (fn, *args))[0]


def population(x0, pop: int) -> jax.Array:
    """The benchmarked population (pop, *x0.shape): the task's initial gait plus noise."""
    return x0 + 0.02 * jax.random.normal(jax.random.key(pop), (pop,) + x0.shape)


def raw_inputs(mj: mujoco.MjModel, p, n_frames: int) -> tuple[np.ndarray, np.ndarray]:
    """``mujoco.rollout``'s inputs for the plans ``p`` (NumPy, leading population axis):
    the initial states (pop, nstate) and the targets held for ``n_frames`` physics steps
    each (pop, n x n_frames, nu), float64."""
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    ctrl = np.repeat(np.asarray(p.targets[:, 1:], np.float64), n_frames, axis=1)
    s0 = np.zeros((ctrl.shape[0], mujoco.mj_stateSize(mj, spec)))
    d = mujoco.MjData(mj)
    for i in range(len(s0)):
        mujoco.mj_resetData(mj, d)
        d.qpos[:], d.qvel[:] = p.qpos0[i], p.qvel0[i]
        mujoco.mj_getState(mj, d, s0[i], spec)
    return s0, ctrl


def _setups(seconds, names, robot_file=None, contacts="file"):
    """(name, make_task(physics) -> Task, env): each robot's task from its description
    (:func:`jaxdmp_envs.task.gait_task`), for the robots ``names``, then the one in
    ``robot_file`` (if any, with ``contacts``, as ``jaxdmp-train --contacts``); only
    those are built."""
    robots = [r for r in (walker.ROBOT, quadruped.ROBOT) if r.name in names]
    if robot_file is not None:
        robots.append(Robot.from_mjcf(robot_file, contacts=contacts))
    return [(r.name, functools.partial(lambda r, physics: gait_tasks.gait_task(
        r, t_max=seconds, physics=physics), r), gait_tasks.plan_of(r, t_max=seconds).env)
        for r in robots]


def bench_env(name, make_task, env, pops, repeats, threads, mesh, seconds, with_lapack=False,
              mjx_chunks=(), with_library=False):
    """Rows (one per population size and backend) for one robot: the task's whole
    population cost (DMP targets, physics, metrics, cost) on each backend, and raw
    ``mujoco.rollout`` of the same controls from the same initial states."""
    n_phys = round(seconds / float(env.dt)) * env.n_frames
    mj = env.mj_model
    key = jax.random.key(0)
    mjx_task, native_task = make_task("mjx"), make_task("native")
    mjx_cost = jax.jit(lambda w: es.evaluate(mjx_task.cost, w, key, mesh))
    stage = native_task.cost.host
    keyed = native_task.cost.keyed
    args = (lambda w: (w, key)) if keyed else (lambda w: (w,))
    axes = (0, None) if keyed else (0,)
    plan = jax.jit(jax.vmap(stage.plan, in_axes=axes))
    finish = jax.jit(jax.vmap(stage.finish, in_axes=axes + (0, 0)))

    def native_full_cost(w, simulate=stage.simulate.full):  # as training: episodes whole
        p = plan(*args(w))
        return finish(*args(w), p, simulate(jax.device_get(p)))

    def native_cost(w):  # in segments, stopping the fallen episodes
        return native_full_cost(w, lambda p: stage.simulate(p, segment=native.SEGMENT))

    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    nstate = mujoco.mj_stateSize(mj, spec)
    pool = mujoco.rollout.Rollout(nthread=threads)
    datas = [mujoco.MjData(mj) for _ in range(threads)]
    rows = []
    for pop in pops:
        w = population(mjx_task.x0, pop)
        t0 = time.perf_counter()
        jax.block_until_ready(mjx_cost(w))
        # (row name, population cost, first call's seconds) of each MJX variant
        mjx_rows = [("mjx", mjx_cost, time.perf_counter() - t0)]
        variants = [("mjx_lapack", lapack.small_kernels(False))] if with_lapack else []
        variants += [("mjx_library", fused.library_ops())] if with_library else []
        for row, lowering in variants:  # the same program with another lowering
            t0 = time.perf_counter()
            with lowering:
                fn = jax.jit(lambda w: es.evaluate(mjx_task.cost, w, key,
                                                         mesh)).lower(w).compile()
            jax.block_until_ready(fn(w))
            mjx_rows.append((row, fn, time.perf_counter() - t0))
        for c in mjx_chunks:
            if c == mjx_task.cost.batch_size:
                continue
            cost_c = dataclasses.replace(mjx_task.cost, batch_size=c)
            fn = jax.jit(lambda w, f=cost_c: es.evaluate(f, w, key, mesh))
            t0 = time.perf_counter()
            jax.block_until_ready(fn(w))
            mjx_rows.append((f"mjx_chunk_{c}", fn, time.perf_counter() - t0))
        t0 = time.perf_counter()
        jax.block_until_ready(native_cost(w))
        compile_native = time.perf_counter() - t0
        t_native = best_of(repeats, native_cost, w)
        # where native_full's time goes: the DMP targets (JAX), C MuJoCo, the metrics (JAX)
        plans = jax.device_get(plan(*args(w)))
        episodes = stage.simulate.full(plans)
        stages = dict(plan_s=best_of(repeats, lambda a: jax.device_get(plan(*a)), args(w)),
                      simulate_s=best_of(repeats, stage.simulate.full, plans),
                      finish_s=best_of(repeats, finish, *args(w), plans, episodes))
        # raw: the same initial states and targets, each held for n_frames steps
        s0, ctrl = raw_inputs(mj, plans, env.n_frames)
        state_out = np.empty((pop, n_phys, nstate))
        sens_out = np.empty((pop, n_phys, mj.nsensordata))
        def raw(s0, ctrl, state_out, sens_out):
            pool.rollout(mj, datas, s0, ctrl, state=state_out, sensordata=sens_out)

        raw(s0, ctrl, state_out, sens_out)  # warm-up
        # the backends and the raw rollout in turn: native_full's ratio is its overhead
        *t_mjx, t_full, t_raw = _best_of_each(repeats, *[(fn, w) for _, fn, _ in mjx_rows],
                                              (native_full_cost, w),
                                              (raw, s0, ctrl, state_out, sens_out))
        timed = [(row, t, c) for (row, _, c), t in zip(mjx_rows, t_mjx, strict=True)]
        timed += [("native_full", t_full, 0.0), ("native", t_native, compile_native)]
        for backend, t, c in timed:
            rows.append(dict(env=name, popsize=pop, backend=backend, physics_steps=n_phys,
                             steps_per_s=pop * n_phys / t,
                             episodes_per_s=pop / t * (seconds / 10.0),
                             raw_steps_per_s=pop * n_phys / t_raw,
                             ratio=t_raw / t, compile_s=c))
            r = rows[-1]
            if backend == "native_full":
                r.update(stages, raw_s=t_raw, total_s=t)
            print(f"{name:9s} {pop:5d} {backend:11s} | {r['steps_per_s']:9.0f} steps/s "
                  f"({r['episodes_per_s']:6.1f} 10-s episodes/s) | raw rollout "
                  f"{r['raw_steps_per_s']:9.0f} steps/s | ratio {r['ratio']:.2f} | "
                  f"first call {c:.1f} s", flush=True)
            if backend == "native_full":
                print(f"{'':27s}native_full {t:.3f} s = DMP targets {stages['plan_s']:.3f} s + "
                      f"C MuJoCo {stages['simulate_s']:.3f} s + metrics "
                      f"{stages['finish_s']:.3f} s (raw rollout {t_raw:.3f} s)", flush=True)
    pool.close()
    return rows


def startup_times(env="walker", popsize=16, warm_runs=5, generations=5) -> dict:
    """Seconds from launching ``jaxdmp-train --env ENV --popsize POPSIZE --generations
    GENERATIONS`` (the README's main command) to the end of its first generation, with
    fresh (cold) caches, then ``warm_runs`` times with the same caches (warm); from the
    end of its last generation to the command's exit (the end of a run: its outputs,
    the video included); and in all."""
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for i, label in enumerate(["cold"] + ["warm"] * warm_runs):
            run = os.path.join(tmp, f"run{i}")
            cmd = [sys.executable, "-m", "jaxdmp.cli", "--env", env, "--popsize", str(popsize),
                   "--generations", str(generations), "--no-progress", "--out", run]
            launch = time.time()
            subprocess.run(cmd, check=True, capture_output=True,
                           env=dict(os.environ, JAXDMP_CACHE_DIR=os.path.join(tmp, "cache")))
            done = time.time()
            with open(os.path.join(run, "result.json")) as f:
                s = json.load(f)["startup"]
            out.setdefault(f"{label}_runs_s", []).append(s["first_generation_end_unix"] - launch)
            out.setdefault(f"{label}_end_runs_s", []).append(done - s["last_generation_end_unix"])
            out.setdefault(f"{label}_total_runs_s", []).append(done - launch)
            out.setdefault(f"{label}_in_main_s", []).append(s["first_generation_s"])
            out[f"{label}_programs"] = s.get("programs")
            print(f"start-up ({env}, {label} caches): "
                  f"{out[f'{label}_runs_s'][-1]:.1f} s from launch to the end of generation 1 "
                  f"({s['first_generation_s']:.1f} s of it in main(); programs "
                  f"{s.get('programs')}), {out[f'{label}_end_runs_s'][-1]:.1f} s from the end "
                  f"of generation {generations} to the exit, "
                  f"{out[f'{label}_total_runs_s'][-1]:.1f} s in all", flush=True)
    out["cold_s"] = out["startup_cold_s"] = out["cold_runs_s"][0]
    out["warm_s"] = out["startup_warm_s"] = float(np.median(out["warm_runs_s"]))
    out["warm_end_s"] = float(np.median(out["warm_end_runs_s"]))
    out["warm_total_s"] = float(np.median(out["warm_total_runs_s"]))
    print(f"start-up: cold {out['cold_s']:.1f} s, warm {out['warm_s']:.1f} s (median of "
          f"{warm_runs}); the end of a warm run {out['warm_end_s']:.1f} s, "
          f"{out['warm_total_s']:.1f} s in all", flush=True)
    return out


def ratio_keys(rows: list[dict], robots: list[str], main_robot: str) -> dict:
    """The JSON's ratios at population 256 (None where that size was not run): MJX's
    (``mjx``) and the native backend's (``native_full``) over the raw rollout, for each
    robot as ``ratio_vs_native_<robot>`` and ``native_backend_ratio_<robot>``, and for
    ``main_robot`` as ``ratio_vs_native`` and ``native_backend_ratio``."""
    def at256(robot, backend):
        r = [r["ratio"] for r in rows
             if r["popsize"] == 256 and r["env"] == robot and r["backend"] == backend]
        return r[0] if r else None

    out = dict(ratio_vs_native=at256(main_robot, "mjx"),
               native_backend_ratio=at256(main_robot, "native_full"))
    for robot in robots:
        out[f"ratio_vs_native_{robot}"] = at256(robot, "mjx")
        out[f"native_backend_ratio_{robot}"] = at256(robot, "native_full")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="bench_rollouts.json")
    ap.add_argument("--pops", type=int, nargs="+", default=[16, 64, 256, 1024])
    ap.add_argument("--envs", nargs="+", default=None, choices=["walker", "quadruped"],
                    help="walker, quadruped (default: both, or none with --robot)")
    ap.add_argument("--robot", default=None, metavar="PATH.xml",
                    help="a legged robot from its MJCF file: instead of the default "
                         "robots, or after those that --envs names")
    ap.add_argument("--contacts", default="file", choices=CONTACTS,
                    help="with --robot: what collides (as jaxdmp-train --contacts)")
    ap.add_argument("--seconds", type=float, default=2.0, help="simulated seconds per episode")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-shard", action="store_true", help="evaluate on one device")
    ap.add_argument("--lapack", action="store_true",
                    help="also time MJX with jaxlib's LAPACK kernels (row mjx_lapack)")
    ap.add_argument("--library-ops", action="store_true",
                    help="also time MJX with XLA's library dots and sums (row mjx_library)")
    ap.add_argument("--mjx-chunks", type=int, nargs="*", default=[],
                    help="also time MJX vmapped in chunks of these sizes (rows mjx_chunk_C)")
    ap.add_argument("--startup", action="store_true", help="also time jaxdmp-train's start-up")
    ap.add_argument("--startup-only", action="store_true", help="only time the start-up")
    args = ap.parse_args(argv)
    if args.envs is None:
        args.envs = [] if args.robot is not None else ["walker", "quadruped"]
    if args.contacts != "file" and args.robot is None:
        ap.error("--contacts is a robot file's choice: give --robot")
    if args.startup_only:
        out = dict(startup=startup_times())
        with open(args.out, "w") as f:
            json.dump(out, f, indent=2)
        print(f"wrote {args.out}")
        return 0
    threads = os.cpu_count() or 1
    mesh = None if args.no_shard or jax.device_count() == 1 else es.population_mesh()
    devices = 1 if mesh is None else mesh.size
    print(f"{jax.devices()[0].platform}: population over {devices} device(s), {threads} native "
          f"threads, {args.seconds} s episodes (5 ms physics steps)")
    rows = []
    for name, make_task, env in _setups(args.seconds, args.envs, args.robot, args.contacts):
        rows += bench_env(name, make_task, env, args.pops, args.repeats, threads, mesh,
                          args.seconds, args.lapack, args.mjx_chunks, args.library_ops)

    robots = list(dict.fromkeys(r["env"] for r in rows))
    main_robot = "walker" if "walker" in robots else robots[0]
    out = dict(rows=rows, threads=threads, devices=devices, platform=jax.devices()[0].platform,
               solver=common.TUNED_OPTIONS, episode_seconds=args.seconds,
               contacts=args.contacts, **ratio_keys(rows, robots, main_robot))
    if args.startup:
        out["startup"] = startup_times()
    with open(args.out, "w") as f:
        json.dump(out, f, indent=2)
    for robot in robots:
        print(f"{robot}, population 256, over raw rollout: MJX "
              f"{out[f'ratio_vs_native_{robot}']}, native backend "
              f"{out[f'native_backend_ratio_{robot}']}")
    print(f"ratio_vs_native ({main_robot}) {out['ratio_vs_native']}; wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
