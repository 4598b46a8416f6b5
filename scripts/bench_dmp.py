"""Benchmark: DMP rollouts and fits per second, jaxdmp vs movement_primitives.

A 7-DoF discrete DMP with 20 basis functions per DoF, 1000 steps of 1 ms, Euler and
RK4, batches of 1, 64, 1024 and 8192 parameter sets (random weights, goals, starts
and time scales), one jitted call per batch. In the same run, the same rollout with
movement_primitives' ``DMP.open_loop`` (its Cython Euler and RK4 steps), one
rollout at a time as that library runs, when the ``bench`` extra is installed.

    python scripts/bench_dmp.py --out bench_dmp.json
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np

import jaxdmp

N_DOFS, N_BASIS, N_STEPS, DT = 7, 20, 1000, 1e-3


def timeit(fn, min_time=1.0, min_reps=3):
    """Median seconds per call after one warm-up call (which includes the compile)."""
    t0 = time.perf_counter()
    fn()
    first = time.perf_counter() - t0
    times = []
    while len(times) < min_reps or sum(times) < min_time:
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
        if len(times) >= 200:
            break
    return float(np.median(times)), first


def batch_params(dmp, batch, key, tau_per_rollout=False):
    """Random weights, starts and goals; one tau for the batch, or one per rollout."""
    k1, k2, k3, k4 = jax.random.split(key, 4)
    tau = jax.random.uniform(k4, (batch,), minval=0.8, maxval=1.2)
    return jaxdmp.discrete_params(
        weights=100.0 * jax.random.normal(k1, (batch, N_DOFS, N_BASIS)),
        start=jax.random.uniform(k2, (batch, N_DOFS), minval=-1.0),
        goal=jax.random.uniform(k3, (batch, N_DOFS), minval=1.0, maxval=2.0),
        tau=tau if tau_per_rollout else jnp.asarray(1.0),
    )


def bench_ours(batches, methods):
    dmp = jaxdmp.DiscreteDMP(n_basis=N_BASIS, formulation="pastor2009")
    rows = []
    for per_rollout in (False, True):
        for method in methods:
            for b in batches:
                p = batch_params(dmp, b, jax.random.key(b), per_rollout)
                def run(p=p, method=method):
                    traj = jaxdmp.rollout(dmp, p, n_steps=N_STEPS, dt=DT, method=method)
                    return jax.block_until_ready(traj)
                sec, first = timeit(run)
                kind = "rollout" + (" (tau/rollout)" if per_rollout else "")
                rows.append(dict(impl="jaxdmp", kind=kind,
                                 method=method, batch=b, seconds_per_call=sec,
                                 per_second=b / sec, first_call_s=first))
    t = jnp.linspace(0.0, 1.0, N_STEPS + 1)
    for b in (1, 1024):
        demos = batch_params(dmp, b, jax.random.key(7))
        y = jaxdmp.rollout(dmp, demos, n_steps=N_STEPS, dt=DT).y
        y = y[0] if b == 1 else y
        def run(y=y):
            return jaxdmp.fit(dmp, t, y, method="ridge").weights.block_until_ready()
        sec, first = timeit(run)
        rows.append(dict(impl="jaxdmp", kind="fit (ridge)", method="-", batch=b,
                         seconds_per_call=sec, per_second=b / sec, first_call_s=first))
    return rows


def bench_reference(methods):
    try:
        from movement_primitives.dmp import DMP
    except ImportError:
        return []
    rng = np.random.default_rng(0)
    ref = DMP(n_dims=N_DOFS, execution_time=1.0, dt=DT, n_weights_per_dim=N_BASIS, int_dt=DT)
    ref.configure(start_y=rng.uniform(-1, 0, N_DOFS), goal_y=rng.uniform(1, 2, N_DOFS))
    ref.set_weights(100.0 * rng.standard_normal(N_DOFS * N_BASIS))
    rows = []
    for method in methods:
        def run(method=method):
            return ref.open_loop(step_function=f"{method}-cython")
        sec, first = timeit(run)
        rows.append(dict(impl="movement_primitives", kind="rollout", method=method, batch=1,
                         seconds_per_call=sec, per_second=1 / sec, first_call_s=first))
    t = np.linspace(0.0, 1.0, N_STEPS + 1)
    y = ref.open_loop(step_function="euler-cython")[1]
    sec, first = timeit(lambda: ref.imitate(t, y))
    rows.append(dict(impl="movement_primitives", kind="fit (ridge)", method="-", batch=1,
                     seconds_per_call=sec, per_second=1 / sec, first_call_s=first))
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="bench_dmp.json")
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 64, 1024, 8192])
    args = ap.parse_args(argv)
    methods = ("euler", "rk4")
    rows = bench_ours(args.batches, methods) + bench_reference(methods)

    def rate(impl, kind, method, batch):
        want = (impl, kind, method, batch)
        return next((r["per_second"] for r in rows
                     if (r["impl"], r["kind"], r["method"], r["batch"]) == want), None)

    ref_euler = rate("movement_primitives", "rollout", "euler", 1)
    ours_1024 = rate("jaxdmp", "rollout", "euler", 1024)
    speedup = ours_1024 / ref_euler if ref_euler and ours_1024 else None
    print(f"{'impl':<20} {'kind':<22} {'method':<6} {'batch':>6} {'ms/call':>10} {'per s':>12} "
          f"{'1st call s':>10}")
    for r in rows:
        print(f"{r['impl']:<20} {r['kind']:<22} {r['method']:<6} {r['batch']:>6} "
              f"{1e3 * r['seconds_per_call']:>10.3f} {r['per_second']:>12.1f} "
              f"{r['first_call_s']:>10.2f}")
    single = {m: (rate("jaxdmp", "rollout", m, 1), rate("movement_primitives", "rollout", m, 1))
              for m in methods}
    for m, (a, b) in single.items():
        if a and b:
            print(f"single {m} rollout: jaxdmp {a:.0f}/s vs movement_primitives {b:.0f}/s "
                  f"({a / b:.1f}x)")
    if speedup:
        print(f"speedup_vs_movement_primitives (jaxdmp batch-1024 Euler / theirs single Euler): "
              f"{speedup:.0f}x")
    out = dict(
        config=dict(n_dofs=N_DOFS, n_basis=N_BASIS, n_steps=N_STEPS, dt=DT),
        machine=dict(platform=platform.platform(), processor=platform.processor(),
                     devices=[str(d) for d in jax.devices()], jax=jax.__version__),
        rows=rows, speedup_vs_movement_primitives=speedup,
    )
    with open(args.out, "w") as f:
        json.dump(out, f, indent=2)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
