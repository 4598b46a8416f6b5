"""The via-point task: dmpbbo's classic benchmark for policy improvement of DMPs.

A 2-D discrete DMP moves from ``(0, 0)`` to ``(1, 1)`` in ``tau = 1 s``, starting from
its fit to a minimum-jerk demonstration (a straight line). It must pass the via-point
``(0.4, 0.7)`` at ``t = 0.3 tau``, with as little acceleration as it can (dmpbbo's
``TaskViapoint``, with its default acceleration weight, and the via-point and its time
of dmpbbo's Matlab example)::

    cost = |y(0.3 tau) - v| + 1e-4 sum_t |ydd(t)|^2 / n_t

over an Euler rollout of ``1.5 tau`` in steps of 10 ms (dmpbbo integrates its DMPs
half a duration past ``tau`` too). CMA-ES searches the 20 weights. The criterion: the
via-point error of the reported parameters (the CMA-ES mean) below 1 cm.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from jaxdmp.dmp import DiscreteDMP, DiscreteParams, fit, rollout
from jaxdmp.training.task import Task

VIAPOINT = (0.4, 0.7)
TIME_RATIO = 0.3  # the via-point's time, in durations
ACCELERATION_WEIGHT = 1e-4
CRITERION_M = 0.01
DMP = DiscreteDMP(n_basis=10)


def min_jerk(tau: float = 1.0, n: int = 101) -> tuple[np.ndarray, np.ndarray]:
    """The demonstration: t (n,) s and a straight minimum-jerk line (n, 2) from the
    origin to (1, 1)."""
    t = np.linspace(0.0, tau, n)
    s = t / tau
    return t, np.outer(10 * s**3 - 15 * s**4 + 6 * s**5, [1.0, 1.0])


def initial_params(tau: float = 1.0) -> DiscreteParams:
    """The DMP fitted to :func:`min_jerk`."""
    t, y = min_jerk(tau)
    return fit(DMP, t, y, method="ridge")


def make_task(tau: float = 1.0, dt: float = 0.01, init: str = "minjerk"):
    """The task for :func:`jaxdmp.train` and ``jaxdmp-train --env viapoint``
    (``init``: "minjerk", the fit, or "zeros", zero weights)."""
    if init not in ("minjerk", "zeros"):
        raise ValueError(f"init must be 'minjerk' or 'zeros'; got {init!r}")
    base = initial_params(tau)
    if init == "zeros":
        base = base._replace(weights=jnp.zeros_like(base.weights))
    n_steps = int(round(1.5 * tau / dt))
    k = int(round(TIME_RATIO * tau / dt))
    via = jnp.asarray(VIAPOINT, base.goal.dtype)

    def parts(w):
        tr = rollout(DMP, base._replace(weights=w), n_steps=n_steps, dt=dt)
        error = jnp.linalg.norm(tr.y[k] - via)
        acceleration = jnp.sum(tr.ydd**2) / (n_steps + 1)
        return error, acceleration, tr

    def cost(w):
        error, acceleration, _ = parts(w)
        return error + ACCELERATION_WEIGHT * acceleration

    def metrics(w):
        error, acceleration, tr = parts(w)
        return {"cost": error + ACCELERATION_WEIGHT * acceleration, "viapoint_error_m": error,
                "acceleration_cost": ACCELERATION_WEIGHT * acceleration,
                "end_error_m": jnp.linalg.norm(tr.y[-1] - base.goal)}

    def save_outputs(w, out_dir, compiler, video="mp4"):  # a plot, no video
        return [plot(base, w, n_steps, dt, k, f"{out_dir}/viapoint.png")]

    return Task(name="viapoint", x0=base.weights, cost=cost, metrics=metrics, sigma=30.0,
                describe=f"dmpbbo's via-point task: 2-D DMP through {VIAPOINT} at "
                         f"{TIME_RATIO} tau, Euler dt {dt}, init={init}",
                save_outputs=save_outputs,
                criterion=lambda m: m["viapoint_error_m"] < CRITERION_M, final="mean",
                cache_key=("viapoint", tau, dt, init))


def plot(base: DiscreteParams, weights, n_steps: int, dt: float, k: int, path: str) -> str:
    """The paths before (the initial weights) and after (``weights``) training, with the
    via-point; skipped without matplotlib. Returns ``path``."""
    try:
        from matplotlib.figure import Figure  # no pyplot: matplotlib's backend stays as it is
    except ImportError:
        return path

    before = rollout(DMP, base, n_steps=n_steps, dt=dt)
    after = rollout(DMP, base._replace(weights=jnp.asarray(weights)), n_steps=n_steps, dt=dt)
    fig = Figure(figsize=(9, 3.8))
    axes = fig.subplots(1, 2)
    for tr, name, style in ((before, "before", "--"), (after, "after", "-")):
        axes[0].plot(tr.y[:, 0], tr.y[:, 1], style, label=name)
        axes[0].plot(*np.asarray(tr.y[k]), "o", ms=4, color=axes[0].lines[-1].get_color())
        axes[1].plot(tr.t, np.linalg.norm(np.asarray(tr.ydd), axis=-1), style, label=name)
    axes[0].plot(*VIAPOINT, "kx", ms=10, mew=2, label=f"via-point (t = {k * dt:.2f} s)")
    axes[0].set(xlabel="y0", ylabel="y1", aspect="equal", title="path")
    axes[1].set(xlabel="t (s)", ylabel="|ydd|", title="acceleration")
    for ax in axes:
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path
