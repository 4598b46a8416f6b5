"""Integration of DMPs over time: a one-step function and an open-loop rollout.

Both are pure, jitted, and batch over any leading dimensions of the parameters
(weights, goals, starts, time scales): a batch of B parameter sets gives B rollouts
in one call. Both are differentiable (``jax.grad`` through ``lax.scan``).
"""

from __future__ import annotations

import functools
from typing import Literal, NamedTuple

import jax
import jax.numpy as jnp

from jaxdmp import checks
from jaxdmp.dmp import DMP, DMPState, Params, derivatives, initial_state, scaled_acceleration

Array = jnp.ndarray
Method = Literal["euler", "rk4"]
METHODS = ("euler", "rk4")
TWO_PI = 2.0 * jnp.pi


class Trajectory(NamedTuple):
    """An integrated DMP, ``n_steps + 1`` samples including the initial state.

    Attributes
    ----------
    t : array, shape (n_steps + 1,)
        Time in seconds from the start of the rollout.
    y, yd, ydd : array, shape (..., n_steps + 1, n_dofs)
        Position, velocity (units/s) and acceleration (units/s^2).
    phase : array, shape (..., n_steps + 1)
        Canonical phase: x (discrete) or phi in [0, 2 pi) (rhythmic).
    """

    t: Array
    y: Array
    yd: Array
    ydd: Array
    phase: Array


def _advance(state: DMPState, rate: DMPState, dt) -> DMPState:
    return jax.tree.map(lambda s, r: s + dt * r, state, rate)


def _step(dmp: DMP, params: Params, state: DMPState, dt, method: str, rate=None) -> DMPState:
    f = functools.partial(derivatives, dmp, params)
    k1 = f(state) if rate is None else rate
    if method == "euler":
        new = _advance(state, k1, dt)
    else:
        k2 = f(_advance(state, k1, dt / 2))
        k3 = f(_advance(state, k2, dt / 2))
        k4 = f(_advance(state, k3, dt))
        new = jax.tree.map(
            lambda s, a, b, c, d: s + dt / 6 * (a + 2 * b + 2 * c + d), state, k1, k2, k3, k4
        )
    if dmp.kind == "rhythmic":
        new = new._replace(phase=jnp.mod(new.phase, TWO_PI))
    return new


@functools.partial(jax.jit, static_argnames=("dmp", "method"))
def _step_jit(dmp, params, state, dt, method):
    return _step(dmp, params, state, dt, method)


def step(dmp: DMP, params: Params, state: DMPState, dt: float, method: Method = "euler"):
    """Advance the DMP by one step of ``dt`` seconds (closed-loop use).

    The state may be changed between calls (a measured position, a push, a phase
    reset on foot contact); the DMP's attractor dynamics pull it back.

    Parameters
    ----------
    dmp : DiscreteDMP or RhythmicDMP
    params : DiscreteParams or RhythmicParams, leading batch dims ``...``
    state : DMPState, leading batch dims broadcastable with ``params``
    dt : float, seconds
    method : {"euler", "rk4"}

    Returns
    -------
    DMPState, the state at ``t + dt``.
    """
    checks.check_params(dmp, params)
    checks.check_method(method, METHODS)
    checks.check_positive("dt", dt)
    return _step_jit(dmp, params, state, dt, method)


@functools.partial(jax.jit, static_argnames=("dmp", "n_steps", "method"))
def _rollout(dmp, params, state0, dt, n_steps, method, perturbation):
    tau = jnp.asarray(params.tau)[..., None]

    def body(state, push):
        rate = derivatives(dmp, params, state)
        new = _step(dmp, params, state, dt, method, rate=rate)
        if push is not None:
            new = new._replace(y=new.y + push)
        return new, (state, rate.z)

    final, (states, dz) = jax.lax.scan(body, state0, perturbation, length=n_steps)
    dz_final = scaled_acceleration(dmp, params, final) / tau
    y = jnp.concatenate([states.y, final.y[None]], axis=0)
    z = jnp.concatenate([states.z, final.z[None]], axis=0)
    dz = jnp.concatenate([dz, dz_final[None]], axis=0)
    phase = jnp.concatenate([states.phase, final.phase[None]], axis=0)
    tau_t = tau[None]
    return Trajectory(
        t=jnp.arange(n_steps + 1, dtype=y.dtype) * dt,
        y=jnp.moveaxis(y, 0, -2),
        yd=jnp.moveaxis(z / tau_t, 0, -2),
        ydd=jnp.moveaxis(dz / tau_t, 0, -2),
        phase=jnp.moveaxis(phase, 0, -1),
    )


def rollout(
    dmp: DMP,
    params: Params,
    *,
    n_steps: int,
    dt: float,
    method: Method = "euler",
    state0: DMPState | None = None,
    perturbation: Array | None = None,
) -> Trajectory:
    """Integrate the DMP open loop for ``n_steps`` steps of ``dt`` seconds.

    Parameters
    ----------
    dmp : DiscreteDMP or RhythmicDMP
        Static settings; one compile per (dmp, n_steps, method, shapes).
    params : DiscreteParams or RhythmicParams
        Any leading batch dimensions ``...`` (broadcast across fields).
    n_steps : int
        Number of integration steps; the trajectory has ``n_steps + 1`` samples.
    dt : float
        Step in seconds (traced: changing it does not recompile).
    method : {"euler", "rk4"}
    state0 : DMPState, optional
        Initial state; defaults to :func:`jaxdmp.initial_state`.
    perturbation : array, shape (n_steps, ..., n_dofs), optional
        Displacement added to the position right after each step (a push).

    Returns
    -------
    Trajectory, with ``y``, ``yd``, ``ydd`` of shape (..., n_steps + 1, n_dofs).
    """
    checks.check_params(dmp, params)
    checks.check_method(method, METHODS)
    checks.check_positive("dt", dt)
    if not (isinstance(n_steps, int) and n_steps >= 1):
        raise ValueError(f"n_steps must be a positive int; got {n_steps!r}")
    if state0 is None:
        state0 = initial_state(dmp, params)
    if perturbation is not None:
        perturbation = jnp.asarray(perturbation)
        if perturbation.shape[:1] != (n_steps,) or perturbation.shape[-1] != params.goal.shape[-1]:
            raise ValueError(
                "perturbation must have shape (n_steps, ..., n_dofs) = "
                f"({n_steps}, ..., {params.goal.shape[-1]}); got {perturbation.shape}"
            )
    return _rollout(dmp, params, state0, dt, n_steps, method, perturbation)
