"""Report section IV.A.1 (Fig. 2): fit the toy signal with a rhythmic DMP.

K = 20 von Mises basis functions, alpha_z = 4, beta_z = 1; the DMP starts at y = 0
(at rest, phase 0) and is compared with y*(t) after its transient.

    python scripts/toy_fit.py --out runs/toy_fit
"""

from __future__ import annotations

if __name__ == "__main__":  # before anything starts JAX's backends, as jaxdmp-train does
    from jaxdmp.cpu import accelerate_cpu

    accelerate_cpu()

import argparse
import json
import os

import jax
import jax.numpy as jnp
import numpy as np

import jaxdmp
from jaxdmp.tasks.toy import REPORT_TAU, TAU, toy_signal

DMP = jaxdmp.RhythmicDMP(n_basis=20, alpha_z=4.0, beta_z=1.0)


def fit_and_rollout(tau: float, duration: float, dt: float, method: str):
    """Fit one 2 pi tau period of the demo, roll out from y = 0; returns (traj, params)."""
    n = round(2 * np.pi * tau / dt)
    t = jnp.arange(n) * dt
    y, yd, ydd = toy_signal(t)
    params = jaxdmp.fit(DMP, t, y[:, None], yd[:, None], ydd[:, None], method=method, tau=tau)
    state0 = jaxdmp.initial_state(DMP, params, y=jnp.zeros(1))
    traj = jaxdmp.rollout(DMP, params, n_steps=round(duration / dt), dt=dt, method="rk4",
                          state0=state0)
    return traj, params


def rmse_after(traj, transient: float):
    y, yd, _ = toy_signal(traj.t)
    keep = traj.t >= transient
    pos = float(jnp.sqrt(jnp.mean((traj.y[keep, 0] - y[keep]) ** 2)))
    vel = float(jnp.sqrt(jnp.mean((traj.yd[keep, 0] - yd[keep]) ** 2)))
    return pos, vel


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="runs/toy_fit", help="output folder")
    ap.add_argument("--method", default="ridge", choices=["lwr", "ridge"])
    ap.add_argument("--dt", type=float, default=1e-3)
    ap.add_argument("--duration", type=float, default=5.0, help="rollout length, s")
    ap.add_argument("--transient", type=float, default=1.0, help="ignored start, s")
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)

    rows = []
    for label, tau in (("period-matched tau = 1/(2 pi)", float(TAU)),
                       ("report's tau = 0.1952", REPORT_TAU)):
        for method in sorted({args.method, "lwr"}):
            traj, _ = fit_and_rollout(tau, args.duration, args.dt, method)
            pos, vel = rmse_after(traj, args.transient)
            rows.append(dict(tau=tau, label=label, method=method, rmse_y=pos, rmse_yd=vel))
            if tau == float(TAU) and method == args.method:
                best = traj
    print(f"{'tau':>8} {'method':>6} {'RMSE y':>10} {'RMSE dy':>10}  (t >= {args.transient} s)")
    for r in rows:
        print(f"{r['tau']:8.4f} {r['method']:>6} {r['rmse_y']:10.2e} {r['rmse_yd']:10.2e}  {r['label']}")
    with open(os.path.join(args.out, "toy_fit.json"), "w") as f:
        json.dump(dict(rows=rows, n_basis=DMP.n_basis, alpha_z=DMP.alpha_z, beta_z=DMP.beta_z,
                       dt=args.dt, duration=args.duration, transient=args.transient), f, indent=2)
    plot(best, os.path.join(args.out, "toy_fit.png"))


def plot(traj, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.asarray(traj.t)
    keep = t <= 3.0
    y, yd, _ = (np.asarray(a) for a in toy_signal(traj.t))
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.2))
    panels = ((axes[0], y, traj.y[:, 0], "y"), (axes[1], yd, traj.yd[:, 0], "dy/dt"))
    for ax, target, dmp, name in panels:
        ax.plot(t[keep], target[keep], "k--", lw=1.5, label="target y*")
        ax.plot(t[keep], np.asarray(dmp)[keep], "C0", lw=1.2, label="rhythmic DMP (from y = 0)")
        ax.set_xlabel("t [s]")
        ax.set_ylabel(name)
    axes[0].legend(loc="lower right", fontsize=8)
    fig.suptitle("Toy fit: K = 20, alpha_z = 4, beta_z = 1, tau = 1/(2 pi) s")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    print(f"wrote {path}")


if __name__ == "__main__":
    jax.config.update("jax_platforms", "cpu")
    main()
