"""Population rollouts: the project's batched MJX episodes against C MuJoCo's rollout.

    python scripts/bench_rollouts.py --out bench_rollouts.json [--startup]

For the walker and the quadruped (trot) and each population size, the same DMP control
sequences (the initial gait plus noise, held for the environment's 2 physics steps per
control step) from the same initial states run through

- ours: the episodes under ``jit``, through :func:`jaxdmp.optimize.evaluate` exactly as
  training evaluates a population: split over every device (one CPU device per core,
  as ``jaxdmp-train`` sets up; ``--no-shard`` for one device) and vmapped in chunks of
  32 (``lax.map``) on each; timed after a warm-up call (compile time is reported
  separately), and
- native: ``mujoco.rollout.rollout`` with one thread per core, on the same tuned model.

It prints a table and writes JSON with the rows and ``ratio_vs_native`` (ours over
native steps/s, walker, population 256). ``--startup`` also times ``jaxdmp-train``
from its launch to the end of its first generation, with a cold and then a warm
compilation cache.
"""

from __future__ import annotations

import os
import sys

if __name__ == "__main__":  # one CPU device per core, before JAX starts (as training does)
    from jaxdmp.train import cpu_devices_flag

    cpu_devices_flag(sys.argv[1:])

import argparse  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import mujoco.rollout  # noqa: E402
import numpy as np  # noqa: E402
from jaxdmp_envs import common, quadruped, walker  # noqa: E402

from jaxdmp import optimize  # noqa: E402

EVAL_BATCH = 32


def _best_of(repeats, fn, *args, **kwargs):
    """Shortest wall time of ``repeats`` calls of ``fn(*args, **kwargs)``."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args, **kwargs))
        times.append(time.perf_counter() - t0)
    return min(times)


def _setups(seconds):
    """(name, env, episode(w) -> (EpisodeRecord, targets), initial weights)."""
    w_env = walker.Walker()
    w_cfg = walker.GaitConfig(t_max=seconds)
    q_env = quadruped.Quadruped()
    q_cfg = quadruped.GaitConfig(t_max=seconds)
    trot = quadruped.gait("trot")
    return [
        ("walker", w_env, lambda w: walker.episode(w_env, w, w_cfg),
         jnp.asarray(walker.hand_tuned_weights()), w_cfg),
        ("quadruped", q_env, lambda w: quadruped.episode(q_env, trot, w, q_cfg),
         jnp.asarray(quadruped.oscillator_weights(trot)), q_cfg),
    ]


def bench_env(name, env, episode, w0, cfg, pops, repeats, threads, mesh):
    n_phys = cfg.n_steps * env._n_frames
    mj = env.mj_model
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    nstate = mujoco.mj_stateSize(mj, spec)
    datas = [mujoco.MjData(mj) for _ in range(threads)]
    final = optimize.stochastic(lambda w, key: episode(w)[0].qpos[-1], batch_size=EVAL_BATCH)
    ours = jax.jit(lambda w: optimize.evaluate(final, w, jax.random.key(0), mesh))
    setup = jax.jit(jax.vmap(lambda w: (lambda r, q: (q, r.qpos[0]))(*episode(w))))
    rows = []
    for pop in pops:
        w = w0 + 0.02 * jax.random.normal(jax.random.key(pop), (pop,) + w0.shape)
        q, qpos0 = jax.device_get(setup(w))
        t0 = time.perf_counter()
        jax.block_until_ready(ours(w))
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
        rows.append(dict(env=name, popsize=pop, physics_steps=n_phys,
                         ours_steps_per_s=pop * n_phys / t_ours,
                         ours_episodes_per_s=pop / t_ours * (cfg.t_max / 10.0),
                         native_steps_per_s=pop * n_phys / t_nat,
                         native_episodes_per_s=pop / t_nat * (cfg.t_max / 10.0),
                         ratio=t_nat / t_ours, ours_compile_s=compile_s))
        r = rows[-1]
        print(f"{name:9s} {pop:5d} | ours {r['ours_steps_per_s']:9.0f} steps/s "
              f"({r['ours_episodes_per_s']:6.1f} 10-s episodes/s) | native "
              f"{r['native_steps_per_s']:9.0f} steps/s | ratio {r['ratio']:.2f} | "
              f"compile {compile_s:.1f} s", flush=True)
    return rows


def startup_times(env="walker", popsize=16, warm_runs=5) -> dict:
    """Seconds from launching ``jaxdmp-train`` to the end of its first generation, with
    fresh (cold) caches, then ``warm_runs`` times with the same caches (warm)."""
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for i, label in enumerate(["cold"] + ["warm"] * warm_runs):
            run = os.path.join(tmp, f"run{i}")
            cmd = [sys.executable, "-m", "jaxdmp.train", "--env", env, "--popsize", str(popsize),
                   "--generations", "1", "--no-progress", "--out", run]
            launch = time.time()
            subprocess.run(cmd, check=True, capture_output=True,
                           env=dict(os.environ, JAXDMP_CACHE_DIR=os.path.join(tmp, "cache")))
            with open(os.path.join(run, "result.json")) as f:
                s = json.load(f)["startup"]
            out.setdefault(f"{label}_runs_s", []).append(s["first_generation_end_unix"] - launch)
            out.setdefault(f"{label}_in_main_s", []).append(s["first_generation_s"])
            out[f"{label}_programs"] = s.get("programs")
            print(f"start-up ({env}, {label} caches): "
                  f"{out[f'{label}_runs_s'][-1]:.1f} s from launch to the end of generation 1 "
                  f"({s['first_generation_s']:.1f} s of it in main(); programs "
                  f"{s.get('programs')})", flush=True)
    out["cold_s"] = out["cold_runs_s"][0]
    out["warm_s"] = float(np.median(out["warm_runs_s"]))
    print(f"start-up: cold {out['cold_s']:.1f} s, warm {out['warm_s']:.1f} s (median of "
          f"{warm_runs}; target under 5 s)", flush=True)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="bench_rollouts.json")
    ap.add_argument("--pops", type=int, nargs="+", default=[16, 64, 256, 1024])
    ap.add_argument("--envs", nargs="+", default=["walker", "quadruped"])
    ap.add_argument("--seconds", type=float, default=2.0, help="simulated seconds per episode")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-shard", action="store_true", help="evaluate on one device")
    ap.add_argument("--startup", action="store_true", help="also time jaxdmp-train's start-up")
    ap.add_argument("--startup-only", action="store_true", help="only time the start-up")
    args = ap.parse_args(argv)
    if args.startup_only:
        out = dict(startup=startup_times())
        with open(args.out, "w") as f:
            json.dump(out, f, indent=2)
        print(f"wrote {args.out}")
        return 0
    threads = os.cpu_count() or 1
    mesh = None if args.no_shard or jax.device_count() == 1 else optimize.population_mesh()
    devices = 1 if mesh is None else mesh.size
    print(f"{jax.devices()[0].platform}: population over {devices} device(s), {threads} native "
          f"threads, {args.seconds} s episodes (5 ms physics steps)")
    rows = []
    for name, env, episode, w0, cfg in _setups(args.seconds):
        if name in args.envs:
            rows += bench_env(name, env, episode, w0, cfg, args.pops, args.repeats, threads, mesh)
    at256 = [r["ratio"] for r in rows if r["popsize"] == 256 and r["env"] == "walker"]
    out = dict(rows=rows, threads=threads, devices=devices, platform=jax.devices()[0].platform,
               solver=common.TUNED_OPTIONS, episode_seconds=args.seconds,
               ratio_vs_native=at256[0] if at256 else None)
    if args.startup:
        out["startup"] = startup_times()
    with open(args.out, "w") as f:
        json.dump(out, f, indent=2)
    print(f"ratio_vs_native (walker, population 256): {out['ratio_vs_native']}; wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
