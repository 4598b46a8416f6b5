"""Cartesian pose DMPs: a position (3) and an orientation as a unit quaternion (4).

Both parts share one canonical system ``tau dx = -alpha_x x``. The position part is the
discrete DMP (:class:`jaxdmp.DiscreteDMP`, either formulation). The orientation part is
Ude et al. (2014)'s quaternion DMP: with the orientation error
``e(q) = 2 log(g * conj(q))`` (a rotation vector, rad) and ``eta = tau omega`` (omega
the angular velocity, rad/s, in the world frame),

``"ijspeert2013"`` (Ude et al. 2014, eq. 16-18)::

    tau d eta = alpha_z (beta_z e(q) - eta) + x e(q0) sum_i w_i psi_i / sum_i psi_i

``"pastor2009"``::

    tau d eta = K e(q) - D eta - K e(q0) x + K x sum_i w_i psi_i / sum_i psi_i

and ``tau dq = 1/2 eta * q``. This is the discrete DMP's transformation system on the
pseudo-position ``-e(q)`` with goal 0 and start ``-e(q0)``, so the orientation part
reuses the discrete DMP's dynamics and its fit. A quaternion and its negative are the
same orientation: ``e`` takes the shorter rotation, so ``g`` and ``-g`` are the same
goal. Quaternions are ``(w, x, y, z)``.

Integration: semi-implicit Euler, as movement_primitives' ``CartesianDMP`` (velocities
first, then positions with the new velocities; the orientation advanced by the
quaternion exponential and renormalised, so it stays on the unit sphere to round-off
over any number of steps), with the phase exact,
``x(t) = exp(-alpha_x t / tau)``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxdmp.dmp import validate
from jaxdmp.dmp.fit import FitMethod
from jaxdmp.dmp.fit import fit as fit_discrete
from jaxdmp.dmp.systems import (
    DiscreteDMP,
    DiscreteParams,
    DMPState,
    Formulation,
    scaled_acceleration,
)

Array = jnp.ndarray


# --- unit quaternions (w, x, y, z), batched over leading axes -------------------------

def quat_multiply(a: Array, b: Array) -> Array:
    """Hamilton product ``a * b``, shapes (..., 4)."""
    aw, ax, ay, az = jnp.moveaxis(a, -1, 0)
    bw, bx, by, bz = jnp.moveaxis(b, -1, 0)
    return jnp.stack([aw * bw - ax * bx - ay * by - az * bz,
                      aw * bx + ax * bw + ay * bz - az * by,
                      aw * by - ax * bz + ay * bw + az * bx,
                      aw * bz + ax * by - ay * bx + az * bw], axis=-1)


def quat_conjugate(q: Array) -> Array:
    """``conj(q)``: the inverse rotation of a unit quaternion, (..., 4)."""
    return q * jnp.asarray([1.0, -1.0, -1.0, -1.0], q.dtype)


def quat_exp(v: Array) -> Array:
    """The unit quaternion of the rotation vector ``v`` (..., 3) rad: a rotation by
    ``|v|`` about ``v / |v|`` (``exp(v / 2)``), (..., 4)."""
    angle = jnp.sqrt(jnp.sum(v * v, axis=-1, keepdims=True))
    half = 0.5 * angle
    # sin(|v|/2) / |v|, smooth at 0 (its Taylor series there)
    safe = jnp.where(angle > 1e-6, angle, 1.0)
    k = jnp.where(angle > 1e-6, jnp.sin(half) / safe, 0.5 - angle**2 / 48.0)
    return jnp.concatenate([jnp.cos(half), k * v], axis=-1)


def quat_log(q: Array) -> Array:
    """The rotation vector (rad) of a unit quaternion, ``2 log(q)``, taking the shorter
    rotation (``q`` and ``-q`` give the same vector, of norm at most pi), (..., 3)."""
    q = jnp.where(q[..., :1] < 0, -q, q)
    w, v = q[..., 0:1], q[..., 1:]
    s = jnp.sqrt(jnp.sum(v * v, axis=-1, keepdims=True))
    safe = jnp.where(s > 1e-6, s, 1.0)
    # 2 atan2(s, w) / s, smooth at s = 0 (w = 1 there)
    k = jnp.where(s > 1e-6, 2.0 * jnp.arctan2(s, w) / safe, 2.0 / w * (1.0 - s**2 / 3.0))
    return k * v


def orientation_error(goal: Array, q: Array) -> Array:
    """``e = 2 log(goal * conj(q))``: the rotation vector (rad) that takes ``q`` to
    ``goal``, (..., 3)."""
    return quat_log(quat_multiply(goal, quat_conjugate(q)))


def quat_continuous(q: Array) -> Array:
    """Flip the signs of a quaternion sequence (..., n, 4) so that consecutive ones lie
    in the same hemisphere (the same rotations, no jumps between q and -q)."""
    def body(prev, cur):
        cur = jnp.where(jnp.sum(prev * cur, axis=-1, keepdims=True) < 0, -cur, cur)
        return cur, cur

    seq = jnp.moveaxis(q, -2, 0)
    _, out = jax.lax.scan(body, seq[0], seq)
    return jnp.moveaxis(out, 0, -2)


# --- the model --------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class CartesianDMP:
    """Static settings of a Cartesian pose DMP (the same for both parts).

    Parameters
    ----------
    n_basis : Gaussian basis functions per dimension
    formulation : {"ijspeert2013", "pastor2009"} (module docstring)
    alpha_z, beta_z, alpha_x, overlap : as :class:`jaxdmp.DiscreteDMP`'s
    """

    n_basis: int = 20
    formulation: Formulation = "ijspeert2013"
    alpha_z: float = 25.0
    beta_z: float | None = None
    alpha_x: float = math.log(100.0)
    overlap: float = 0.5

    kind = "cartesian"

    def __post_init__(self):
        part = DiscreteDMP(self.n_basis, self.formulation, self.alpha_z, self.beta_z,
                           self.alpha_x, self.overlap)  # checks the settings
        object.__setattr__(self, "beta_z", part.beta_z)

    @property
    def part(self) -> DiscreteDMP:
        """The discrete DMP that both the position and the orientation part run."""
        return DiscreteDMP(self.n_basis, self.formulation, self.alpha_z, self.beta_z,
                           self.alpha_x, self.overlap)


class CartesianParams(NamedTuple):
    """Traced parameters; any leading batch dimensions ``...``.

    Attributes
    ----------
    weights : (..., 6, n_basis), the position's three rows, then the orientation's
    start, goal : (..., 3) m
    q_start, q_goal : (..., 4) unit quaternions (w, x, y, z)
    tau : (...) s, the movement's duration (``x(tau) = exp(-alpha_x)``)
    """

    weights: Array
    start: Array
    goal: Array
    q_start: Array
    q_goal: Array
    tau: Array


class PoseState(NamedTuple):
    """State of a Cartesian DMP; leading batch dimensions ``...``.

    Attributes
    ----------
    y : (..., 3) position, m
    z : (..., 3) ``tau dy/dt``, m
    q : (..., 4) orientation, unit quaternion
    eta : (..., 3) ``tau omega``, rad
    phase : (...) x in (0, 1]
    """

    y: Array
    z: Array
    q: Array
    eta: Array
    phase: Array


class PoseTrajectory(NamedTuple):
    """A rollout, every field with a time axis of ``n_steps + 1`` before the last.

    Attributes
    ----------
    y, yd : (..., n + 1, 3) position (m) and velocity (m/s)
    q : (..., n + 1, 4) orientation
    omega : (..., n + 1, 3) angular velocity, rad/s
    phase : (..., n + 1)
    """

    y: Array
    yd: Array
    q: Array
    omega: Array
    phase: Array


def cartesian_params(weights, start, goal, q_start, q_goal, tau) -> CartesianParams:
    """Build :class:`CartesianParams` from array-likes (the quaternions normalised)."""
    dtype = jnp.zeros(()).dtype
    weights, start, goal, q_start, q_goal, tau = (
        jnp.asarray(a, dtype) for a in (weights, start, goal, q_start, q_goal, tau))
    unit = functools.partial(jnp.linalg.norm, axis=-1, keepdims=True)
    return CartesianParams(weights, start, goal, q_start / unit(q_start), q_goal / unit(q_goal),
                           tau)


def initial_state(dmp: CartesianDMP, params: CartesianParams) -> PoseState:
    """At rest at the start pose, phase 1 (shapes broadcast to the batch)."""
    batch = np.broadcast_shapes(params.weights.shape[:-2], params.start.shape[:-1],
                                params.goal.shape[:-1], params.q_start.shape[:-1],
                                params.q_goal.shape[:-1], jnp.shape(params.tau))
    dtype = params.start.dtype
    zeros = jnp.zeros(batch + (3,), dtype)
    return PoseState(y=jnp.broadcast_to(params.start, batch + (3,)), z=zeros,
                     q=jnp.broadcast_to(params.q_start, batch + (4,)), eta=zeros,
                     phase=jnp.ones(batch, dtype))


def _parts(params: CartesianParams, state: PoseState):
    """The two discrete DMPs: (params, state) of the position and of the orientation's
    pseudo-position ``-e(q)`` (goal 0, start ``-e(q0)``)."""
    pos = DiscreteParams(params.weights[..., :3, :], params.start, params.goal, params.tau)
    e0 = orientation_error(params.q_goal, params.q_start)
    rot = DiscreteParams(params.weights[..., 3:, :], -e0, jnp.zeros_like(e0), params.tau)
    e = orientation_error(params.q_goal, state.q)
    return (pos, DMPState(state.y, state.z, state.phase),
            rot, DMPState(-e, state.eta, state.phase))


def accelerations(dmp: CartesianDMP, params: CartesianParams, state: PoseState):
    """``(tau dz/dt, tau d eta/dt)``, each (..., 3)."""
    pos, ps, rot, rs = _parts(params, state)
    return scaled_acceleration(dmp.part, pos, ps), scaled_acceleration(dmp.part, rot, rs)


@functools.partial(jax.jit, static_argnames=("dmp",))
def step(dmp: CartesianDMP, params: CartesianParams, state: PoseState, dt) -> PoseState:
    """One semi-implicit Euler step of ``dt`` s (module docstring), jitted; the state
    may be changed between calls (closed-loop use)."""
    tau = jnp.asarray(params.tau, state.y.dtype)[..., None]
    acc_p, acc_r = accelerations(dmp, params, state)
    z = state.z + dt * acc_p / tau
    eta = state.eta + dt * acc_r / tau
    q = quat_multiply(quat_exp(dt * eta / tau), state.q)
    q = q / jnp.linalg.norm(q, axis=-1, keepdims=True)  # no round-off drift off the sphere
    phase = state.phase * jnp.exp(-dmp.alpha_x * dt / tau[..., 0])
    return PoseState(y=state.y + dt * z / tau, z=z, q=q, eta=eta, phase=phase)


@functools.partial(jax.jit, static_argnames=("dmp", "n_steps"))
def _rollout(dmp, params, state0, dt, n_steps):
    def body(s, _):
        s = step(dmp, params, s, dt)
        return s, s

    _, path = jax.lax.scan(body, state0, None, length=n_steps)
    states = jax.tree.map(lambda a, b: jnp.concatenate([a[None], b]), state0, path)
    tau = jnp.asarray(params.tau, state0.y.dtype)[..., None]

    def time_axis(a, k):  # (n + 1, ..., k) -> (..., n + 1, k)
        return jnp.moveaxis(a, 0, -1 - k) if k else jnp.moveaxis(a, 0, -1)

    return PoseTrajectory(y=time_axis(states.y, 1), yd=time_axis(states.z / tau, 1),
                          q=time_axis(states.q, 1), omega=time_axis(states.eta / tau, 1),
                          phase=time_axis(states.phase, 0))


def rollout(dmp: CartesianDMP, params: CartesianParams, *, n_steps: int, dt: float,
            state0: PoseState | None = None) -> PoseTrajectory:
    """Integrate ``n_steps`` steps of ``dt`` s from ``state0`` (default: at rest at the
    start pose), jitted (one compile per ``dmp``, ``n_steps`` and shapes) and batched
    over the parameters' leading dimensions.

    Returns
    -------
    PoseTrajectory, fields (..., n_steps + 1, 3 or 4)
    """
    if not (isinstance(n_steps, int) and n_steps >= 1):
        raise ValueError(f"n_steps must be a positive int; got {n_steps!r}")
    validate.positive("dt", dt)
    validate.step_size(dmp.part, params.tau, dt, "euler")
    for name in ("start", "goal", "q_start", "q_goal", "weights"):
        validate.finite(name, getattr(params, name))
    if params.weights.shape[-2:] != (6, dmp.n_basis):
        raise ValueError(f"weights must have shape (..., 6, {dmp.n_basis}); got "
                         f"{params.weights.shape}")
    state0 = initial_state(dmp, params) if state0 is None else state0
    return _rollout(dmp, params, state0, jnp.asarray(dt, state0.y.dtype), n_steps)


def angular_velocity(t: Array, q: Array) -> Array:
    """World-frame angular velocity (rad/s) of a quaternion sequence q (..., n, 4) at
    times t (n,): central differences ``e(q_{k+1}, q_{k-1}) / (t_{k+1} - t_{k-1})``,
    one-sided at the ends (``numpy.gradient``'s rule), (..., n, 3)."""
    nxt = jnp.concatenate([q[..., 1:, :], q[..., -1:, :]], axis=-2)
    prv = jnp.concatenate([q[..., :1, :], q[..., :-1, :]], axis=-2)
    tn = jnp.concatenate([t[..., 1:], t[..., -1:]], axis=-1)
    tp = jnp.concatenate([t[..., :1], t[..., :-1]], axis=-1)
    return orientation_error(nxt, prv) / (tn - tp)[..., None]


def fit(dmp: CartesianDMP, t, y, q, *, method: FitMethod = "ridge", tau=None,
        goal=None, start=None, q_goal=None, q_start=None, n_samples: int | None = None,
        ridge: float = 1e-6) -> CartesianParams:
    """Fit a Cartesian DMP to demonstrated poses.

    Parameters
    ----------
    t : (n,) s, increasing
    y : (..., n, 3) positions, m; leading dimensions are a batch of demonstrations
    q : (..., n, 4) orientations, unit quaternions (signs may flip: made continuous)
    method : "lwr", "ridge" or "gradient" (:func:`jaxdmp.fit`; "gradient" refines the
        position part only)
    tau : duration, default ``t[-1] - t[0]``
    goal, start, q_goal, q_start : default the demonstration's last and first poses
    """
    t = jnp.asarray(t, jnp.zeros(()).dtype)
    y = jnp.asarray(y, t.dtype)
    q = jnp.asarray(q, t.dtype)
    if y.shape[-1] != 3 or q.shape[-1] != 4 or y.shape[:-1] != q.shape[:-1]:
        raise ValueError(f"y must be (..., n, 3) and q (..., n, 4) with the same (..., n); "
                         f"got {y.shape} and {q.shape}")
    validate.finite("q", q)
    q = quat_continuous(q / jnp.linalg.norm(q, axis=-1, keepdims=True))
    q_goal = q[..., -1, :] if q_goal is None else jnp.asarray(q_goal, t.dtype)
    q_start = q[..., 0, :] if q_start is None else jnp.asarray(q_start, t.dtype)
    part = dmp.part
    kw = dict(method=method, tau=tau, n_samples=n_samples, ridge=ridge)
    pos = fit_discrete(part, t, y, goal=goal, start=start, **kw)
    # the orientation's pseudo-position -e(q), its velocity -de/dt = omega
    e = orientation_error(q_goal[..., None, :], q)
    omega = angular_velocity(t, q)
    e0 = orientation_error(q_goal, q_start)
    rot = fit_discrete(part, t, -e, yd=omega, goal=jnp.zeros_like(e0), start=-e0,
                     **dict(kw, method="ridge" if method == "gradient" else method))
    return CartesianParams(jnp.concatenate([pos.weights, rot.weights], axis=-2), pos.start,
                           pos.goal, q_start, q_goal, pos.tau)
