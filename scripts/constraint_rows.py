"""Which of MJX's constraint rows ever bind, and what the rows that never do cost.

    python scripts/constraint_rows.py --out constraint_rows.json

MJX solves every constraint row a model can have at every step (each contact pair's
rows, each limited joint's), bound or not; C MuJoCo only those that are active. For
each robot this runs C MuJoCo episodes (the tuned model) of a CMA-ES-like population
(the initial gait plus noise of the task's sigma, 40 candidates) and of the trained
gaits found under ``--trained`` (``best_params.npz`` of the 5-seed runs), stopping each
at its fall, and counts the fraction of physics steps in which each constraint
(contact pair or joint limit) has a non-zero force. It then times a batch of MJX
steps (population ``--batch``) with every row, and without the joint-limit rows that
never bound (the rows a model without those limits has), alternating the two
``--repeats`` times. It prints a table and writes JSON.
"""

from __future__ import annotations

if __name__ == "__main__":  # before anything starts JAX's backends, as jaxdmp-train does
    from jaxdmp.cpu import accelerate_cpu

    accelerate_cpu()

import argparse
import glob
import json
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from jaxdmp_envs import common, quadruped, walker
from mujoco import mjx


def setup(robot: str):
    if robot == "walker":
        env, cfg = walker.Walker(), walker.GaitConfig()
        x0, sigma = jnp.asarray(walker.hand_tuned_weights()), 0.2

        def targets(w):
            return walker.gait_targets(w, cfg.n_steps, cfg.dt)
    else:
        env, cfg, g = quadruped.Quadruped(), quadruped.GaitConfig(), quadruped.gait("trot")
        task = quadruped.make_task(physics="native")
        x0, sigma = task.x0, task.sigma

        def targets(w):
            return quadruped.gait_targets(g, w, cfg.n_steps, cfg.dt)
    return env, x0, sigma, targets


def binding(env, population_targets) -> tuple[dict, int]:
    """Fraction of physics steps with a non-zero force, per constraint."""
    m = env.mj_model
    d = mujoco.MjData(m)
    count, steps = {}, 0
    for q in population_targets:
        mujoco.mj_resetData(m, d)
        d.qpos[:] = np.asarray(env.initial_qpos(jnp.asarray(q[0])))
        mujoco.mj_forward(m, d)
        for k in range(1, len(q)):
            d.ctrl[:] = q[k]
            for _ in range(env.n_frames):
                mujoco.mj_step(m, d)
                steps += 1
                active = set()
                for r in np.flatnonzero(np.abs(d.efc_force[:d.nefc]) > 1e-9):
                    kind = mujoco.mjtConstraint(d.efc_type[r]).name
                    i = d.efc_id[r]
                    if "LIMIT" in kind:
                        active.add("limit " + mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, i))
                    else:
                        geoms = sorted(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g)
                                       for g in d.contact[i].geom)
                        active.add("contact " + "/".join(geoms))
                for a in active:
                    count[a] = count.get(a, 0) + 1
            if not np.isfinite(d.qpos).all() or env.fallen(d.qpos, d.sensordata):
                break
    names = ["limit " + mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j)
             for j in range(m.njnt) if m.jnt_limited[j]]
    return {n: count.get(n, 0) / steps for n in sorted(set(names) | set(count))}, steps


def mjx_steps_per_s(model, env, batch: int, n_steps: int = 100) -> tuple[int, callable]:
    mx = mjx.put_model(model)
    d0 = mjx.make_data(mx)
    d0 = d0.replace(qpos=jnp.asarray(env.initial_qpos(jnp.asarray(env.stand))),
                    ctrl=jnp.asarray(env.stand))
    ds = jax.vmap(lambda _: d0)(jnp.arange(batch))
    run = jax.jit(lambda ds: jax.lax.fori_loop(
        0, n_steps, lambda i, d: jax.vmap(lambda x: mjx.step(mx, x))(d), ds))
    jax.block_until_ready(run(ds))

    def timed():
        t = time.perf_counter()
        jax.block_until_ready(run(ds))
        return batch * n_steps / (time.perf_counter() - t)

    return int(d0._impl.efc_J.shape[0]), timed


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trained", default="runs/{robot}-native-seeds/seed*/best_params.npz")
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", default="constraint_rows.json")
    args = ap.parse_args(argv)
    out = {}
    for robot in ("walker", "quadruped"):
        env, x0, sigma, targets = setup(robot)
        pop = [np.asarray(x0 + sigma * jax.random.normal(jax.random.key(0), (40,) + x0.shape))]
        trained = sorted(glob.glob(args.trained.format(robot=robot)))
        pop += [np.load(f)["params"].reshape((1,) + x0.shape) for f in trained]
        q = np.asarray(jax.jit(jax.vmap(targets))(jnp.asarray(np.concatenate(pop))))
        fractions, steps = binding(env, q)
        never = [n.split()[1] for n, f in fractions.items() if n.startswith("limit") and f == 0]
        lean = common.load_mj_model(env.xml)
        for j in range(lean.njnt):
            if mujoco.mj_id2name(lean, mujoco.mjtObj.mjOBJ_JOINT, j) in never:
                lean.jnt_limited[j] = 0
        rows_all, t_all = mjx_steps_per_s(env.mj_model, env, args.batch)
        rows_lean, t_lean = mjx_steps_per_s(lean, env, args.batch)
        a, b = [], []
        for _ in range(args.repeats):
            a.append(t_all())
            b.append(t_lean())
        out[robot] = dict(episodes=len(q), trained_gaits=len(trained), physics_steps=steps,
                          binding_fraction=fractions, never_binding_limits=never,
                          mjx_rows=rows_all, mjx_rows_without_them=rows_lean,
                          mjx_steps_per_s=float(np.median(a)),
                          mjx_steps_per_s_without_them=float(np.median(b)),
                          speedup=float(np.median(b) / np.median(a)))
        print(f"{robot}: {len(q)} episodes ({len(trained)} trained), {steps} physics steps")
        for n, f in fractions.items():
            print(f"  {n:32s} binds in {100 * f:6.2f}% of the steps")
        print(f"  MJX, batch {args.batch}: {rows_all} rows {np.median(a):8.0f} steps/s; without "
              f"the {len(never)} limits that never bind, {rows_lean} rows {np.median(b):8.0f} "
              f"steps/s ({out[robot]['speedup']:.2f}x)")
    with open(args.out, "w") as f:
        json.dump(out, f, indent=2)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
