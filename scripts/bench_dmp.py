"""Benchmark: DMP rollouts and fits per second, jaxdmp vs movement_primitives.

A 7-DoF discrete DMP with 20 basis functions per DoF, 1000 steps of 1 ms, Euler and
RK4, batches of 1, 64, 1024 and 8192 parameter sets (random weights, goals, starts
and time scales), one jitted call per batch. In the same run, the same rollout with
movement_primitives' ``DMP.open_loop`` (its Cython Euler and RK4 steps), one
rollout at a time as that library runs, when the ``bench`` extra is installed.

Ours runs on one CPU device and on one device per core (the batch split with
``jaxdmp.shard_batch``), returning y, yd and ydd, or positions only
(``derivatives=False``), which is what ``open_loop`` returns. The headline
``speedup_vs_movement_primitives`` compares like with like: our batch-1024 Euler
rollouts/s, positions only, on every core, over their single Euler rollouts/s.
``cartesian_speedup_vs_movement_primitives``: a batch-1024 Cartesian pose rollout
(position and quaternion, 1000 steps) on one device against movement_primitives'
single ``CartesianDMP`` rollout (its Cython steps).

    python scripts/bench_dmp.py --out bench_dmp.json
"""

from __future__ import annotations

if __name__ == "__main__":  # before anything starts JAX's backends, as jaxdmp-train does
    from jaxdmp.cpu import accelerate_cpu

    accelerate_cpu()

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
    n_dev = len(jax.devices())
    rows = []
    configs = [(1, True, False), (1, False, False)]  # (devices, derivatives, tau/rollout)
    if n_dev > 1:
        configs += [(n_dev, True, False), (n_dev, False, False)]
    configs += [(1, True, True)]
    for devices, derivs, per_rollout in configs:
        for method in methods:
            for b in batches:
                if (devices > 1 and b % devices) or (per_rollout and b != 1024):
                    continue
                p = batch_params(dmp, b, jax.random.key(b), per_rollout)
                if devices > 1:
                    p = jaxdmp.shard_batch(p)

                def run(p=p, method=method, derivs=derivs):
                    traj = jaxdmp.rollout(dmp, p, n_steps=N_STEPS, dt=DT, method=method,
                                          derivatives=derivs)
                    return jax.block_until_ready(traj)
                sec, first = timeit(run)
                rows.append(dict(impl="jaxdmp", kind="rollout", method=method, batch=b,
                                 devices=devices, outputs="y, yd, ydd" if derivs else "y",
                                 tau="per rollout" if per_rollout else "shared",
                                 seconds_per_call=sec, per_second=b / sec, first_call_s=first))
    t = jnp.linspace(0.0, 1.0, N_STEPS + 1)
    for b in (1, 1024):
        demos = batch_params(dmp, b, jax.random.key(7))
        y = jaxdmp.rollout(dmp, demos, n_steps=N_STEPS, dt=DT).y
        y = y[0] if b == 1 else y
        def run(y=y):
            return jaxdmp.fit(dmp, t, y, method="ridge").weights.block_until_ready()
        sec, first = timeit(run)
        rows.append(dict(impl="jaxdmp", kind="fit (ridge)", method="-", batch=b, devices=1,
                         outputs="weights", tau="shared",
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
                         devices=1, outputs="y", tau="shared",
                         seconds_per_call=sec, per_second=1 / sec, first_call_s=first))
    t = np.linspace(0.0, 1.0, N_STEPS + 1)
    y = ref.open_loop(step_function="euler-cython")[1]
    sec, first = timeit(lambda: ref.imitate(t, y))
    rows.append(dict(impl="movement_primitives", kind="fit (ridge)", method="-", batch=1,
                     devices=1, outputs="weights", tau="shared",
                     seconds_per_call=sec, per_second=1 / sec, first_call_s=first))
    return rows


def bench_cartesian(batch: int = 1024):
    """Cartesian pose rollouts (1000 Euler steps of 1 ms): ours batched on one device,
    movement_primitives' ``CartesianDMP.open_loop`` one at a time (its Cython steps)."""
    from jaxdmp.dmp import cartesian

    dmp = cartesian.CartesianDMP(n_basis=N_BASIS, formulation="pastor2009")
    key = jax.random.key(11)
    w = 100.0 * jax.random.normal(key, (batch, 6, N_BASIS))
    goals = cartesian.quat_exp(jax.random.uniform(key, (batch, 3), minval=-1.0, maxval=1.0))
    p = jaxdmp.cartesian_params(w, jnp.zeros(3), jnp.ones(3), [1.0, 0.0, 0.0, 0.0], goals, 1.0)

    def run():
        return cartesian.rollout(dmp, p, n_steps=N_STEPS, dt=DT).q.block_until_ready()

    sec, first = timeit(run)
    rows = [dict(impl="jaxdmp", kind="cartesian", method="euler", batch=batch, devices=1,
                 outputs="y, yd, q, omega", tau="shared", seconds_per_call=sec,
                 per_second=batch / sec, first_call_s=first)]
    try:
        from movement_primitives.dmp import CartesianDMP
    except ImportError:
        return rows
    ref = CartesianDMP(execution_time=1.0, dt=DT, n_weights_per_dim=N_BASIS, int_dt=DT,
                       smooth_scaling=True)
    ref.configure(start_y=np.r_[np.zeros(3), 1.0, 0, 0, 0],
                  goal_y=np.r_[np.ones(3), np.asarray(goals[0], float)])
    ref.set_weights(np.asarray(w[0], float).ravel())
    sec, first = timeit(lambda: ref.open_loop(step_function="euler-cython"))
    rows.append(dict(impl="movement_primitives", kind="cartesian", method="euler", batch=1,
                     devices=1, outputs="y, q", tau="shared", seconds_per_call=sec,
                     per_second=1 / sec, first_call_s=first))
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="bench_dmp.json")
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 64, 1024, 8192])
    args = ap.parse_args(argv)
    methods = ("euler", "rk4")
    # The reference before and after ours, keeping its faster run of each row: this
    # shared machine's speed drifts, and the ratio must not flatter us.
    before = bench_reference(methods)
    rows = bench_ours(args.batches, methods)
    after = bench_reference(methods)
    rows += [min(a, b, key=lambda r: r["seconds_per_call"])
             for a, b in zip(before, after, strict=True)]
    cart = bench_cartesian()
    rows += cart
    cartesian_speedup = (cart[0]["per_second"] / cart[1]["per_second"]
                         if len(cart) == 2 else None)
    n_dev = len(jax.devices())

    def rate(impl, kind="rollout", method="euler", batch=1, devices=1, outputs="y, yd, ydd"):
        want = (impl, kind, method, batch, devices, outputs)
        return next((r["per_second"] for r in rows if r.get("tau", "shared") == "shared"
                     and (r["impl"], r["kind"], r["method"], r["batch"], r["devices"],
                          r["outputs"]) == want), None)

    ref_euler = rate("movement_primitives", outputs="y")

    def ratio(x):
        return x / ref_euler if x and ref_euler else None

    # Like for like: their open_loop returns positions only; ours on all the cores.
    speedup = ratio(rate("jaxdmp", batch=1024, devices=n_dev, outputs="y"))
    speedup_full_one = ratio(rate("jaxdmp", batch=1024))
    speedup_full_all = ratio(rate("jaxdmp", batch=1024, devices=n_dev))
    print(f"{'impl':<20} {'kind':<12} {'method':<6} {'batch':>6} {'dev':>3} {'outputs':<10} "
          f"{'tau':<11} {'ms/call':>9} {'per s':>11} {'1st s':>6}")
    for r in rows:
        print(f"{r['impl']:<20} {r['kind']:<12} {r['method']:<6} {r['batch']:>6} "
              f"{r['devices']:>3} {r['outputs']:<10} {r['tau']:<11} "
              f"{1e3 * r['seconds_per_call']:>9.3f} {r['per_second']:>11.1f} "
              f"{r['first_call_s']:>6.2f}")
    for m in methods:
        a, b = rate("jaxdmp", method=m), rate("movement_primitives", method=m, outputs="y")
        if a and b:
            print(f"single {m} rollout: jaxdmp {a:.0f}/s vs movement_primitives {b:.0f}/s "
                  f"({a / b:.1f}x)")
    if speedup:
        print(f"speedup_vs_movement_primitives (jaxdmp batch-1024 Euler, positions only, "
              f"{n_dev} devices / theirs single Euler): {speedup:.0f}x")
    if speedup_full_one:
        print(f"  with y, yd and ydd: {speedup_full_one:.0f}x on one device, "
              f"{speedup_full_all or float('nan'):.0f}x on {n_dev}")
    if cartesian_speedup:
        print(f"cartesian_speedup_vs_movement_primitives (jaxdmp batch-1024 CartesianDMP "
              f"Euler on one device / theirs single): {cartesian_speedup:.0f}x")
    out = dict(
        config=dict(n_dofs=N_DOFS, n_basis=N_BASIS, n_steps=N_STEPS, dt=DT),
        machine=dict(platform=platform.platform(), processor=platform.processor(),
                     devices=[str(d) for d in jax.devices()], jax=jax.__version__),
        rows=rows, speedup_vs_movement_primitives=speedup,
        speedup_full_output_one_device=speedup_full_one,
        speedup_full_output_all_devices=speedup_full_all,
        cartesian_speedup_vs_movement_primitives=cartesian_speedup,
    )
    with open(args.out, "w") as f:
        json.dump(out, f, indent=2)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    jaxdmp.request_cpu_devices()  # one CPU device per core, before JAX starts
    main()
