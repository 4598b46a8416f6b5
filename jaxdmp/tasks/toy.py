"""The report's toy task (section IV.A): its signal in closed form and the RL task.

``y*(t) = sin(2 pi t) + 0.25 cos(4 pi t + 0.77) + 0.1 sin(6 pi t + 3.0)``, period 1 s.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxdmp.dmp import RhythmicDMP, fit, initial_state, rollout
from jaxdmp.training.task import Task

#: Period of the toy signal, seconds.
PERIOD = 1.0
#: DMP time scale whose limit cycle has the toy's period (tau dphi = 1: T = 2 pi tau).
TAU = PERIOD / (2.0 * jnp.pi)
#: The report's value; under tau dphi = 1 it gives a 1.2265 s period (see README).
REPORT_TAU = 0.1952

_TERMS = ((1.0, 2 * jnp.pi, 0.0, "sin"), (0.25, 4 * jnp.pi, 0.77, "cos"),
          (0.1, 6 * jnp.pi, 3.0, "sin"))


def toy_signal(t):
    """Position, velocity and acceleration of y*(t); each shaped like ``t``."""
    t = jnp.asarray(t)
    y = yd = ydd = jnp.zeros_like(t)
    for a, w, p, kind in _TERMS:
        phase = w * t + p
        s, c = jnp.sin(phase), jnp.cos(phase)
        if kind == "sin":
            y, yd, ydd = y + a * s, yd + a * w * c, ydd - a * w**2 * s
        else:
            y, yd, ydd = y + a * c, yd - a * w * s, ydd - a * w**2 * c
    return y, yd, ydd


TOY_DMP = RhythmicDMP(n_basis=20, alpha_z=4.0, beta_z=1.0)


def make_task(horizon: float = 2.0, dt: float = 5e-3, init: str = "imitation",
             key: jax.Array | None = None) -> Task:
    """Report IV.A.2: ``J = sum_n 1 (y* - y)^2 + 0.1 (dy* - dy)^2`` over the rollout.

    The rhythmic DMP (K = 20, alpha_z = 4, beta_z = 1, tau = 1/(2 pi)) starts at rest
    at y = 0 and runs ``horizon`` seconds with RK4 at ``dt``; the sum runs over its
    ``horizon / dt + 1`` samples. Parameters: the 20 weights, shape (1, 20). ``init``:
    "imitation" starts from the LWR fit of one period (report eqs. 6-7), "random"
    from normal weights with the fit's spread.
    """
    n_steps = round(horizon / dt)
    t_demo = jnp.arange(200) / 200.0
    y, yd, ydd = toy_signal(t_demo)
    fitted = fit(TOY_DMP, t_demo, y[:, None], yd[:, None], ydd[:, None], method="lwr",
                        tau=float(TAU))
    if init == "random":
        key = jax.random.key(0) if key is None else key
        x0 = jnp.std(fitted.weights) * jax.random.normal(key, fitted.weights.shape)
    elif init == "imitation":
        x0 = fitted.weights
    else:
        raise ValueError(f"init must be 'imitation' or 'random'; got {init!r}")
    target_y, target_yd, _ = toy_signal(jnp.arange(n_steps + 1) * dt)

    def trajectory(w):
        p = fitted._replace(weights=w)
        state0 = initial_state(TOY_DMP, p, y=jnp.zeros(1))
        return rollout(TOY_DMP, p, n_steps=n_steps, dt=dt, method="rk4", state0=state0)

    def errors(w):
        traj = trajectory(w)
        return traj.y[:, 0] - target_y, traj.yd[:, 0] - target_yd

    def cost(w):
        ey, eyd = errors(w)
        return jnp.sum(ey**2) + 0.1 * jnp.sum(eyd**2)

    def metrics(w):
        ey, eyd = errors(w)
        return {"cost": cost(w), "rmse_y": jnp.sqrt(jnp.mean(ey**2)),
                "rmse_yd": jnp.sqrt(jnp.mean(eyd**2))}

    return Task(name="toy", x0=x0, cost=cost, metrics=metrics, sigma=0.5,
                describe=f"toy rhythmic fit by RL, {n_steps} RK4 steps of {dt} s, init={init}",
                cache_key=("toy", horizon, dt, init))
