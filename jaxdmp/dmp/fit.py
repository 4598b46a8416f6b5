"""Imitation learning: weights of a DMP from demonstrations.

Three methods, all jitted and batched over demonstrations (leading dimensions of
``y``) and over DoFs:

``"lwr"``       locally weighted regression, one weight per basis (report eqs. 6-7):
                ``w_i = s^T Gamma_i f_target / (s^T Gamma_i s)``, ``Gamma_i = diag(psi_i)``.
``"ridge"``     global least squares of the lecture notes'
                ``J = sum_t (f_target(t) - f(t))^2``, with an optional ridge penalty.
``"gradient"``  starts from the ridge solution and minimises the mean squared
                position error of the *rollout* against the demonstration with
                optax (Adam), by gradients through the integrator.

The demonstration is first resampled onto a uniform grid (linear interpolation)
of ``n_samples`` points spanning its time range, so irregular sampling is fine.
Velocities and accelerations not given are computed on that grid by central
finite differences (``numpy.gradient`` rule, one-sided at the ends).
"""

from __future__ import annotations

import functools
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxdmp.dmp import basis, validate
from jaxdmp.dmp.integrate import rollout_unchecked
from jaxdmp.dmp.systems import (
    DMP,
    DiscreteParams,
    DMPState,
    Params,
    RhythmicParams,
    activations,
    forcing_scale,
    forcing_target,
)

Array = jnp.ndarray
FitMethod = Literal["lwr", "ridge", "gradient"]
FIT_METHODS = ("lwr", "ridge", "gradient")


def resample(t: Array, y: Array, n_samples: int) -> tuple[Array, Array]:
    """Linear interpolation of ``y`` onto ``n_samples`` uniform times over ``t``'s range.

    Parameters
    ----------
    t : array, shape (n,)
    y : array, shape (n, n_dofs)

    Returns
    -------
    (t_uniform, y_uniform), shapes (n_samples,) and (n_samples, n_dofs).
    """
    grid = jnp.linspace(t[0], t[-1], n_samples)
    return grid, jax.vmap(lambda col: jnp.interp(grid, t, col), in_axes=1, out_axes=1)(y)


def finite_difference(y: Array, dt) -> Array:
    """d y / d t along axis -2 of a uniformly sampled signal (central differences)."""
    return jnp.gradient(y, axis=-2) / dt


def _sample_params(params: Params) -> Params:
    """Parameters with a time-sample axis inserted before the DoF axis."""
    if isinstance(params, DiscreteParams):
        return params._replace(start=params.start[None], goal=params.goal[None])
    return params._replace(
        goal=params.goal[None],
        amplitude=params.amplitude[None],
        phase_offset=params.phase_offset[None],
    )


def _regression(dmp, params, state, ydd):
    """Raw activations (T, D, K), scale s (T, D) and target f (T, D) of one demo."""
    p = _sample_params(params)
    target = forcing_target(dmp, p, state, ydd)
    psi = jnp.broadcast_to(activations(dmp, p, state.phase), target.shape + (dmp.n_basis,))
    s = jnp.broadcast_to(forcing_scale(dmp, p, state.phase), target.shape)
    return psi, s, target


def _lwr(psi, s, target):
    num = jnp.einsum("tdk,td,td->dk", psi, s, target)
    den = jnp.einsum("tdk,td->dk", psi, s**2)
    return num / (den + 1e-12)


def _ridge(psi, s, target, ridge):
    """Per-DoF ridge regression by Cholesky on the normal equations, plus one step of
    iterative refinement on the residual (recovers most of the accuracy that forming
    ``A^T A`` costs in float32)."""
    a = jnp.moveaxis(s[..., None] * basis.normalise(psi), 0, 1)  # (D, T, K)
    f = jnp.moveaxis(target, 0, 1)  # (D, T)
    gram = jnp.einsum("dtk,dtj->dkj", a, a)
    lam = ridge * jnp.mean(jnp.diagonal(gram, axis1=-2, axis2=-1), axis=-1)
    factor = jax.scipy.linalg.cho_factor(gram + lam[:, None, None] * jnp.eye(a.shape[-1]))

    def solve(rhs):
        return jax.scipy.linalg.cho_solve(factor, rhs[..., None])[..., 0]

    w = solve(jnp.einsum("dtk,dt->dk", a, f))
    residual = f - jnp.einsum("dtk,dk->dt", a, w)
    return w + solve(jnp.einsum("dtk,dt->dk", a, residual) - lam[:, None] * w)


def _demo_state(dmp, n_samples, t, y, yd, ydd, params):
    """One demonstration on a uniform grid of ``n_samples``: ``(ys, dt, state, ydds)``,
    the positions, the step (s), the DMP state along the demo (y, z = tau yd, phase)
    and the accelerations (finite differences where not given)."""
    ts, ys = resample(t, y, n_samples)
    dt = ts[1] - ts[0]
    yds = finite_difference(ys, dt) if yd is None else resample(t, yd, n_samples)[1]
    ydds = finite_difference(yds, dt) if ydd is None else resample(t, ydd, n_samples)[1]
    tau = params.tau
    rel = (ts - ts[0]) / tau
    phase = jnp.exp(-dmp.alpha_x * rel) if dmp.kind == "discrete" else rel
    return ys, dt, DMPState(y=ys, z=tau * yds, phase=phase), ydds


def _refine(dmp, params, state, ys, dt, steps, integrator, lr):
    """Adam on the rollout's mean squared position error (normalised by the demo's
    variance), from ``params.weights``, through ``steps`` rollouts of the demo's
    length."""
    state0 = DMPState(y=state.y[0], z=state.z[0], phase=state.phase[0])
    scale = jnp.mean((ys - jnp.mean(ys, axis=0)) ** 2) + 1e-12
    n_samples = ys.shape[0]

    def loss(w):
        traj = rollout_unchecked(dmp, params._replace(weights=w), state0, dt, n_samples - 1,
                                 integrator, None)
        return jnp.mean((traj.y - ys) ** 2) / scale

    weights = params.weights
    opt = optax.adam(lr * (jnp.sqrt(jnp.mean(weights**2)) + 1e-3))

    def body(carry, _):
        w, opt_state = carry
        value, grad = jax.value_and_grad(loss)(w)
        updates, opt_state = opt.update(grad, opt_state, w)
        return (optax.apply_updates(w, updates), opt_state), value

    (weights, _), _ = jax.lax.scan(body, (weights, opt.init(weights)), None, length=steps)
    return params._replace(weights=weights)


def _fit_one(dmp, method, n_samples, steps, integrator, t, y, yd, ydd, params, ridge, lr):
    """Fit one demonstration: t (n,), y (n, D); params hold goal/start/tau/etc."""
    ys, dt, state, ydds = _demo_state(dmp, n_samples, t, y, yd, ydd, params)
    psi, s, target = _regression(dmp, params, state, ydds)
    if method == "lwr":
        return params._replace(weights=_lwr(psi, s, target))
    params = params._replace(weights=_ridge(psi, s, target, ridge))
    if method == "ridge":
        return params
    return _refine(dmp, params, state, ys, dt, steps, integrator, lr)


@functools.partial(
    jax.jit, static_argnames=("dmp", "method", "n_samples", "steps", "integrator")
)
def _fit_batch(dmp, method, n_samples, steps, integrator, t, y, yd, ydd, params, ridge, lr):
    one = functools.partial(_fit_one, dmp, method, n_samples, steps, integrator)
    return jax.vmap(one, in_axes=(0, 0, 0, 0, 0, None, None))(t, y, yd, ydd, params, ridge, lr)


def fit(
    dmp: DMP,
    t,
    y,
    yd=None,
    ydd=None,
    *,
    method: FitMethod = "lwr",
    tau=None,
    goal=None,
    start=None,
    amplitude=None,
    phase_offset=None,
    n_samples: int | None = None,
    ridge: float = 1e-6,
    steps: int = 200,
    learning_rate: float = 1e-2,
    integrator: str = "rk4",
) -> Params:
    """Fit a DMP's weights to one or many demonstrations.

    Parameters
    ----------
    dmp : DiscreteDMP or RhythmicDMP
    t : array, shape (n,) or (..., n)
        Sample times in seconds, strictly increasing (need not be uniform).
    y : array, shape (..., n, n_dofs)
        Demonstrated positions; leading dimensions are a batch of demonstrations.
    yd, ydd : array, shape (..., n, n_dofs), optional
        Velocities and accelerations; finite differences of y when not given.
    method : {"lwr", "ridge", "gradient"}
    tau : float or array (...), optional
        Discrete: duration scale, default the demo's duration ``t[-1] - t[0]``.
        Rhythmic: required; the period of the demonstration is ``2 pi tau``.
    goal, start : array (..., n_dofs), optional
        Discrete: default the last and first demonstrated positions. Rhythmic
        ``goal`` (centre of oscillation): default the demonstration's mean.
    amplitude, phase_offset : array (..., n_dofs), optional
        Rhythmic only; default 1 and 0.
    n_samples : int, optional
        Size of the uniform grid the demo is resampled to; default ``n``.
    ridge : float
        Ridge penalty relative to the mean diagonal of ``A^T A`` ("ridge", "gradient").
    steps, learning_rate, integrator
        "gradient" only: Adam steps, step size relative to the RMS of the initial
        weights, and the rollout's integrator.

    Returns
    -------
    DiscreteParams or RhythmicParams with leading dimensions ``...`` of the batch.
    """
    validate.method(method, FIT_METHODS)
    t, y, yd, ydd = _demo_arrays(dmp, t, y, yd, ydd)
    n = y.shape[-2]
    n_samples = n if n_samples is None else n_samples
    if not (isinstance(n_samples, int) and n_samples >= max(dmp.n_basis, 3)):
        raise ValueError(f"n_samples must be an int >= max(n_basis, 3); got {n_samples!r}")
    if method == "gradient" and integrator not in ("euler", "rk4"):
        raise ValueError(f"integrator must be 'euler' or 'rk4'; got {integrator!r}")
    batch = y.shape[:-2]
    t = jnp.broadcast_to(t, batch + (n,))
    params = _initial_params(dmp, t, y, tau=tau, goal=goal, start=start, amplitude=amplitude,
                             phase_offset=phase_offset)
    validate.dmp_params(dmp, params)

    def flat(a, k):
        return None if a is None else a.reshape((-1,) + a.shape[a.ndim - k:])

    out = _fit_batch(
        dmp, method, n_samples, steps, integrator,
        flat(t, 1), flat(y, 2), flat(yd, 2), flat(ydd, 2),
        jax.tree.map(lambda a: flat(a, a.ndim - len(batch)), params),
        ridge, learning_rate,
    )
    return jax.tree.map(lambda a: a.reshape(batch + a.shape[1:]), out)


def _demo_arrays(dmp: DMP, t, y, yd, ydd):
    """The demonstration as arrays of one floating dtype (y's, or the default float for
    integer input), checked (:func:`jaxdmp.validate.demonstration`)."""
    y = jnp.asarray(y)
    if not jnp.issubdtype(y.dtype, jnp.floating):
        y = y.astype(jnp.zeros(()).dtype)
    t = jnp.asarray(t, y.dtype)
    yd = None if yd is None else jnp.asarray(yd, y.dtype)
    ydd = None if ydd is None else jnp.asarray(ydd, y.dtype)
    validate.demonstration(t, y, dmp.n_basis, given=(("yd", yd), ("ydd", ydd)))
    return t, y, yd, ydd


def _initial_params(dmp: DMP, t, y, *, tau, goal, start, amplitude, phase_offset) -> Params:
    """Zero weights and the demonstration's defaults for every other parameter (see
    :func:`fit`), broadcast to the batch ``y.shape[:-2]``."""
    batch, n_dofs = y.shape[:-2], y.shape[-1]

    def per_dof(v, default):
        v = default if v is None else jnp.asarray(v, y.dtype)
        return jnp.broadcast_to(v, batch + (n_dofs,))

    def per_demo(v, default):
        v = default if v is None else jnp.asarray(v, y.dtype)
        return jnp.broadcast_to(v, batch)

    weights = jnp.zeros(batch + (n_dofs, dmp.n_basis), y.dtype)
    if dmp.kind == "rhythmic":
        if tau is None:
            raise ValueError("a rhythmic fit needs tau: the demonstration's period / (2 pi)")
        return RhythmicParams(
            weights=weights,
            goal=per_dof(goal, jnp.mean(y, axis=-2)),
            amplitude=per_dof(amplitude, jnp.ones((), y.dtype)),
            tau=per_demo(tau, None),
            phase_offset=per_dof(phase_offset, jnp.zeros((), y.dtype)),
        )
    params = DiscreteParams(
        weights=weights,
        start=per_dof(start, y[..., 0, :]),
        goal=per_dof(goal, y[..., -1, :]),
        tau=per_demo(tau, t[..., -1] - t[..., 0]),
    )
    if dmp.formulation == "ijspeert2013" and validate.is_concrete(params.goal):
        span = np.asarray(params.goal - params.start)
        tol = 1e-6 * max(1.0, float(np.max(np.abs(np.asarray(y)))))
        if np.any(np.abs(span) <= tol):
            raise ValueError(
                "goal equals start (|g - y0| <= 1e-6) for some DoF: the Ijspeert 2013 "
                "forcing term is scaled by (g - y0) and cannot represent this "
                "movement; use DiscreteDMP(formulation='pastor2009')"
            )
    return params
