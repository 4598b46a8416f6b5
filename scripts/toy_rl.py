"""Report section IV.A.2 (Figs. 3-4): CMA-ES on the toy task, from the imitation
fit and from random weights, at several exploration rates; 5 runs each, lambda = 5.

All runs (inits x rates x seeds) go through one vmapped, jitted ``lax.scan``.

    python scripts/toy_rl.py --out runs/toy_rl
"""

from __future__ import annotations

if __name__ == "__main__":  # before anything starts JAX's backends, as jaxdmp-train does
    from jaxdmp.cpu import accelerate_cpu

    accelerate_cpu()

import argparse
import json
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxdmp import es, tasks


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="runs/toy_rl")
    ap.add_argument("--sigmas", type=float, nargs="+", default=[0.1, 0.5, 2.0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--popsize", type=int, default=5)
    ap.add_argument("--generations", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)

    key = jax.random.key(args.seed)
    base = tasks.make("toy")
    opt = es.cma_es(base.x0, sigma=1.0, popsize=args.popsize)
    inits, x0s, sigmas, keys = [], [], [], []
    for init in ("imitation", "random"):
        for sigma in args.sigmas:
            for _ in range(args.runs):
                k = jax.random.fold_in(key, len(keys))
                task = base if init == "imitation" else tasks.make("toy", init="random", key=k)
                inits.append(init)
                x0s.append(task.x0)
                sigmas.append(sigma)
                keys.append(k)
    runs = jax.jit(jax.vmap(lambda x0, k, s: es.run(
        opt, base.cost, x0, k, generations=args.generations, sigma=s)))
    t0 = time.perf_counter()
    _, history = runs(jnp.stack(x0s), jnp.stack(keys), jnp.asarray(sigmas))
    curves = np.asarray(jax.block_until_ready(history.best_so_far))  # (n_runs, generations)
    wall = time.perf_counter() - t0
    rollouts = args.popsize * args.generations
    print(f"{len(keys)} runs x {rollouts} rollouts in one call: {wall:.1f} s (incl. compile)")

    rows = []
    print(f"{'init':<10} {'sigma':>6} {'start cost':>11} {'final cost (mean +- std over runs)':>36}")
    for init in ("imitation", "random"):
        for sigma in args.sigmas:
            sel = [i for i in range(len(keys)) if inits[i] == init and sigmas[i] == sigma]
            start = float(np.mean([float(base.cost(x0s[i])) for i in sel]))
            final = curves[sel, -1]
            rows.append(dict(init=init, sigma=sigma, start_cost=start,
                             final_mean=float(final.mean()), final_std=float(final.std()),
                             curve_mean=curves[sel].mean(0).tolist(),
                             curve_min=curves[sel].min(0).tolist(),
                             curve_max=curves[sel].max(0).tolist()))
            print(f"{init:<10} {sigma:>6.2f} {start:>11.2f} {final.mean():>24.3f} +- {final.std():.3f}")
    with open(os.path.join(args.out, "toy_rl.json"), "w") as f:
        json.dump(dict(popsize=args.popsize, generations=args.generations, runs=args.runs,
                       rollouts_per_run=rollouts, wall_s=wall, rows=rows), f, indent=1)
    plot(rows, args.popsize, os.path.join(args.out, "toy_rl.png"))


def plot(rows, popsize, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8), sharey=True)
    for ax, init in zip(axes, ("imitation", "random"), strict=True):
        for r in (r for r in rows if r["init"] == init):
            m = np.asarray(r["curve_mean"])
            x = popsize * np.arange(1, len(m) + 1)
            ax.plot(x, m, label=f"exploration rate {r['sigma']}")
            ax.fill_between(x, r["curve_min"], r["curve_max"], alpha=0.2)
        ax.set_yscale("log")
        ax.set_xlabel("rollouts")
        ax.set_title(f"from {'the imitation fit' if init == 'imitation' else 'random weights'}")
        ax.legend(fontsize=8)
    axes[0].set_ylabel("best cost J so far (mean, min-max of runs)")
    fig.suptitle(f"Toy RL: CMA-ES, lambda = {popsize}")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
