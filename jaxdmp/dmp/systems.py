"""DMP models: static settings, parameter pytrees, state, and the dynamics.

Notation (per degree of freedom; all DoFs of one DMP share one phase):

``y``  position, ``z = tau * dy/dt`` scaled velocity, ``tau`` time scale (s),
``g``  goal (discrete) or centre of oscillation (rhythmic), ``y0`` start.

Discrete DMPs, two formulations (an explicit choice, ``DiscreteDMP.formulation``):

``"ijspeert2013"`` (Ijspeert et al. 2013)::

    tau dz = alpha_z (beta_z (g - y) - z) + f(x),   f(x) = x (g - y0) sum_i w_i psi_i / sum_i psi_i

``"pastor2009"`` (Pastor et al. 2009, the lecture notes; K = alpha_z beta_z, D = alpha_z)::

    tau dz = K (g - y) - D z - K (g - y0) x + K f(x),   f(x) = x sum_i w_i psi_i / sum_i psi_i

Both: ``tau dy = z`` and the canonical system ``tau dx = -alpha_x x``, x from 1 to 0.
The Ijspeert forcing term scales with ``g - y0``: movements are exactly self-similar
under a change of goal and start, but it vanishes when ``g == y0``. The Pastor form
carries no such factor and stays well behaved there.

Rhythmic DMPs (report eqs. 1-5)::

    tau dz = alpha_z (beta_z (g - y) - z) + A sum_i w_i psi_i(phi + phi_d) / sum_i psi_i(...)
    tau dy = z,   tau dphi = 1,   phi = mod(phi, 2 pi)

with one phase ``phi`` shared by all DoFs and a per-DoF phase offset ``phi_d``.
The period of the limit cycle is ``2 pi tau`` seconds.

Settings that fix shapes or the graph (number of basis functions, formulation,
gains) are *static*: they live in a frozen, hashable dataclass that ``jit`` treats as
a constant. Everything else (weights, goals, starts, tau, amplitudes, phase offsets)
is a traced pytree (a ``NamedTuple``) that may carry any leading batch dimensions.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Literal, NamedTuple

import jax.numpy as jnp
import numpy as np

from jaxdmp.dmp import basis

Array = jnp.ndarray
Formulation = Literal["ijspeert2013", "pastor2009"]
FORMULATIONS = ("ijspeert2013", "pastor2009")


@dataclasses.dataclass(frozen=True)
class DiscreteDMP:
    """Static settings of a discrete (point-to-point) DMP.

    Parameters
    ----------
    n_basis : int
        Number of Gaussian basis functions K per DoF.
    formulation : {"ijspeert2013", "pastor2009"}
        Which transformation system (see the module docstring).
    alpha_z : float
        Damping gain (D in the Pastor form).
    beta_z : float, optional
        Stiffness gain over alpha_z; defaults to ``alpha_z / 4`` (critically damped).
    alpha_x : float
        Decay of the canonical system; the default ``ln(100)`` gives ``x(tau) = 0.01``.
    overlap : float
        Activation of each Gaussian at its neighbour's centre, in (0, 1).
    """

    n_basis: int = 20
    formulation: Formulation = "ijspeert2013"
    alpha_z: float = 25.0
    beta_z: float | None = None
    alpha_x: float = math.log(100.0)
    overlap: float = 0.5

    kind = "discrete"

    def __post_init__(self):
        if self.beta_z is None:
            object.__setattr__(self, "beta_z", self.alpha_z / 4.0)
        _check_settings(self.n_basis, self.alpha_z, self.beta_z, self.overlap)
        if self.formulation not in FORMULATIONS:
            raise ValueError(
                f"formulation must be one of {FORMULATIONS}; got {self.formulation!r}"
            )
        if not self.alpha_x > 0:
            raise ValueError(f"alpha_x must be > 0; got {self.alpha_x}")

    @property
    def centres(self) -> np.ndarray:
        """Basis centres in phase x, shape (n_basis,)."""
        return basis.gaussian_centres(self.n_basis, self.alpha_x)

    @property
    def widths(self) -> np.ndarray:
        """Basis precisions h_i, shape (n_basis,)."""
        return basis.gaussian_widths(self.centres, self.overlap)


@dataclasses.dataclass(frozen=True)
class RhythmicDMP:
    """Static settings of a rhythmic (limit-cycle) DMP, report eqs. 1-5.

    Parameters
    ----------
    n_basis : int
        Number of von Mises basis functions K per DoF.
    alpha_z, beta_z : float
        Gains of the transformation system; ``beta_z`` defaults to ``alpha_z / 4``.
    overlap : float
        Activation of each von Mises function at its neighbour's centre, in (0, 1).
    """

    n_basis: int = 20
    alpha_z: float = 25.0
    beta_z: float | None = None
    overlap: float = 0.5

    kind = "rhythmic"

    def __post_init__(self):
        if self.beta_z is None:
            object.__setattr__(self, "beta_z", self.alpha_z / 4.0)
        _check_settings(self.n_basis, self.alpha_z, self.beta_z, self.overlap)

    @property
    def centres(self) -> np.ndarray:
        """Basis centres in phase phi (rad), shape (n_basis,)."""
        return basis.von_mises_centres(self.n_basis)

    @property
    def width(self) -> float:
        """Precision h shared by all basis functions."""
        return basis.von_mises_width(self.n_basis, self.overlap)


DMP = DiscreteDMP | RhythmicDMP


def _check_settings(n_basis, alpha_z, beta_z, overlap):
    if not (isinstance(n_basis, int) and n_basis >= 1):
        raise ValueError(f"n_basis must be a positive int; got {n_basis!r}")
    if not (alpha_z > 0 and beta_z > 0):
        raise ValueError(f"alpha_z and beta_z must be > 0; got {alpha_z}, {beta_z}")
    if not 0 < overlap < 1:
        raise ValueError(f"overlap must be in (0, 1); got {overlap}")


class DiscreteParams(NamedTuple):
    """Traced parameters of a discrete DMP; any leading batch dimensions ``...``.

    Attributes
    ----------
    weights : array, shape (..., n_dofs, n_basis)
    start : array, shape (..., n_dofs)
        y0, the start of the movement (also the default initial position).
    goal : array, shape (..., n_dofs)
    tau : array, shape (...)
        Time scale in seconds: the movement's duration; ``x(tau) = exp(-alpha_x)``.
    """

    weights: Array
    start: Array
    goal: Array
    tau: Array


class RhythmicParams(NamedTuple):
    """Traced parameters of a rhythmic DMP; any leading batch dimensions ``...``.

    Attributes
    ----------
    weights : array, shape (..., n_dofs, n_basis)
    goal : array, shape (..., n_dofs)
        Centre of oscillation g.
    amplitude : array, shape (..., n_dofs)
        A, which multiplies the forcing term.
    tau : array, shape (...)
        Time scale in seconds; the period is ``2 pi tau``.
    phase_offset : array, shape (..., n_dofs)
        Per-DoF offset (rad) added to the shared phase.
    """

    weights: Array
    goal: Array
    amplitude: Array
    tau: Array
    phase_offset: Array


Params = DiscreteParams | RhythmicParams


class DMPState(NamedTuple):
    """State of a DMP; leading batch dimensions ``...``.

    Attributes
    ----------
    y : array, shape (..., n_dofs)
        Position.
    z : array, shape (..., n_dofs)
        Scaled velocity ``tau * dy/dt``.
    phase : array, shape (...)
        x in (0, 1] (discrete) or phi in [0, 2 pi) rad (rhythmic).
    """

    y: Array
    z: Array
    phase: Array


def discrete_params(weights, start, goal, tau) -> DiscreteParams:
    """Build :class:`DiscreteParams` from array-likes (float arrays, no copies)."""
    return DiscreteParams(*(jnp.asarray(a, dtype=_float()) for a in (weights, start, goal, tau)))


def rhythmic_params(weights, goal, tau, amplitude=1.0, phase_offset=0.0) -> RhythmicParams:
    """Build :class:`RhythmicParams`; ``amplitude`` and ``phase_offset`` broadcast to goal."""
    weights, goal, tau = (jnp.asarray(a, dtype=_float()) for a in (weights, goal, tau))
    amplitude = jnp.broadcast_to(jnp.asarray(amplitude, dtype=goal.dtype), goal.shape)
    phase_offset = jnp.broadcast_to(jnp.asarray(phase_offset, dtype=goal.dtype), goal.shape)
    return RhythmicParams(weights, goal, amplitude, tau, phase_offset)


def _float():
    return jnp.zeros(()).dtype  # float32, or float64 under jax_enable_x64


def batch_shape(params: Params) -> tuple[int, ...]:
    """Broadcast leading (batch) shape of a parameter pytree."""
    shapes = [params.weights.shape[:-2], params.goal.shape[:-1], jnp.shape(params.tau)]
    if isinstance(params, DiscreteParams):
        shapes.append(params.start.shape[:-1])
    else:
        shapes += [params.amplitude.shape[:-1], params.phase_offset.shape[:-1]]
    return tuple(np.broadcast_shapes(*shapes))


def n_dofs(params: Params) -> int:
    return params.weights.shape[-2]


def initial_state(dmp: DMP, params: Params, y=None, yd=None) -> DMPState:
    """The state a rollout starts from.

    Discrete: ``y = start`` (or ``y``), ``x = 1``. Rhythmic: ``y = goal`` (or ``y``),
    ``phi = 0``. Velocity ``yd`` (units/s) defaults to zero. Shapes broadcast to the
    parameters' batch shape.
    """
    shape = batch_shape(params) + (n_dofs(params),)
    dtype = params.goal.dtype
    if y is None:
        y = params.start if dmp.kind == "discrete" else params.goal
    y = jnp.broadcast_to(jnp.asarray(y, dtype), shape)
    tau = jnp.asarray(params.tau, dtype)[..., None]
    z = jnp.zeros(shape, dtype) if yd is None else jnp.broadcast_to(tau * yd, shape)
    phase0 = 1.0 if dmp.kind == "discrete" else 0.0
    return DMPState(y=y, z=z, phase=jnp.full(shape[:-1], phase0, dtype))


def activations(dmp: DMP, params: Params, phase: Array) -> Array:
    """Raw (unnormalised) basis activations psi_i, shape (..., n_dofs or 1, n_basis).

    Discrete DMPs share one phase, so their activations have a DoF axis of size 1.
    """
    if dmp.kind == "discrete":
        return basis.gaussian(phase, dmp.centres, dmp.widths)[..., None, :]
    return basis.von_mises(phase[..., None] + params.phase_offset, dmp.centres, dmp.width)


def forcing_scale(dmp: DMP, params: Params, phase: Array) -> Array:
    """The factor s multiplying the normalised basis expansion, broadcastable to
    (..., n_dofs): Ijspeert 2013 ``x (g - y0)``; Pastor 2009 ``x``; rhythmic ``A``.
    """
    if dmp.kind == "rhythmic":
        return params.amplitude
    x = phase[..., None]
    return x if dmp.formulation == "pastor2009" else x * (params.goal - params.start)


def forcing(dmp: DMP, params: Params, phase: Array) -> Array:
    """The forcing term ``f = s * sum_i w_i psi_i / sum_i psi_i``, shape (..., n_dofs).

    ``s`` is :func:`forcing_scale`. In the Pastor form the dynamics multiply f by K.
    ``phase`` broadcasts against the parameters' batch shape.
    """
    psi = basis.normalise(activations(dmp, params, phase))
    # A contraction, not sum(psi * w): XLA:CPU (jaxlib 0.10.2) miscompiles the fused
    # multiply-and-reduce under jit(vmap) for long phase paths, giving some batch
    # members wrong values (test_vmapped_rhythmic_rollout_of_long_horizons).
    return forcing_scale(dmp, params, phase) * jnp.einsum("...k,...k->...", psi, params.weights)


def scaled_acceleration(dmp: DMP, params: Params, state: DMPState, f=None) -> Array:
    """``tau * dz/dt`` (= ``tau^2 d^2y/dt^2``) of the transformation system, (..., n_dofs).

    ``f`` is the forcing term at ``state.phase`` when the caller has it already.
    """
    y, z, g = state.y, state.z, params.goal
    f = forcing(dmp, params, state.phase) if f is None else f
    if dmp.kind == "discrete" and dmp.formulation == "pastor2009":
        k, d = dmp.alpha_z * dmp.beta_z, dmp.alpha_z
        return k * (g - y) - d * z - k * (g - params.start) * state.phase[..., None] + k * f
    return dmp.alpha_z * (dmp.beta_z * (g - y) - z) + f


def forcing_target(dmp: DMP, params: Params, state: DMPState, ydd: Array) -> Array:
    """The forcing term a demonstrated sample needs, shape (..., n_dofs).

    Inverts :func:`scaled_acceleration` for f given position ``state.y``, scaled
    velocity ``state.z`` and acceleration ``ydd``:
    ``f_target = tau^2 ydd - alpha_z (beta_z (g - y) - tau yd)`` (divided by K, with
    the ``K (g - y0) x`` term moved over, in the Pastor form).
    """
    tau = jnp.asarray(params.tau)[..., None]
    y, z, g = state.y, state.z, params.goal
    if dmp.kind == "discrete" and dmp.formulation == "pastor2009":
        k, d = dmp.alpha_z * dmp.beta_z, dmp.alpha_z
        x = state.phase[..., None]
        return (tau**2 * ydd - k * (g - y) + d * z + k * (g - params.start) * x) / k
    return tau**2 * ydd - dmp.alpha_z * (dmp.beta_z * (g - y) - z)


def derivatives(dmp: DMP, params: Params, state: DMPState, f=None,
                coupling=None) -> DMPState:
    """Time derivatives ``(dy/dt, dz/dt, dphase/dt)`` of the whole DMP (units/s).

    ``coupling``: a :mod:`jaxdmp.coupling` term whose ``z`` is added to ``tau dz`` and
    ``phase`` to ``tau dphase``."""
    tau = jnp.asarray(params.tau, state.y.dtype)
    acc = scaled_acceleration(dmp, params, state, f)
    rate = phase_rate(dmp, tau, state.phase)
    if coupling is not None:
        terms = coupling.terms(dmp, params, state)
        acc = acc + terms.z
        rate = rate + terms.phase / tau
    return DMPState(y=state.z / tau[..., None], z=acc / tau[..., None], phase=rate)


def phase_rate(dmp: DMP, tau: Array, phase: Array) -> Array:
    """Canonical system: ``-alpha_x x / tau`` (discrete) or ``1 / tau`` (rhythmic)."""
    if dmp.kind == "discrete":
        return -dmp.alpha_x * phase / tau
    return jnp.broadcast_to(1.0 / tau, jnp.broadcast_shapes(jnp.shape(tau), jnp.shape(phase)))
