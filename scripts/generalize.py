"""Self-similarity of a discrete DMP (lecture notes): one fit, many rollouts.

Fits one 2-D demonstration, then rolls it out in ONE batched call to a grid of new
goals, new starts, three time scales, and a run pushed mid-way, and saves the figure.

    python scripts/generalize.py --out runs/generalize
"""

from __future__ import annotations

if __name__ == "__main__":  # before anything starts JAX's backends, as jaxdmp-train does
    from jaxdmp.cpu import accelerate_cpu

    accelerate_cpu()

import argparse
import os

import jax
import jax.numpy as jnp
import numpy as np

import jaxdmp

DT, DURATION = 2e-3, 2.6


def demonstration(n: int = 300):
    """A rest-to-rest 2-D stroke from (0, 0) to (1, 0.5), shape (n,), (n, 2)."""
    t = jnp.linspace(0.0, 1.0, n)
    s = 10 * t**3 - 15 * t**4 + 6 * t**5
    return t, jnp.stack([s, 0.5 * s + 0.6 * jnp.sin(jnp.pi * s)], axis=-1)


def variants(p: jaxdmp.DiscreteParams):
    """Stack of parameter sets (leading axis) and the label of each group."""
    gx, gy = np.meshgrid([0.6, 1.0, 1.4], [0.1, 0.5, 0.9])
    goals = np.stack([gx.ravel(), gy.ravel()], -1)
    starts = np.array([[0.0, 0.0], [-0.3, 0.2], [0.2, -0.3], [-0.2, -0.2]])
    taus = np.array([0.5, 1.0, 2.0])
    rows = ([("goal", dict(goal=g)) for g in goals] + [("start", dict(start=s)) for s in starts]
            + [("tau", dict(tau=x)) for x in taus] + [("push", {})])
    stacked = [p._replace(**{k: jnp.asarray(v, p.goal.dtype) for k, v in c.items()})
               for _, c in rows]
    return jax.tree.map(lambda *a: jnp.stack(a), *stacked), [r[0] for r in rows]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="runs/generalize")
    ap.add_argument("--formulation", default="ijspeert2013",
                    choices=["ijspeert2013", "pastor2009"])
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)

    dmp = jaxdmp.DiscreteDMP(n_basis=20, formulation=args.formulation)
    t, y = demonstration()
    params = jaxdmp.fit(dmp, t, y, method="ridge")
    batch, labels = variants(params)
    n_steps = round(DURATION / DT)
    push = np.zeros((n_steps, len(labels), 2))
    push[round(0.4 / DT), labels.index("push")] = [0.25, -0.35]  # displacement at t = 0.4 s
    traj = jaxdmp.rollout(dmp, batch, n_steps=n_steps, dt=DT, method="rk4",
                          perturbation=jnp.asarray(push))  # (17, n_steps + 1, 2) in one call
    err = np.abs(np.asarray(traj.y[:, -1] - batch.goal)).max()
    print(f"{len(labels)} rollouts in one call, {n_steps} steps; max |y(T) - g| = {err:.1e}")
    path = os.path.join(args.out, "generalize.png")
    plot(t, y, traj, batch, labels, path, args.formulation)
    print(f"wrote {path}")


def plot(t, demo, traj, batch, labels, path, formulation):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    y = np.asarray(traj.y)
    idx = {k: [i for i, lab in enumerate(labels) if lab == k] for k in set(labels)}
    fig, ax = plt.subplots(1, 4, figsize=(16, 3.8))
    for a, key, title in ((ax[0], "goal", "new goals"), (ax[1], "start", "new starts")):
        for i in idx[key]:
            a.plot(y[i, :, 0], y[i, :, 1], lw=1)
            a.plot(*np.asarray(batch.goal[i]), "k.", ms=5)
        a.plot(demo[:, 0], demo[:, 1], "k--", lw=2, label="demonstration")
        a.set_title(title)
        a.set_xlabel("y1")
        a.set_ylabel("y2")
        a.legend(fontsize=8)
    for i in idx["tau"]:
        ax[2].plot(np.asarray(traj.t), y[i, :, 1], label=f"tau = {float(batch.tau[i]):.1f} s")
    ax[2].plot(np.asarray(t), demo[:, 1], "k--", lw=1.5, label="demonstration")
    ax[2].set_title("time scaling (same weights)")
    ax[2].set_xlabel("t [s]")
    ax[2].set_ylabel("y2")
    ax[2].legend(fontsize=8)
    i, free = idx["push"][0], idx["tau"][1]
    ax[3].plot(y[free, :, 0], y[free, :, 1], "k--", lw=1.5, label="unperturbed")
    ax[3].plot(y[i, :, 0], y[i, :, 1], "C3", lw=1.2, label="pushed at t = 0.4 s")
    ax[3].set_title("recovery after a push")
    ax[3].set_xlabel("y1")
    ax[3].set_ylabel("y2")
    ax[3].legend(fontsize=8)
    fig.suptitle(f"One fit ({formulation}, K = 20), {len(labels)} rollouts in one batched call")
    fig.tight_layout()
    fig.savefig(path, dpi=100)


if __name__ == "__main__":
    main()
