"""Validation of user input, run before anything is compiled.

Shapes are always checked. Values (NaN/inf, monotonic times, positive tau) are
checked when the arrays are concrete; inside a user's own ``jit`` or ``vmap`` the
arrays are tracers and only the shapes are validated.
"""

from __future__ import annotations

import jax
import numpy as np

from jaxdmp.dmp.systems import DiscreteParams, RhythmicParams, batch_shape


def is_concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


def _values(x):
    return np.asarray(x) if is_concrete(x) else None


def method(method, allowed):
    if method not in allowed:
        raise ValueError(f"method must be one of {allowed}; got {method!r}")


def positive(name: str, value):
    v = _values(value)
    if v is not None and not np.all(v > 0):
        raise ValueError(f"{name} must be > 0; got {v if v.size < 8 else v.min()}")


def finite(name: str, value):
    v = _values(value)
    if v is not None and not np.all(np.isfinite(v)):
        bad = np.argwhere(~np.isfinite(v))[0]
        raise ValueError(
            f"{name} contains NaN or inf (first at index {tuple(int(i) for i in bad)})"
        )


def dmp_params(dmp, params):
    """Shapes and values of a DMP's parameter pytree against its settings."""
    expected = DiscreteParams if dmp.kind == "discrete" else RhythmicParams
    if not isinstance(params, expected):
        raise TypeError(
            f"a {type(dmp).__name__} takes {expected.__name__}; got {type(params).__name__}"
        )
    w = params.weights
    if w.ndim < 2 or w.shape[-1] != dmp.n_basis:
        raise ValueError(
            f"weights must have shape (..., n_dofs, n_basis={dmp.n_basis}); got {w.shape}"
        )
    n_dofs = w.shape[-2]
    if n_dofs == 0 or 0 in w.shape[:-2]:
        raise ValueError(f"weights must have at least one DoF and no empty batch dimension; "
                         f"got {w.shape}")
    per_dof = {"goal": params.goal}
    if dmp.kind == "discrete":
        per_dof["start"] = params.start
    else:
        per_dof |= {"amplitude": params.amplitude, "phase_offset": params.phase_offset}
    for name, a in per_dof.items():
        if a.ndim < 1 or a.shape[-1] != n_dofs:
            raise ValueError(
                f"{name} must have shape (..., n_dofs={n_dofs}) like the weights; got {a.shape}"
            )
    try:
        batch_shape(params)
    except ValueError as e:
        raise ValueError(f"parameter batch shapes do not broadcast: {e}") from None
    positive("tau", params.tau)
    for name, a in params._asdict().items():
        finite(name, a)


def demonstration(t, y, n_basis: int, given=()):
    """A demonstration: times ``(..., n)`` and positions ``(..., n, n_dofs)``."""
    if y.ndim < 2:
        raise ValueError(
            f"y must have shape (..., n_samples, n_dofs); got {y.shape} "
            "(for one DoF use y[:, None])"
        )
    if y.shape[-1] == 0 or 0 in y.shape[:-2]:
        raise ValueError(f"y must have at least one DoF and no empty batch dimension; got "
                         f"shape {y.shape}")
    n = y.shape[-2]
    if t.ndim < 1 or t.shape[-1] != n:
        raise ValueError(
            f"t must have shape (..., n_samples={n}) matching y {y.shape}; got {t.shape}"
        )
    if n < max(n_basis, 3):
        raise ValueError(
            f"the demonstration has {n} samples, fewer than needed for {n_basis} basis "
            f"functions (at least max(n_basis, 3) = {max(n_basis, 3)})"
        )
    for name, a in given:
        if a is not None and a.shape != y.shape:
            raise ValueError(f"{name} must have the shape of y {y.shape}; got {a.shape}")
    finite("t", t)
    finite("y", y)
    for name, a in given:
        if a is not None:
            finite(name, a)
    tv = _values(t)
    if tv is not None:
        steps = np.diff(tv.reshape(-1, n), axis=-1)
        if not np.all(steps > 0):
            k, i = (int(j) for j in np.argwhere(steps <= 0)[0])
            row = tv.reshape(-1, n)[k]
            raise ValueError(
                f"t must be strictly increasing; t[{i + 1}] = {row[i + 1]} <= t[{i}] = {row[i]}"
            )


#: The largest ``dt |lambda|`` for which each integrator's step of ``y' = lambda y``
#: (lambda real, negative) does not grow: 2 for explicit Euler, 2.785 for RK4.
STABLE_STEP = {"euler": 2.0, "rk4": 2.785}


def step_size(dmp, tau, dt, method: str):
    """``dt`` small enough for ``method`` to be stable on the DMP's linear systems:
    the transformation system's (critically damped) pole ``alpha_z / (2 tau)`` and,
    for a discrete DMP, the canonical system's ``alpha_x / tau``. A larger step
    diverges to inf within a few steps, so it is refused (when ``dt`` and ``tau`` are
    concrete)."""
    t, d = _values(tau), _values(dt)
    if t is None or d is None or not np.all(t > 0):
        return
    rate = max(dmp.alpha_z / 2.0, dmp.alpha_x if dmp.kind == "discrete" else 0.0)
    worst = float(np.max(d * rate / t))
    if worst >= STABLE_STEP[method]:
        limit = STABLE_STEP[method] * float(np.min(t)) / rate
        raise ValueError(f"dt = {float(np.max(d))} is too large for tau = {float(np.min(t))}: "
                         f"{method} is unstable on this DMP for dt >= {limit:.3g} s")
