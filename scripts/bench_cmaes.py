"""Benchmark: CMA-ES evaluations to f < 1e-8 in 10-D, jaxdmp/evosax vs pycma.

Sphere and Rosenbrock from x0 = 0.5, sigma0 = 0.5, float64, at lambda = 10 and 100,
for each of jaxdmp's ``constants`` settings and for pycma in the same run. Prints a
table and writes JSON with the rows and each setting's ratio to pycma.

    python scripts/bench_cmaes.py --out bench_cmaes.json
"""

from __future__ import annotations

if __name__ == "__main__":  # before anything starts JAX's backends, as jaxdmp-train does
    from jaxdmp.cpu import accelerate_cpu

    accelerate_cpu()

import argparse
import json

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

from jaxdmp import es  # noqa: E402


def sphere(x):
    return jnp.sum(x**2)


def rosenbrock(x):
    return jnp.sum(100 * (x[1:] - x[:-1] ** 2) ** 2 + (1 - x[:-1]) ** 2)


FUNCTIONS = {"sphere": sphere, "rosenbrock": rosenbrock}


def ours(fn, popsize, constants, seed, target=1e-8, max_generations=5000):
    x0 = jnp.full(10, 0.5)
    opt = es.cma_es(x0, sigma=0.5, popsize=popsize, constants=constants)
    key = jax.random.key(seed)
    state = es.init(opt, x0, key)
    step = jax.jit(lambda s, g: es.generation(opt, fn, s, jax.random.fold_in(key, g)))
    for g in range(max_generations):
        state, m = step(state, g)
        if m.best_so_far < target:
            return (g + 1) * popsize
    return float("inf")


def pycma(fn, popsize, seed, target=1e-8):
    import cma

    es = cma.CMAEvolutionStrategy(np.full(10, 0.5), 0.5, dict(
        popsize=popsize, ftarget=target, verbose=-9, seed=seed + 1, tolfun=0, tolx=0,
        tolfunhist=0, tolstagnation=int(1e9)))
    es.optimize(lambda x: float(fn(jnp.asarray(x))))
    return es.result.evaluations


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="bench_cmaes.json")
    ap.add_argument("--seeds", type=int, default=3)
    args = ap.parse_args(argv)
    rows = []
    for name, fn in FUNCTIONS.items():
        for popsize in (10, 100):
            ref = [pycma(fn, popsize, s) for s in range(args.seeds)]
            row = dict(function=name, popsize=popsize, pycma=float(np.mean(ref)))
            for c in es.CONSTANTS:
                key = "pycma_constants" if c == "pycma" else c
                row[key] = float(np.mean([ours(fn, popsize, c, s) for s in range(args.seeds)]))
                row[f"{key}_over_pycma"] = row[key] / row["pycma"]
            rows.append(row)
    print(f"{'function':<11} {'lambda':>6} {'purecma':>18} {'pycma constants (default)':>26} "
          f"{'evosax':>8} {'pycma 4.x':>10}   (mean evaluations over {args.seeds} seeds)")
    for r in rows:
        # "pycma" is pycma itself; "pycma_constants" is jaxdmp with constants="pycma"
        print(f"{r['function']:<11} {r['popsize']:>6} {r['purecma']:>18.0f} "
              f"{r['pycma_constants']:>26.0f} {r['evosax']:>8.0f} {r['pycma']:>10.0f}")
    with open(args.out, "w") as f:
        json.dump(dict(rows=rows, seeds=args.seeds), f, indent=2)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
