"""A Cartesian pose DMP: fit a demonstrated pose trajectory (position and unit
quaternion), then roll it out to the demo's goal and to goal orientations rotated by up
to 0.6 rad, all in one batched call. Writes a figure of the position and of the
orientation (as a rotation vector from the start) against time, and prints the errors.

    python scripts/cartesian_pose.py --out cartesian_pose.png
"""

from __future__ import annotations

if __name__ == "__main__":  # before anything starts JAX's backends, as jaxdmp-train does
    from jaxdmp.cpu import accelerate_cpu

    accelerate_cpu()

import argparse

import jax.numpy as jnp
import numpy as np

from jaxdmp.dmp import cartesian


def demo(n: int = 101):
    """A 1 s pose demo at rest at both ends: t (n,), y (n, 3) m, q (n, 4)."""
    t = np.linspace(0.0, 1.0, n)
    s = 10 * t**3 - 15 * t**4 + 6 * t**5
    y = np.stack([np.sin(np.pi * s) + s, s**2, 0.3 * np.cos(2 * s)], -1)
    axis = np.array([1.0, 0.5, 0.2]) / np.linalg.norm([1.0, 0.5, 0.2])
    turn = cartesian.quat_exp(jnp.asarray(np.outer(0.8 * s, [0.0, 0.0, 1.0])))
    tilt = cartesian.quat_exp(jnp.asarray(np.outer(1.5 * np.sin(0.5 * np.pi * s) + 0.2, axis)))
    return t, y, np.asarray(cartesian.quat_multiply(turn, tilt))


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="cartesian_pose.png")
    args = ap.parse_args(argv)
    t, y, q = demo()
    dmp = cartesian.CartesianDMP(n_basis=20, formulation="pastor2009")
    params = cartesian.fit(dmp, t, y, q)
    angles = np.linspace(0.0, 0.6, 4)
    goals = cartesian.quat_multiply(cartesian.quat_exp(jnp.asarray(np.outer(angles, [0, 1, 0]))),
                                    jnp.asarray(q[-1]))
    batch = params._replace(q_goal=goals, weights=jnp.broadcast_to(params.weights,
                                                                  (len(angles), 6, 20)))
    tr = cartesian.rollout(dmp, batch, n_steps=1200, dt=1e-3)
    ts = np.arange(1201) * 1e-3

    def rotvec(qs):  # the orientation as a rotation vector from the start
        return np.asarray(cartesian.orientation_error(jnp.asarray(qs), jnp.asarray(q[0])))

    err = dict(position_m=float(np.abs(np.asarray(tr.y[0, ::10][:101]) - y).max()),
               orientation_rad=float(np.linalg.norm(np.asarray(cartesian.orientation_error(
                   tr.q[0, ::10][:101], jnp.asarray(q))), axis=-1).max()),
               goal_rad=float(np.linalg.norm(np.asarray(cartesian.orientation_error(
                   tr.q[:, -1], goals)), axis=-1).max()))
    print(f"demo reproduced to {1e3 * err['position_m']:.2f} mm and "
          f"{1e3 * err['orientation_rad']:.2f} mrad; the rotated goals reached to "
          f"{1e3 * err['goal_rad']:.2f} mrad at t = 1.2 s")
    try:
        import matplotlib
    except ImportError:
        return err
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for k, name in enumerate("xyz"):
        axes[0].plot(t, y[:, k], "k:", lw=2, label="demo" if k == 0 else None)
        axes[0].plot(ts, tr.y[0, :, k], label=f"{name}")
        axes[1].plot(t, rotvec(q)[:, k], "k:", lw=2, label="demo" if k == 0 else None)
        for i in range(len(angles)):
            axes[1].plot(ts, rotvec(tr.q[i])[:, k], color=f"C{k}", alpha=1.0 - 0.2 * i,
                         label=f"{name}" if i == 0 else None)
    axes[0].set(xlabel="t (s)", ylabel="position (m)", title="position")
    axes[1].set(xlabel="t (s)", ylabel="rotation vector from the start (rad)",
                title="orientation: goals turned 0, 0.2, 0.4, 0.6 rad")
    for ax in axes:
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")
    return err


if __name__ == "__main__":
    main()
