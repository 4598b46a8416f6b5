"""Population rollouts: the project's batched MJX episodes against C MuJoCo's rollout.

    python scripts/bench_rollouts.py --out bench_rollouts.json

For the walker and each population size, the same DMP control sequences (the
hand-tuned gait plus noise, held for the environment's 2 physics steps per control
step) from the same initial states run through

- ours: ``jaxdmp_envs.common.run_episode`` under ``jit`` and vmapped in chunks of
  ``walker.EVAL_BATCH`` (``lax.map``), as training evaluates a population (MJX, tuned
  solver), timed after a warm-up call (compile time is reported separately), and
- native: ``mujoco.rollout.rollout`` with one thread per core, on the same tuned model.

It prints a table and writes JSON with the rows and ``ratio_vs_native`` (ours over
native steps/s, walker, population 256).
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
from jaxdmp_envs import common, walker


def _best_of(repeats, fn, *args, **kwargs):
    """Shortest wall time of ``repeats`` calls of ``fn(*args, **kwargs)``."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args, **kwargs))
        times.append(time.perf_counter() - t0)
    return min(times)


def bench_walker(pops, seconds, repeats, threads):
    env = walker.Walker()
    cfg = walker.GaitConfig(t_max=seconds)
    n_phys = cfg.n_steps * env._n_frames
    mj = env.mj_model
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    nstate = mujoco.mj_stateSize(mj, spec)
    datas = [mujoco.MjData(mj) for _ in range(threads)]
    rows = []

    def episode(w):  # final state, targets, initial state
        rec, q = walker.episode(env, w, cfg)
        return rec.qpos[-1], q, rec.qpos[0]

    ours = jax.jit(lambda w: jax.lax.map(episode, w, batch_size=walker.EVAL_BATCH))
    for pop in pops:
        w = jnp.asarray(walker.hand_tuned_weights()) + 0.05 * jax.random.normal(
            jax.random.key(pop), (pop, 4, walker.GAIT_DMP.n_basis))
        t0 = time.perf_counter()
        _, q, qpos0 = jax.block_until_ready(ours(w))
        compile_s = time.perf_counter() - t0
        t_ours = _best_of(repeats, ours, w)
        # native: same initial states and the same targets, each held for n_frames steps
        q = np.asarray(q, np.float64)
        ctrl = np.repeat(q[:, 1:], env._n_frames, axis=1)
        s0 = np.zeros((pop, nstate))
        d = mujoco.MjData(mj)
        for i in range(pop):
            mujoco.mj_resetData(mj, d)
            d.qpos[:] = np.asarray(qpos0[i], np.float64)
            d.ctrl[:] = q[i, 0]
            mujoco.mj_forward(mj, d)
            mujoco.mj_getState(mj, d, s0[i], spec)
        state_out = np.empty((pop, n_phys, nstate))
        mujoco.rollout.rollout(mj, datas, s0, ctrl, state=state_out)  # warm-up
        t_nat = _best_of(repeats, mujoco.rollout.rollout, mj, datas, s0, ctrl, state=state_out)
        rows.append(dict(env="walker", popsize=pop, physics_steps=n_phys,
                         ours_steps_per_s=pop * n_phys / t_ours,
                         ours_episodes_per_s=pop / t_ours * (cfg.t_max / 10.0),
                         native_steps_per_s=pop * n_phys / t_nat,
                         native_episodes_per_s=pop / t_nat * (cfg.t_max / 10.0),
                         ratio=t_nat / t_ours, ours_compile_s=compile_s))
        r = rows[-1]
        print(f"walker {pop:5d} | ours {r['ours_steps_per_s']:10.0f} steps/s "
              f"({r['ours_episodes_per_s']:7.1f} 10-s episodes/s) | native "
              f"{r['native_steps_per_s']:10.0f} steps/s | ratio {r['ratio']:.2f} | "
              f"compile {compile_s:.1f} s", flush=True)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="bench_rollouts.json")
    ap.add_argument("--pops", type=int, nargs="+", default=[16, 64, 256, 1024])
    ap.add_argument("--seconds", type=float, default=2.0, help="simulated seconds per episode")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    threads = os.cpu_count() or 1
    print(f"{jax.devices()[0].platform} x{jax.device_count()}, {threads} native threads, "
          f"{args.seconds} s episodes (5 ms physics steps)")
    rows = bench_walker(args.pops, args.seconds, args.repeats, threads)
    at256 = [r["ratio"] for r in rows if r["popsize"] == 256]
    out = dict(rows=rows, threads=threads, devices=jax.device_count(),
               solver=common.TUNED_OPTIONS, episode_seconds=args.seconds,
               ratio_vs_native=at256[0] if at256 else None)
    with open(args.out, "w") as f:
        json.dump(out, f, indent=2)
    print(f"ratio_vs_native (walker, population 256): {out['ratio_vs_native']}; wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
