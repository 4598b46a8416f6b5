"""Discrete DMPs that end in motion (Kober et al. 2010; Muelling et al. 2013).

The goal moves: over the movement's duration ``tau`` it follows the fifth-order
polynomial ``g_t`` from the start ``y0`` (at rest) to the goal ``g`` with the goal
velocity ``gd`` (and no acceleration), and then stays at ``g``. With ``s = t / tau``,

    g_t = y0 + (g - y0) (10 s^3 - 15 s^4 + 6 s^5) + tau gd (-4 s^3 + 7 s^4 - 3 s^5)

and the transformation system tracks it (``z = tau dy/dt``)::

    tau dz = alpha_z (beta_z (g_t - y) + tau dg_t/dt - z) + tau^2 d^2g_t/dt^2 + f(x)
    f(x) = x sum_i w_i psi_i(x) / sum_i psi_i(x),   tau dx = -alpha_x x

so at ``t = tau``, where the forcing term has faded (``x = exp(-alpha_x)``), the
movement passes the goal with about the goal velocity: a hit or a throw. After
``tau`` it comes back to rest at ``g``. This is movement_primitives'
``DMPWithFinalVelocity`` (its tests are the reference), batched and jitted: every
parameter may carry leading batch dimensions. Integration: semi-implicit Euler (the
velocity first, then the position with the new velocity), the phase exact.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxdmp.dmp import basis, validate
from jaxdmp.dmp.fit import _lwr, _ridge, finite_difference, resample
from jaxdmp.dmp.systems import DiscreteDMP

Array = jnp.ndarray


@dataclasses.dataclass(frozen=True)
class FinalVelocityDMP:
    """Static settings (as :class:`jaxdmp.DiscreteDMP`'s, which checks them): ``n_basis``
    Gaussians per DoF, gains ``alpha_z`` and ``beta_z`` (default ``alpha_z / 4``),
    canonical decay ``alpha_x`` (default ``ln 100``), ``overlap`` of neighbouring
    Gaussians."""

    n_basis: int = 20
    alpha_z: float = 25.0
    beta_z: float | None = None
    alpha_x: float = math.log(100.0)
    overlap: float = 0.5

    kind = "final_velocity"

    def __post_init__(self):
        object.__setattr__(self, "beta_z", self._part().beta_z)

    def _part(self) -> DiscreteDMP:
        return DiscreteDMP(self.n_basis, "ijspeert2013", self.alpha_z, self.beta_z,
                           self.alpha_x, self.overlap)

    @property
    def centres(self) -> np.ndarray:
        return self._part().centres

    @property
    def widths(self) -> np.ndarray:
        return self._part().widths


class FinalVelocityParams(NamedTuple):
    """Traced parameters; leading batch dimensions ``...``.

    Attributes
    ----------
    weights : (..., n_dofs, n_basis)
    start, goal : (..., n_dofs), units
    goal_velocity : (..., n_dofs), units/s, the velocity at ``t = tau``
    tau : (...) s, the time at which the goal is passed
    """

    weights: Array
    start: Array
    goal: Array
    goal_velocity: Array
    tau: Array


class FinalVelocityTrajectory(NamedTuple):
    """``y`` and ``yd`` (..., n_steps + 1, n_dofs), ``phase`` (..., n_steps + 1)."""

    y: Array
    yd: Array
    phase: Array


def moving_goal(params: FinalVelocityParams, t: Array) -> tuple[Array, Array, Array]:
    """``(g_t, dg_t/dt, d^2g_t/dt^2)`` at times ``t`` (broadcast with the batch), each
    (..., n_dofs); the goal at rest after ``tau``."""
    tau = jnp.asarray(params.tau)[..., None]
    s = jnp.clip(jnp.asarray(t)[..., None] / tau, 0.0, 1.0)
    after = jnp.asarray(t)[..., None] > tau
    span, v = params.goal - params.start, tau * params.goal_velocity
    pos = span * (10 * s**3 - 15 * s**4 + 6 * s**5) + v * (-4 * s**3 + 7 * s**4 - 3 * s**5)
    vel = span * (30 * s**2 - 60 * s**3 + 30 * s**4) + v * (-12 * s**2 + 28 * s**3 - 15 * s**4)
    acc = span * (60 * s - 180 * s**2 + 120 * s**3) + v * (-24 * s + 84 * s**2 - 60 * s**3)
    g = jnp.where(after, params.goal, params.start + pos)
    return g, jnp.where(after, 0.0, vel / tau), jnp.where(after, 0.0, acc / tau**2)


def _forcing(dmp: FinalVelocityDMP, weights: Array, x: Array) -> Array:
    psi = basis.normalise(basis.gaussian(x, dmp.centres, dmp.widths))[..., None, :]
    return x[..., None] * jnp.einsum("...k,...k->...", psi, weights)


def scaled_acceleration(dmp: FinalVelocityDMP, params: FinalVelocityParams, t, y, z):
    """``tau dz/dt`` at time ``t`` (s) for position ``y`` and ``z = tau dy/dt``."""
    tau = jnp.asarray(params.tau)[..., None]
    g, gd, gdd = moving_goal(params, t)
    x = jnp.exp(-dmp.alpha_x * jnp.asarray(t) / jnp.asarray(params.tau))
    return (dmp.alpha_z * (dmp.beta_z * (g - y) + tau * gd - z) + tau**2 * gdd
            + _forcing(dmp, params.weights, x))


@functools.partial(jax.jit, static_argnames=("dmp", "n_steps"))
def _rollout(dmp, params, dt, n_steps):
    batch = np.broadcast_shapes(params.weights.shape[:-2], params.start.shape[:-1],
                                params.goal.shape[:-1], params.goal_velocity.shape[:-1],
                                jnp.shape(params.tau))
    shape = batch + params.start.shape[-1:]
    tau = jnp.asarray(params.tau, params.start.dtype)[..., None]
    y0 = jnp.broadcast_to(params.start, shape)
    z0 = jnp.zeros(shape, y0.dtype)

    def body(carry, k):
        y, z = carry
        t = jnp.broadcast_to(k * dt, batch)
        z = z + dt * scaled_acceleration(dmp, params, t, y, z) / tau
        y = y + dt * z / tau
        return (y, z), (y, z)

    _, (ys, zs) = jax.lax.scan(body, (y0, z0), jnp.arange(n_steps, dtype=y0.dtype))
    ys = jnp.concatenate([y0[None], ys])
    yds = jnp.concatenate([z0[None], zs]) / tau
    ts = jnp.arange(n_steps + 1, dtype=y0.dtype) * dt
    phase = jnp.exp(-dmp.alpha_x * ts / jnp.asarray(params.tau)[..., None])
    return FinalVelocityTrajectory(jnp.moveaxis(ys, 0, -2), jnp.moveaxis(yds, 0, -2),
                                   jnp.broadcast_to(phase, batch + ts.shape))


def rollout(dmp: FinalVelocityDMP, params: FinalVelocityParams, *, n_steps: int,
            dt: float) -> FinalVelocityTrajectory:
    """Integrate ``n_steps`` steps of ``dt`` s from rest at the start, jitted and batched
    over the parameters' leading dimensions."""
    if not (isinstance(n_steps, int) and n_steps >= 1):
        raise ValueError(f"n_steps must be a positive int; got {n_steps!r}")
    validate.positive("dt", dt)
    validate.step_size(dmp, params.tau, dt, "euler")
    for name in FinalVelocityParams._fields:
        validate.finite(name, getattr(params, name))
    if params.weights.shape[-1] != dmp.n_basis:
        raise ValueError(f"weights must have shape (..., n_dofs, {dmp.n_basis}); got "
                         f"{params.weights.shape}")
    return _rollout(dmp, params, jnp.asarray(dt, params.start.dtype), n_steps)


def _fit_one(dmp, method, ridge, t, y, start, goal, goal_velocity, tau):
    """One demonstration: t (n,), y (n, D); None fields from the demo."""
    ts, ys = resample(t, y, t.shape[0])
    dt = ts[1] - ts[0]
    yd = finite_difference(ys, dt)
    ydd = finite_difference(yd, dt)
    params = FinalVelocityParams(
        jnp.zeros((y.shape[-1], dmp.n_basis), y.dtype),
        ys[0] if start is None else start, ys[-1] if goal is None else goal,
        yd[-1] if goal_velocity is None else goal_velocity,
        ts[-1] - ts[0] if tau is None else tau)
    rel = ts - ts[0]
    g, gd, gdd = moving_goal(params, rel)  # (n, D)
    target = (params.tau**2 * ydd - dmp.alpha_z * (dmp.beta_z * (g - ys)
                                                   + params.tau * (gd - yd))
              - params.tau**2 * gdd)
    x = jnp.exp(-dmp.alpha_x * rel / params.tau)
    psi = jnp.broadcast_to(basis.gaussian(x, dmp.centres, dmp.widths)[:, None, :],
                           target.shape + (dmp.n_basis,))
    scale = jnp.broadcast_to(x[:, None], target.shape)
    w = _lwr(psi, scale, target) if method == "lwr" else _ridge(psi, scale, target, ridge)
    return params._replace(weights=w)


def fit(dmp: FinalVelocityDMP, t, y, *, method: str = "ridge", tau=None, goal=None,
        goal_velocity=None, start=None, ridge: float = 1e-6) -> FinalVelocityParams:
    """Fit one or many demonstrations that may end in motion.

    Parameters
    ----------
    t : (n,) s, increasing; y : (..., n, n_dofs), a batch of demonstrations in the
        leading axes (resampled onto a uniform grid of n points)
    method : "ridge" or "lwr" (:func:`jaxdmp.fit`)
    tau : default ``t[-1] - t[0]``, the time of the last sample
    goal, goal_velocity, start : (..., n_dofs); default the last position, the last
        velocity (finite differences) and the first position
    """
    t = jnp.asarray(t, jnp.zeros(()).dtype)
    y = jnp.asarray(y, t.dtype)
    if t.ndim != 1 or y.ndim < 2 or y.shape[-2] != t.shape[0] or t.shape[0] < 3:
        raise ValueError(f"t must be (n,) with n >= 3 and y (..., n, n_dofs); got {t.shape} "
                         f"and {y.shape}")
    validate.finite("y", y)
    if method not in ("ridge", "lwr"):
        raise ValueError(f"method must be 'ridge' or 'lwr'; got {method!r}")
    batch, n_dofs = y.shape[:-2], y.shape[-1]

    def flat(a, k):  # (..., k trailing dims) -> (batch, ...) or None
        if a is None:
            return None
        a = jnp.broadcast_to(jnp.asarray(a, t.dtype), batch + (n_dofs,) * k)
        return a.reshape((-1,) + a.shape[len(batch):])

    one = functools.partial(_fit_one, dmp, method, ridge)
    out = jax.vmap(one, in_axes=(None, 0, 0, 0, 0, 0))(
        t, y.reshape((-1,) + y.shape[-2:]), flat(start, 1), flat(goal, 1),
        flat(goal_velocity, 1), flat(tau, 0))
    return jax.tree.map(lambda a: a.reshape(batch + a.shape[1:]), out)
