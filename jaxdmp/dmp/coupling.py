"""Coupling terms: what a DMP's state feeds back into its own dynamics.

A coupling is a pytree (a ``NamedTuple`` of arrays, so it is traced under ``jit`` and
batched like the parameters) with a method ``terms(dmp, params, state) ->
CouplingTerms``. The terms are added to the DMP's dynamics::

    tau dz = (the transformation system) + terms.z
    tau dx = (the canonical system) + terms.phase

:func:`jaxdmp.step` and :func:`jaxdmp.rollout` take one as ``coupling=``; a rollout
with a coupling steps the closed loop (the state feeds the coupling at every step).

Provided:

* :class:`PhaseCoupling`: Kuramoto-style coupling of the phase to a measured oscillation,
  ``terms.phase = k sin(phi_measured - phi)``;
* :class:`PhaseStopping` (Ijspeert et al. 2013), for discrete DMPs: the phase slows down
  while the measured position ``y_measured`` lags the DMP's,
  ``tau dx = -alpha_x x / (1 + alpha_e |y_measured - y|^2)``;
* :func:`reset_phase`, an event rather than a term: at a touchdown, the phase jumps to a
  set value;
* :class:`ObstacleAvoidance`: the steering-angle potential of Hoffmann et al. (2009)
  and Park et al. (2008), for point obstacles in 2-D or 3-D::

      terms.z = gamma sum_o (r_o x yd) theta_o exp(-beta theta_o)

  with ``theta_o`` the angle between the velocity ``yd`` and the direction to the
  obstacle ``o - y``, and ``r_o`` the unit vector along ``(o - y) x yd``: an
  acceleration perpendicular to the velocity, away from the obstacle, largest when
  heading nearly at it. This is movement_primitives'
  ``obstacle_avoidance_acceleration_3d`` (and its 2-D form), summed over obstacles.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp

from jaxdmp.dmp.systems import DMPState

Array = jnp.ndarray
_EPS = 1e-10  # as movement_primitives' EPSILON


class CouplingTerms(NamedTuple):
    """Additive terms: ``z`` on ``tau dz/dt`` (..., n_dofs), ``phase`` on
    ``tau dphase/dt`` (...); 0 for none."""

    z: Array | float = 0.0
    phase: Array | float = 0.0


def steering_angle(y: Array, yd: Array, obstacles: Array, gamma, beta) -> Array:
    """The obstacle-avoidance acceleration (``tau dz`` units: ``tau^2`` times m/s^2).

    Parameters
    ----------
    y, yd : (..., d) position and velocity, d = 2 or 3
    obstacles : (..., n_obstacles, d) point obstacles (any n, 0 included)
    gamma, beta : gain and angular decay (1/rad), scalars or broadcastable to (...)

    Returns
    -------
    (..., d), summed over the obstacles
    """
    d = y.shape[-1]
    if d not in (2, 3):
        raise ValueError(f"obstacle avoidance needs 2-D or 3-D positions; got {d} DoFs")
    if obstacles.shape[-1] != d:
        raise ValueError(f"obstacles must be (..., n_obstacles, {d}); got {obstacles.shape}")
    pad = [(0, 0)] * (y.ndim - 1) + [(0, 3 - d)]
    y3, v3 = jnp.pad(y, pad), jnp.pad(yd, pad)
    o3 = jnp.pad(obstacles, [(0, 0)] * (obstacles.ndim - 1) + [(0, 3 - d)])
    diff = o3 - y3[..., None, :]  # (..., n, 3)
    v = v3[..., None, :]
    axis = jnp.cross(diff, v)
    # norms with gradients at zero too (at rest the velocity, and the axis, vanish)
    axis = axis / _safe_norm(axis, 1.0)
    cos = jnp.sum(diff * v, axis=-1) / (_safe_norm(diff, 0.0)[..., 0]
                                          * _safe_norm(v, 0.0)[..., 0] + _EPS)
    theta = jnp.arccos(jnp.clip(cos, -1.0 + 1e-7, 1.0 - 1e-7))
    gamma = jnp.asarray(gamma)[..., None, None]
    beta = jnp.asarray(beta)[..., None]
    # R(pi/2 about the unit axis) yd = axis x yd, since yd is perpendicular to the axis
    acc = gamma * jnp.cross(axis, v) * (theta * jnp.exp(-beta * theta))[..., None]
    return jnp.sum(acc, axis=-2)[..., :d]


def _safe_norm(x: Array, at_zero: float) -> Array:
    """``|x|`` over the last axis, keepdims; ``at_zero`` where x = 0, with a finite
    gradient there."""
    sq = jnp.sum(x * x, axis=-1, keepdims=True)
    positive = sq > 0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, sq, 1.0)), at_zero)


class PhaseCoupling(NamedTuple):
    """``tau dphi = 1 + k sin(phi_measured - phi)``: the phase is pulled towards a
    measured one (a rhythmic DMP's; rad). With a measured oscillator of the same period,
    the difference ``psi = phi - phi_measured`` follows ``tau dpsi = -k sin(psi)``, so
    ``tan(psi / 2)`` decays as ``exp(-k t / tau)``.

    Attributes
    ----------
    measured : (...) rad, the measured phase now (update it between steps)
    k : gain, 1 (per unit of ``tau``)
    """

    measured: Array
    k: Array | float = 1.0

    def terms(self, dmp, params, state: DMPState) -> CouplingTerms:
        return CouplingTerms(phase=self.k * jnp.sin(jnp.asarray(self.measured) - state.phase))


class PhaseStopping(NamedTuple):
    """Ijspeert et al. (2013)'s phase stopping, for a discrete DMP:
    ``tau dx = -alpha_x x / (1 + alpha_e |y_measured - y|^2)``. While the measured
    position lags the DMP's (a blocked arm), the phase, and with it the movement, waits.

    Attributes
    ----------
    measured : (..., n_dofs), the measured position now
    alpha_e : gain on the squared tracking error (1 / units^2)
    """

    measured: Array
    alpha_e: Array | float = 100.0

    def terms(self, dmp, params, state: DMPState) -> CouplingTerms:
        error = jnp.sum((jnp.asarray(self.measured) - state.y) ** 2, axis=-1)
        x = state.phase
        # the canonical system's -alpha_x x, times 1 / (1 + alpha_e e^2), as an added term
        return CouplingTerms(phase=dmp.alpha_x * x * (1.0 - 1.0 / (1.0 + self.alpha_e * error)))


def reset_phase(state: DMPState, reset: Array, value: Array | float = 0.0) -> DMPState:
    """The state with its phase set to ``value`` where ``reset`` (a bool, (...)) holds:
    a phase reset at foot contact."""
    return state._replace(phase=jnp.where(reset, jnp.asarray(value, state.phase.dtype),
                                          state.phase))


class ObstacleAvoidance(NamedTuple):
    """Point obstacles for a 2-D or 3-D discrete DMP (module docstring).

    Attributes
    ----------
    obstacles : (..., n_obstacles, d) positions (leading dims batch like the params)
    gamma : gain (default 1000, movement_primitives' and Hoffmann's)
    beta : angular decay, 1/rad (default 20 / pi)
    """

    obstacles: Array
    gamma: Array | float = 1000.0
    beta: Array | float = 20.0 / math.pi

    def terms(self, dmp, params, state: DMPState) -> CouplingTerms:
        tau = jnp.asarray(params.tau, state.y.dtype)[..., None]
        obstacles = jnp.asarray(self.obstacles, state.y.dtype)
        return CouplingTerms(z=steering_angle(state.y, state.z / tau, obstacles,
                                              self.gamma, self.beta))
