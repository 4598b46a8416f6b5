"""End to end: the walker's training to its criterion, ours against C MuJoCo from Python.

    python scripts/bench_end_to_end.py --seeds 3 --out bench_end_to_end.json

For each seed, two runs of the same training (evosax CMA-ES, lambda = 12,
sigma = 0.2, the walker's DMP gait, cost, pushed starts and criterion):

- ours: ``jaxdmp-train --env walker`` in this process (MJX, the population split over
  the CPU's devices, one jitted generation); wall time from the command's start to
  the generation that first meets the criterion;
- reference: what users of DMP libraries do today. Each generation asks evosax for a
  population, then runs its episodes one after another in C MuJoCo from Python
  (``mj_step``, the same tuned model, float64), and computes the same metrics and cost.
  The criterion (nominal start and 4 pushed starts) is checked the same way.

It prints a table and writes JSON with the rows and ``speedup`` (the reference's wall
time to the criterion over ours, mean over the seeds that met it in both).
"""

from __future__ import annotations

import sys

if __name__ == "__main__":
    from jaxdmp.train import cpu_devices_flag

    cpu_devices_flag(sys.argv[1:])
    import jaxdmp_envs  # noqa: F401  (the video's OpenGL backend, before mujoco loads)

import argparse  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from jaxdmp_envs import common, walker  # noqa: E402

from jaxdmp import optimize, train  # noqa: E402


def c_mujoco_walker():
    """Episode evaluation with C MuJoCo, one episode at a time: (cost, metrics)."""
    env = walker.Walker()
    cfg = walker.GaitConfig()
    m = env.mj_model  # the same tuned model
    d = mujoco.MjData(m)
    feet = env._feet
    targets = jax.jit(lambda w: walker.gait_targets(w, cfg.n_steps, cfg.dt))
    reset = jax.jit(lambda q, v: env.reset_to(q, v).pipeline_state.qpos)
    metrics = jax.jit(lambda rec, q: walker.metrics(rec, q, cfg))

    def evaluate(w, root_vx=0.0):
        q = np.asarray(targets(jnp.asarray(w, jnp.float32)), np.float64)
        mujoco.mj_resetData(m, d)
        d.qpos[:] = np.asarray(reset(jnp.asarray(q[0], jnp.float32), root_vx), np.float64)
        d.qvel[0] = root_vx
        d.ctrl[:] = q[0]
        mujoco.mj_forward(m, d)
        n = cfg.n_steps + 1
        rec = dict(qpos=np.zeros((n, m.nq)), foot_x=np.zeros((n, 2)), foot_h=np.zeros((n, 2)),
                   fallen=np.zeros(n, bool), finite=np.ones(n, bool), com_h=np.zeros(n))
        for k in range(n):
            if k:
                d.ctrl[:] = q[k]
                for _ in range(env._n_frames):
                    mujoco.mj_step(m, d)
            finite = bool(np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel)))
            hip, pitch = walker.ROOT_Z0 + d.qpos[1], d.qpos[2]
            fallen = (hip < walker.MIN_HIP_HEIGHT or not
                      walker.PITCH_RANGE[0] <= pitch <= walker.PITCH_RANGE[1])
            rec["qpos"][k] = d.qpos
            rec["foot_x"][k] = d.geom_xpos[feet, 0]
            rec["foot_h"][k] = d.geom_xpos[feet, 2] - walker.FOOT_RADIUS
            rec["fallen"][k] = fallen or not finite
            rec["finite"][k] = finite
            rec["com_h"][k] = d.subtree_com[1, 2]
            if fallen or not finite:  # the rest of the episode does not count
                rec["fallen"][k:] = True
                rec["finite"][k + 1:] = finite
                rec["qpos"][k + 1:] = d.qpos
                break
        r = common.EpisodeRecord(**{k: jnp.asarray(v, jnp.float32 if v.dtype == np.float64
                                                   else v.dtype) for k, v in rec.items()})
        mt = metrics(r, jnp.asarray(q, jnp.float32))
        return float(walker.cost_from_metrics(mt, cfg)), mt

    def criterion(w):
        if not bool(walker.walks(evaluate(w)[1])):
            return False
        return all(bool(walker.walks(evaluate(w, v)[1]))
                   for v in np.linspace(-walker.PUSH, walker.PUSH, 4))

    return evaluate, criterion


def reference_run(seed, popsize, generations, sigma):
    """CMA-ES (evosax, the same constants) with sequential C MuJoCo episodes."""
    t0 = time.perf_counter()
    evaluate, criterion = c_mujoco_walker()
    x0 = jnp.asarray(walker.hand_tuned_weights())
    opt = optimize.cma_es(x0, sigma=sigma, popsize=popsize)
    key = jax.random.key(seed)
    state = optimize.init(opt, x0, key)
    ask = jax.jit(lambda k, s: opt.es.ask(k, s, opt.params))
    tell = jax.jit(lambda k, p, f, s: opt.es.tell(k, p, f, s, opt.params)[0])
    for g in range(generations):
        k = jax.random.fold_in(key, g)
        k_ask, k_tell = jax.random.split(k)
        pop, state = ask(k_ask, state)
        vx = walker.PUSH * float(jax.random.uniform(jax.random.fold_in(k, 0x5EED), (),
                                                    minval=-1.0, maxval=1.0))
        costs = jnp.asarray([evaluate(np.asarray(w), vx)[0] for w in np.asarray(pop)])
        state = tell(k_tell, pop, costs, state)
        if criterion(np.asarray(opt.es.get_mean(state))):
            return dict(criterion_rollouts=(g + 1) * popsize,
                        criterion_wall_s=time.perf_counter() - t0)
    return dict(criterion_rollouts=None, criterion_wall_s=None)


def ours_run(seed, popsize, generations, sigma):
    """``jaxdmp-train`` in this process; seconds from its start to the criterion."""
    with tempfile.TemporaryDirectory() as tmp:
        flags = ["--env", "walker", "--popsize", str(popsize), "--generations", str(generations),
                 "--sigma", str(sigma), "--seed", str(seed), "--out", tmp, "--no-progress"]
        train.main(flags)
        with open(os.path.join(tmp, "result.json")) as f:
            r = json.load(f)
        first_row_wall = np.loadtxt(os.path.join(tmp, "history.csv"), delimiter=",",
                                    skiprows=1, ndmin=2)[0, -1]
    if r["criterion_wall_s"] is None:
        return dict(criterion_rollouts=None, criterion_wall_s=None)
    # criterion_wall_s counts from the training loop's start; add the set-up before it
    before_loop = r["startup"]["first_generation_s"] - first_row_wall
    return dict(criterion_rollouts=r["criterion_rollouts"],
                criterion_wall_s=before_loop + r["criterion_wall_s"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--popsize", type=int, default=12)
    ap.add_argument("--generations", type=int, default=50)
    ap.add_argument("--sigma", type=float, default=0.2)
    ap.add_argument("--out", default="bench_end_to_end.json")
    ap.add_argument("--no-warm-up", action="store_true",
                    help="time the first seed with whatever the caches hold")
    args = ap.parse_args(argv)
    rows, warm_up = [], None
    if not args.no_warm_up:  # fill the caches (programs, compiles) as any earlier run would
        t0 = time.perf_counter()
        with tempfile.TemporaryDirectory() as tmp:
            train.main(["--env", "walker", "--popsize", str(args.popsize), "--generations", "1",
                        "--sigma", str(args.sigma), "--out", tmp, "--no-progress"])
            with open(os.path.join(tmp, "result.json")) as f:
                r = json.load(f)
        warm_up = dict(wall_s=time.perf_counter() - t0, startup=r["startup"])
        print(f"warm-up run (not timed against the reference): {warm_up['wall_s']:.1f} s, "
              f"programs {r['startup']['programs']}", flush=True)
    for seed in range(args.seeds):
        ours = ours_run(seed, args.popsize, args.generations, args.sigma)
        ref = reference_run(seed, args.popsize, args.generations, args.sigma)
        rows.append(dict(seed=seed, ours=ours, reference=ref))
        print(f"seed {seed} | ours: {ours['criterion_rollouts']} rollouts, "
              f"{ours['criterion_wall_s']} s | C MuJoCo from Python: "
              f"{ref['criterion_rollouts']} rollouts, {ref['criterion_wall_s']} s", flush=True)
    both = [r for r in rows if r["ours"]["criterion_wall_s"] and r["reference"]["criterion_wall_s"]]
    speedup = (float(np.mean([r["reference"]["criterion_wall_s"] / r["ours"]["criterion_wall_s"]
                              for r in both])) if both else None)
    out = dict(rows=rows, speedup=speedup, devices=jax.device_count(), popsize=args.popsize,
               sigma=args.sigma, warm_up=warm_up)
    with open(args.out, "w") as f:
        json.dump(out, f, indent=2)
    print(f"speedup (C MuJoCo from Python wall time / ours, to the criterion): {speedup}; "
          f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
