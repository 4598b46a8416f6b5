"""Where an MJX population step spends its time on the CPU: a breakdown by stage.

    python scripts/profile_step.py --env walker --popsize 256 --out profile_step.json

For one environment and population, times (best of ``--repeats``, after compiling)
``--steps`` physics steps of the whole population, vmapped in chunks of 32 as training
does, for:

- ``full``: ``mjx.step`` with the tuned solver (what the episodes run);
- ``solver_1_1``: the same with 1 Newton iteration and 1 line-search step;
- ``no_constraints``: contacts and joint limits disabled (no constraint solve);
- ``kinematics``: the position stage alone (``mjx.fwd_position``: kinematics, CoM,
  inertia factorisation, collision), repeated without integrating;
- ``native``: C MuJoCo ``mujoco.rollout`` with one thread per core, same model.

Each row gives steps/s and microseconds per step and per population member; the JSON
has the rows. The differences between rows attribute the step's time to the collision
and constraint solve, the smooth dynamics and the integrator.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import jax
import jax.numpy as jnp
import mujoco
import mujoco.rollout
import numpy as np
from jaxdmp_envs import quadruped, walker
from mujoco import mjx


def _model(env_name: str, variant: str) -> mujoco.MjModel:
    env = walker.Walker() if env_name == "walker" else quadruped.Quadruped()
    m = env.mj_model
    if variant == "solver_1_1":
        m.opt.iterations, m.opt.ls_iterations = 1, 1
    if variant == "no_constraints":
        m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    return m


def _time(fn, *args, repeats=3):
    jax.block_until_ready(fn(*args))
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return best


def profile(env_name: str, popsize: int, steps: int, repeats: int) -> list[dict]:
    rows = []
    for variant in ("full", "solver_1_1", "no_constraints", "kinematics"):
        m = _model(env_name, "full" if variant == "kinematics" else variant)
        mx = mjx.put_model(m)
        d0 = mjx.make_data(mx)
        qpos = jnp.broadcast_to(jnp.asarray(m.qpos0, jnp.float32), (popsize, m.nq))
        ctrl = jnp.zeros((popsize, m.nu))

        stage = mjx.fwd_position if variant == "kinematics" else mjx.step

        def one(q, u, stage=stage, mx=mx, d0=d0, variant=variant):
            d = d0.replace(qpos=q, ctrl=u)

            def body(d, _):
                if variant == "kinematics":  # move the pose a little, so no step is skipped
                    d = stage(mx, d.replace(qpos=d.qpos + 1e-6))
                    return d.replace(qpos=d.qpos + 1e-9 * jnp.sum(d.xpos)), None
                return stage(mx, d), None

            d, _ = jax.lax.scan(body, d, None, length=steps)
            return d.qpos

        fn = jax.jit(lambda q, u, one=one: jax.lax.map(lambda a: one(*a), (q, u), batch_size=32))
        t = _time(fn, qpos, ctrl, repeats=repeats)
        rows.append(dict(env=env_name, variant=variant, popsize=popsize, steps=steps,
                         steps_per_s=popsize * steps / t, us_per_step=1e6 * t / (popsize * steps)))
    m = _model(env_name, "full")
    threads = os.cpu_count() or 1
    datas = [mujoco.MjData(m) for _ in range(threads)]
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    d = mujoco.MjData(m)
    s0 = np.zeros((popsize, mujoco.mj_stateSize(m, spec)))
    for i in range(popsize):
        mujoco.mj_getState(m, d, s0[i], spec)
    ctrl = np.zeros((popsize, steps, m.nu))
    mujoco.rollout.rollout(m, datas, s0, ctrl)
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        mujoco.rollout.rollout(m, datas, s0, ctrl)
        best = min(best, time.perf_counter() - t0)
    rows.append(dict(env=env_name, variant="native", popsize=popsize, steps=steps,
                     steps_per_s=popsize * steps / best, us_per_step=1e6 * best / (popsize * steps)))
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="walker", choices=["walker", "quadruped"])
    ap.add_argument("--popsize", type=int, default=256)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default="profile_step.json")
    args = ap.parse_args(argv)
    rows = profile(args.env, args.popsize, args.steps, args.repeats)
    full = rows[0]["us_per_step"]
    print(f"{args.env}, population {args.popsize}, {args.steps} steps, one CPU device")
    print("variant          steps/s   us/step   share of full")
    for r in rows:
        print(f"{r['variant']:15s} {r['steps_per_s']:9.0f} {r['us_per_step']:8.2f} "
              f"{r['us_per_step'] / full:8.2f}")
    with open(args.out, "w") as f:
        json.dump(dict(rows=rows), f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
