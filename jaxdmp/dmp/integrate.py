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

from jaxdmp.dmp import basis, validate
from jaxdmp.dmp.systems import (
    DMP,
    DMPState,
    Params,
    batch_shape,
    forcing,
    initial_state,
)
from jaxdmp.dmp.systems import derivatives as dmp_derivatives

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


def _step(dmp: DMP, params: Params, state: DMPState, dt, method: str,
          coupling=None) -> DMPState:
    f = functools.partial(dmp_derivatives, dmp, params, coupling=coupling)
    k1 = f(state)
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


def step_unchecked(dmp: DMP, params: Params, state: DMPState, dt, method: Method = "rk4",
                   coupling=None) -> DMPState:
    """:func:`step` without its argument validation or its own jit: for a closed loop traced
    inside another scan (a physics episode), where ``tau`` and ``dt`` may be traced."""
    return _step(dmp, params, state, dt, method, coupling)


@functools.partial(jax.jit, static_argnames=("dmp", "method"))
def _step_jit(dmp, params, state, dt, method, coupling=None):
    return _step(dmp, params, state, dt, method, coupling)


def step(dmp: DMP, params: Params, state: DMPState, dt: float, method: Method = "euler",
         coupling=None):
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
    coupling : optional :mod:`jaxdmp.coupling` term (e.g.
        :class:`jaxdmp.dmp.coupling.ObstacleAvoidance`), added to the dynamics

    Returns
    -------
    DMPState, the state at ``t + dt``.
    """
    validate.dmp_params(dmp, params)
    validate.method(method, METHODS)
    validate.positive("dt", dt)
    validate.step_size(dmp, params.tau, dt, method)
    return _step_jit(dmp, params, state, dt, method, coupling)


def _phase_path(dmp: DMP, tau, phase0, dt, n_steps: int, method: str):
    """The canonical phase of an open-loop rollout, in closed form.

    Euler and RK4 applied to the linear phase ODE multiply x by a constant each step
    (discrete) or add ``dt / tau`` (rhythmic), so the whole path is known up front.
    Shapes follow ``tau`` and ``phase0`` only, not the full batch: a batch of weights
    that shares one tau shares one phase path.

    Returns
    -------
    phases : array, shape (n_steps + 1, *pb)
    stages : array, shape (n_steps, 3, *pb), the phases of RK4's stages 2-4, or None.
    """
    pb = jnp.broadcast_shapes(jnp.shape(tau), jnp.shape(phase0))
    k = jnp.arange(n_steps + 1, dtype=jnp.result_type(tau, float)).reshape((-1,) + (1,) * len(pb))
    if dmp.kind == "discrete":
        h = dmp.alpha_x * dt / tau
        r = 1 - h if method == "euler" else 1 - h + h**2 / 2 - h**3 / 6 + h**4 / 24
        phases = phase0 * r**k
        if method == "euler":
            return phases, None
        factors = jnp.stack(jnp.broadcast_arrays(1 - h / 2, 1 - h / 2 + h**2 / 4,
                                                 1 - h + h**2 / 2 - h**3 / 4))
        return phases, phases[:-1, None] * factors
    step = dt / tau
    phases = jnp.mod(phase0 + k * step, TWO_PI)
    if method == "euler":
        return phases, None
    offsets = jnp.stack(jnp.broadcast_arrays(step / 2, step / 2, step))
    return phases, jnp.mod(phases[:-1, None] + offsets, TWO_PI)


def _forcing_path(dmp: DMP, params: Params, phases) -> tuple[Array, Array | None]:
    """Forcing term along a phase path: phases (T, *pb) -> (T, *batch, n_dofs).

    For discrete DMPs the basis expansion is one contraction over all steps at once:
    a single (T, K) x (K, batch * n_dofs) matmul when the batch shares its phase path,
    with the phase factor x of :func:`jaxdmp.dmp.systems.forcing_scale` folded into the (T, K) side so
    that the matmul writes the path in one pass.

    Returns
    -------
    path : array, shape (T, *batch, n_dofs)
    batch_scale : array, shape (*batch, n_dofs), or None
        The per-rollout factor ``g - y0`` of the Ijspeert form, which the caller
        applies step by step (``f = batch_scale * path``); None when there is none.
    """
    n_batch = len(batch_shape(params))
    pb = phases.shape[1:]
    phases = phases.reshape(phases.shape[:1] + (1,) * (n_batch - len(pb)) + pb)
    if dmp.kind == "rhythmic":
        return forcing(dmp, params, phases), None  # per-DoF phase offsets: elementwise
    psi = basis.normalise(basis.gaussian(phases, dmp.centres, dmp.widths))  # (T, *pb, K)
    psi = phases[..., None] * psi
    if all(d == 1 for d in psi.shape[1:-1]):
        w = params.weights
        path = jnp.einsum("tk,...dk->t...d", psi.reshape(psi.shape[0], -1), w)
        path = path.reshape(path.shape[:1] + (1,) * (n_batch - w.ndim + 2) + path.shape[1:])
    else:  # a phase path per rollout: contract batch-major, then go time-major
        path = jnp.einsum("...tk,...dk->...td", jnp.moveaxis(psi, 0, -2), params.weights)
        path = jnp.moveaxis(path, -2, 0)
    if dmp.formulation == "pastor2009":
        return path, None
    return path, params.goal - params.start


class System(NamedTuple):
    """What the transformation system's scan holds fixed: the step ``dt`` (s), the
    parameters, ``1 / tau`` broadcast to (*batch, n_dofs), and the forcing's
    per-rollout scale (*batch, n_dofs) or None (already in the forcing path)."""

    dt: Array
    params: Params
    inv_tau: Array
    batch_scale: Array | None


class Path(NamedTuple):
    """What the scan reads at each of its T steps (leading axis T): the phase and
    forcing at the step's start, RK4's three stages' phases and forcing ((T, 3, ...),
    None for Euler), and the push added after the step (None for none)."""

    phase: Array
    forcing: Array
    stage_phase: Array | None
    stage_forcing: tuple | None
    push: Array | None


class End(NamedTuple):
    """The phase and forcing at the last sample (for its acceleration)."""

    forcing: Array
    phase: Array


def _integrate(in_place: bool, dmp: DMP, method: str, n_out: int, system: System,
               y0: Array, z0: Array, path: Path, end: End):
    """The scan of the transformation system along precomputed phases and forcing.

    Returns the first ``n_out`` of ``(y, yd, ydd)``, each (*batch, n_steps + 1, n_dofs).
    ``in_place=True`` carries batch-major output buffers through the scan and writes
    each step's samples into them (``dynamic_update_slice``); ``False`` stacks the
    scan's time-major outputs and transposes them afterwards. Same values; the first
    makes one pass over the outputs' memory instead of three (the benchmarks page
    measures it), the second is what reverse-mode AD handles well (the first's
    transpose would copy the whole buffer every step).
    """
    shape = y0.shape  # (*batch, n_dofs)
    dt, params, inv_tau, batch_scale = system

    def rate(y, z, phase, f):
        f = f if batch_scale is None else batch_scale * f
        d = dmp_derivatives(dmp, params, DMPState(y, z, phase), f)
        return d.y, d.z

    def advance(y, z, at: Path):  # one step, ``at`` one step's slice of the path
        phase, f, stage_phase, stage_f, push = at
        dy1, dz1 = rate(y, z, phase, f)
        if method == "euler":
            y_new, z_new = y + dt * dy1, z + dt * dz1
        else:
            dy2, dz2 = rate(y + dt / 2 * dy1, z + dt / 2 * dz1, stage_phase[0], stage_f[0])
            dy3, dz3 = rate(y + dt / 2 * dy2, z + dt / 2 * dz2, stage_phase[1], stage_f[1])
            dy4, dz4 = rate(y + dt * dy3, z + dt * dz3, stage_phase[2], stage_f[2])
            y_new = y + dt / 6 * (dy1 + 2 * dy2 + 2 * dy3 + dy4)
            z_new = z + dt / 6 * (dz1 + 2 * dz2 + 2 * dz3 + dz4)
        if push is not None:
            y_new = y_new + push
        return y_new, z_new, (y, z * inv_tau, dz1 * inv_tau)[:n_out]

    def write(buffers, k, samples):
        start = (0,) * (len(shape) - 1) + (k, 0)
        return tuple(jax.lax.dynamic_update_slice(b, s[..., None, :], start)
                     for b, s in zip(buffers, samples, strict=True))

    if in_place:
        def body(carry, at):
            y, z, buffers, k = carry
            y_new, z_new, samples = advance(y, z, at)
            return (y_new, z_new, write(buffers, k, samples), k + 1), None

        n_samples = path.phase.shape[0] + 1
        buffers = tuple(jnp.zeros(shape[:-1] + (n_samples, shape[-1]), y0.dtype)
                        for _ in range(n_out))
        (y_end, z_end, buffers, k), _ = jax.lax.scan(body, (y0, z0, buffers, 0), path)
    else:
        def body(carry, at):
            y_new, z_new, samples = advance(*carry, at)
            return (y_new, z_new), samples

        (y_end, z_end), seqs = jax.lax.scan(body, (y0, z0), path)
    last = (y_end,)
    if n_out == 3:
        dz_end = rate(y_end, z_end, end.phase, end.forcing)[1]
        last = (y_end, z_end * inv_tau, dz_end * inv_tau)
    if in_place:
        return write(buffers, k, last)
    return tuple(jnp.moveaxis(jnp.concatenate([s, e[None]]), 0, -2)
                 for s, e in zip(seqs, last, strict=True))


@functools.partial(jax.custom_jvp, nondiff_argnums=(0, 1, 2))
def _integrate_fast(dmp, method, n_out, *args):
    """:func:`_integrate` in place, with the derivatives of the stacked form."""
    return _integrate(True, dmp, method, n_out, *args)


@_integrate_fast.defjvp
def _integrate_fast_jvp(dmp, method, n_out, primals, tangents):
    return jax.jvp(functools.partial(_integrate, False, dmp, method, n_out), primals, tangents)


@functools.partial(jax.jit, static_argnames=("dmp", "n_steps", "method", "derivatives"))
def rollout_unchecked(dmp, params, state0, dt, n_steps, method, perturbation, phase0=None,
                      derivatives=True):
    """:func:`rollout` without its argument validation, for callers that validated them (or
    that trace it with abstract arguments): the forcing precomputed along the phase
    path, then a scan of the (linear) transformation system (:func:`_integrate`). Same
    result as ``n_steps`` calls of :func:`step`. ``phase0``: the initial phase, shared
    by the whole batch, when ``state0`` is None.
    """
    if state0 is None:
        state0 = initial_state(dmp, params)
    dtype = state0.y.dtype
    tau = jnp.asarray(params.tau, dtype)
    phase0 = state0.phase if phase0 is None else jnp.asarray(phase0, dtype)
    phases, stages = _phase_path(dmp, tau, phase0, dt, n_steps, method)
    # The forcing along the n_steps steps' phases, and at the last sample apart (so
    # that the scan reads the matmul's output as it is, with no sliced copy).
    f_path, batch_scale = _forcing_path(dmp, params, phases[:-1])
    f_end = _forcing_path(dmp, params, phases[-1:])[0][0]
    # RK4's stages: one path each (one (3 T) path reshaped mixed batch members under vmap)
    f_stages = None if stages is None else tuple(
        _forcing_path(dmp, params, stages[:, j])[0] for j in range(3))

    y0, z0 = jnp.broadcast_arrays(state0.y, state0.z)
    shapes = [y0.shape, f_end.shape] + ([] if perturbation is None else [perturbation.shape[1:]])
    shape = jnp.broadcast_shapes(*shapes)  # (*batch, n_dofs)
    y0, z0 = jnp.broadcast_to(y0, shape), jnp.broadcast_to(z0, shape)
    inv_tau = jnp.broadcast_to(1.0 / tau[..., None], shape)
    n_out = 3 if derivatives else 1
    system = System(jnp.asarray(dt, dtype), params, inv_tau, batch_scale)
    path = Path(phases[:-1], f_path, stages, f_stages, perturbation)
    outputs = _integrate_fast(dmp, method, n_out, system, y0, z0, path, End(f_end, phases[-1]))
    outputs = outputs + (None,) * (3 - n_out)

    pad = (1,) * (len(shape) - phases.ndim)  # phases (T, *pb) -> (T, *batch)
    phase_out = jnp.broadcast_to(phases.reshape(phases.shape[:1] + pad + phases.shape[1:]),
                                 (n_steps + 1,) + shape[:-1])
    return Trajectory(
        t=jnp.arange(n_steps + 1, dtype=dtype) * dt,
        y=outputs[0],
        yd=outputs[1],
        ydd=outputs[2],
        phase=jnp.moveaxis(phase_out, 0, -1),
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
    derivatives: bool = True,
    coupling=None,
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
    derivatives : bool
        ``False`` returns positions only (``yd`` and ``ydd`` are None), as
        movement_primitives' ``open_loop`` does: a third of the output memory, and
        much less time for a large batch on the CPU (the benchmarks page has the
        figures). Inside a jitted function unused outputs cost nothing either way
        (XLA drops them).
    coupling : optional :mod:`jaxdmp.coupling` term (e.g.
        :class:`jaxdmp.dmp.coupling.ObstacleAvoidance`): the rollout then steps the closed
        loop, the state feeding the coupling at every step (:func:`step`'s dynamics)

    Returns
    -------
    Trajectory, with ``y``, ``yd``, ``ydd`` of shape (..., n_steps + 1, n_dofs).
    """
    validate.dmp_params(dmp, params)
    validate.method(method, METHODS)
    validate.positive("dt", dt)
    validate.step_size(dmp, params.tau, dt, method)
    if not (isinstance(n_steps, int) and n_steps >= 1):
        raise ValueError(f"n_steps must be a positive int; got {n_steps!r}")
    phase0 = None
    if state0 is None:  # made inside the jit, so it follows the parameters' sharding
        phase0 = 1.0 if dmp.kind == "discrete" else 0.0  # shared by the whole batch
    if perturbation is not None:
        perturbation = jnp.asarray(perturbation)
        if perturbation.shape[:1] != (n_steps,) or perturbation.shape[-1] != params.goal.shape[-1]:
            raise ValueError(
                "perturbation must have shape (n_steps, ..., n_dofs) = "
                f"({n_steps}, ..., {params.goal.shape[-1]}); got {perturbation.shape}"
            )
    if coupling is not None:
        state0 = initial_state(dmp, params) if state0 is None else state0
        return _rollout_coupled(dmp, method, n_steps, bool(derivatives), params, state0,
                                jnp.asarray(dt, state0.y.dtype), perturbation, coupling)
    return rollout_unchecked(dmp, params, state0, dt, n_steps, method, perturbation, phase0,
                    bool(derivatives))


@functools.partial(jax.jit, static_argnames=("dmp", "method", "n_steps", "derivatives"))
def _rollout_coupled(dmp, method, n_steps, derivatives, params, state0, dt, perturbation,
                     coupling) -> Trajectory:
    """The closed loop with a coupling term: ``n_steps`` of :func:`_step`."""
    tau = jnp.asarray(params.tau, state0.y.dtype)[..., None]
    # the batch of the parameters, the state and the coupling (obstacles) together
    after = jax.eval_shape(lambda s: _step(dmp, params, s, dt, method, coupling), state0)
    state0 = jax.tree.map(lambda a, b: jnp.broadcast_to(a, b.shape).astype(b.dtype), state0,
                          after)

    def body(s, k):
        new = _step(dmp, params, s, dt, method, coupling)
        if perturbation is not None:
            new = new._replace(y=new.y + perturbation[k])
        return new, new

    _, path = jax.lax.scan(body, state0, jnp.arange(n_steps))
    states = jax.tree.map(lambda a, b: jnp.concatenate([a[None], b]), state0, path)
    ydd = None
    if derivatives:
        ydd = jax.vmap(lambda s: dmp_derivatives(dmp, params, s, coupling=coupling).z)(states)
        ydd = jnp.moveaxis(ydd, 0, -2)
    y = jnp.moveaxis(states.y, 0, -2)
    yd = jnp.moveaxis(states.z / tau, 0, -2) if derivatives else None
    t = jnp.arange(n_steps + 1, dtype=state0.y.dtype) * dt
    return Trajectory(t=t, y=y, yd=yd, ydd=ydd, phase=jnp.moveaxis(states.phase, 0, -1))
