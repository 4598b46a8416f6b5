"""A DMP that ends in motion: fit a 1 s demo that passes its goal moving, then roll it
out with the goal velocity scaled from -1x to 2x the demo's, all in one batched call.
Writes a figure of position and velocity against time and prints the velocity each
rollout reaches at t = tau.

    python scripts/final_velocity.py --out final_velocity.png
"""

from __future__ import annotations

if __name__ == "__main__":  # before anything starts JAX's backends, as jaxdmp-train does
    from jaxdmp.cpu import accelerate_cpu

    accelerate_cpu()

import argparse

import jax.numpy as jnp
import numpy as np

from jaxdmp.dmp import final_velocity as fv


def demo(n: int = 101):
    """t (n,) s and a 2-D demo y (n, 2), at rest at t = 0 and moving at t = 1 s."""
    t = np.linspace(0.0, 1.0, n)
    return t, np.stack([t**3, 2 * t**3 - t**4], -1)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="final_velocity.png")
    args = ap.parse_args(argv)
    t, y = demo()
    dmp = fv.FinalVelocityDMP(n_basis=20)
    params = fv.fit(dmp, t, y)
    scales = np.array([-1.0, 0.0, 1.0, 2.0])
    batch = params._replace(goal_velocity=jnp.asarray(scales)[:, None] * params.goal_velocity,
                            weights=jnp.broadcast_to(params.weights, (4,) + params.weights.shape))
    tr = fv.rollout(dmp, batch, n_steps=1500, dt=1e-3)
    reached = np.asarray(tr.yd[:, 1000])
    wanted = np.asarray(batch.goal_velocity)
    for s, r, w in zip(scales, reached, wanted, strict=True):
        print(f"goal velocity x{s:+.0f}: wanted {np.round(w, 3)}, reached {np.round(r, 3)} at t = 1 s")
    out = dict(max_velocity_error=float(np.abs(reached - wanted).max()),
               demo_error=float(np.abs(np.asarray(tr.y[2, ::10][:101]) - y).max()))
    try:
        import matplotlib
    except ImportError:
        return out
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ts = np.arange(1501) * 1e-3
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for i, s in enumerate(scales):
        for k in range(2):
            axes[0].plot(ts, tr.y[i, :, k], color=f"C{k}", alpha=0.4 + 0.15 * i,
                         label=f"y{k}, goal velocity x{s:+.0f}" if k == 0 else None)
            axes[1].plot(ts, tr.yd[i, :, k], color=f"C{k}", alpha=0.4 + 0.15 * i)
    for k in range(2):
        axes[0].plot(t, y[:, k], "k:", lw=2, label="demo" if k == 0 else None)
        axes[1].plot(t, np.gradient(y[:, k], t), "k:", lw=2)
    for ax in axes:
        ax.axvline(1.0, color="grey", lw=0.8)
    axes[0].set(xlabel="t (s)", ylabel="position", title="passing the goal at t = tau = 1 s")
    axes[1].set(xlabel="t (s)", ylabel="velocity (1/s)", title="velocity")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")
    return out


if __name__ == "__main__":
    main()
