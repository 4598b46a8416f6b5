"""Obstacle avoidance as a coupling term: a 2-D DMP fitted to a demo, rolled out past
point obstacles placed on its path, with and without the steering-angle coupling, in
one batched call. Writes a figure of the paths and prints each one's clearance.

    python scripts/obstacle_avoidance.py --out obstacle_avoidance.png
"""

from __future__ import annotations

if __name__ == "__main__":  # before anything starts JAX's backends, as jaxdmp-train does
    from jaxdmp.cpu import accelerate_cpu

    accelerate_cpu()

import argparse

import jax.numpy as jnp
import numpy as np

import jaxdmp
from jaxdmp.dmp import coupling


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="obstacle_avoidance.png")
    args = ap.parse_args(argv)
    t = np.linspace(0.0, 1.0, 101)
    s = 10 * t**3 - 15 * t**4 + 6 * t**5
    demo = np.stack([s, s + 0.3 * np.sin(np.pi * s)], -1)  # (0, 0) to (1, 1), bowed
    dmp = jaxdmp.DiscreteDMP(n_basis=20, formulation="pastor2009")
    params = jaxdmp.fit(dmp, t, demo)
    free = jaxdmp.rollout(dmp, params, n_steps=2000, dt=1e-3)
    # three scenes: one obstacle on the path, two, and three
    on_path = np.asarray(free.y)[[350, 550, 750]]
    scenes = jnp.asarray([[on_path[1] + [0.01, 0.0]] * 3,
                          [on_path[0] + [0.01, 0], on_path[2] + [-0.01, 0], on_path[2] + [-0.01, 0]],
                          list(on_path + [[0.01, 0], [0.0, 0.01], [-0.01, 0]])])
    batch = params._replace(weights=jnp.broadcast_to(params.weights, (3,) + params.weights.shape))
    tr = jaxdmp.rollout(dmp, batch, n_steps=2000, dt=1e-3,
                        coupling=coupling.ObstacleAvoidance(scenes))
    y = np.asarray(tr.y)
    clearance = [float(np.min(np.linalg.norm(y[i][:, None] - np.asarray(scenes[i])[None], axis=-1)))
                 for i in range(3)]
    free_clearance = [float(np.min(np.linalg.norm(np.asarray(free.y)[:, None]
                                                  - np.asarray(scenes[i])[None], axis=-1)))
                      for i in range(3)]
    end = float(np.abs(y[:, -1] - 1.0).max())
    print(f"clearance with the coupling {np.round(clearance, 3)} m (free path: "
          f"{np.round(free_clearance, 3)} m); every path ends within {end:.1e} of the goal")
    out = dict(clearance=clearance, free_clearance=free_clearance, goal_error=end)
    try:
        import matplotlib
    except ImportError:
        return out
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(11, 3.8), sharey=True)
    for i, ax in enumerate(axes):
        ax.plot(demo[:, 0], demo[:, 1], "k:", lw=2, label="demo")
        ax.plot(free.y[:, 0], free.y[:, 1], color="grey", lw=1, label="no coupling")
        ax.plot(y[i, :, 0], y[i, :, 1], "C0", lw=2, label="with obstacle avoidance")
        ax.plot(*np.asarray(scenes[i]).T, "rx", ms=9, mew=2, label="obstacles")
        ax.set(xlabel="y0", aspect="equal", title=f"clearance {clearance[i]:.2f}")
    axes[0].set_ylabel("y1")
    axes[0].legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")
    return out


if __name__ == "__main__":
    main()
