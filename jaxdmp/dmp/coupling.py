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
  ``obstacle_avoidance_acceleration_3d`` (and its 2-D form), summed over obstacles;
* balance feedback for legged gaits, SIMBICON-style (Yin et al. 2007), each a shift of
  the hip joints' goals: :class:`Posture` (the stance hips servo the trunk's pitch),
  :class:`FootPlacement` (the swing hips follow the trunk's offset from the stance feet
  and its velocity) and :class:`SlopeLean` with :func:`slope_lean_target` (the pitch
  target follows a low-passed estimate of the ground's slope, :func:`ground_slope` at
  each touchdown or :func:`normal_slope` at each stance foot, :func:`low_pass`),
  :class:`SlopeShift`, which moves every joint's goal with the
  slope, each by its own gain, and :class:`SlipResponse`, shorter and slower steps
  while the stance feet slip (:func:`contact_slip`);
* :class:`Sum`: several couplings as one pytree, their terms added.

A goal shift ``delta`` (rad) is the term ``terms.z = K delta``, with ``K = alpha_z
beta_z`` the transformation system's stiffness: at rest the DMP then settles at ``g +
delta`` instead of g (:func:`goal_shift`). The legged couplings act through a leg map
``legs`` (n_legs, n_dofs): row l puts leg l's shift on the DoF of its fore-aft hip, with
the sign that moves the foot forward (and divided among the legs that share one DoF), so
a positive shift swings a leg's foot forward on every robot.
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


def goal_shift(dmp, delta: Array) -> Array:
    """``terms.z`` that moves the DMP's goal by ``delta`` (..., n_dofs) rad:
    ``K delta`` with ``K = alpha_z beta_z``."""
    return dmp.alpha_z * dmp.beta_z * delta


def _on_hips(legs: Array, per_leg: Array) -> Array:
    """(..., n_legs) shifts -> (..., n_dofs) through the leg map (n_legs, n_dofs)."""
    return jnp.einsum("...l,ld->...d", per_leg, jnp.asarray(legs, per_leg.dtype))


class Posture(NamedTuple):
    """The stance hips servo the trunk's pitch (SIMBICON's torso control, as a target):
    each stance leg's hip goal shifts by ``kp (target - pitch) - kd pitch_rate`` rad in
    its foot-forward direction. Which signs of the gains right the trunk depends on the
    robot's mechanics (the hip's torque tips the trunk one way and rolls or pushes the
    legs the other), so a learner should search both.

    Attributes
    ----------
    pitch : (...) rad, the trunk's pitch from the vertical (positive: leaning back)
    pitch_rate : (...) rad/s
    stance : (..., n_legs) weights in [0, 1], 1 for a leg in stance (foot contact)
    legs : (n_legs, n_dofs) the leg map (module docstring)
    kp : rad per rad; kd : rad per rad/s
    target : (...) rad, the pitch it servos to (:func:`slope_lean_target`)
    """

    pitch: Array
    pitch_rate: Array
    stance: Array
    legs: Array
    kp: Array | float = 0.0
    kd: Array | float = 0.0
    target: Array | float = 0.0

    def shift(self) -> Array:
        """The per-leg hip shifts (..., n_legs), rad."""
        error = (jnp.asarray(self.kp) * (self.target - self.pitch)
                 - jnp.asarray(self.kd) * self.pitch_rate)
        return jnp.asarray(self.stance) * jnp.asarray(error)[..., None]

    def terms(self, dmp, params, state: DMPState) -> CouplingTerms:
        return CouplingTerms(z=goal_shift(dmp, _on_hips(self.legs, self.shift())))


class FootPlacement(NamedTuple):
    """The swing hips place the feet (SIMBICON's ``theta_d = theta_0 + c_d d + c_v v``):
    each swing leg's hip goal shifts by ``cd (offset - offset_ref) + cv (velocity -
    velocity_ref)`` rad in its foot-forward direction, so a trunk ahead of its stance
    feet, or faster than its gait, takes a longer step.

    Attributes
    ----------
    offset : (...) m, the trunk's (its centre of mass's) horizontal position minus the
        stance feet's
    velocity : (...) m/s, the trunk's horizontal velocity
    swing : (..., n_legs) weights in [0, 1], 1 for a leg in swing
    legs : (n_legs, n_dofs) the leg map
    cd : rad/m; cv : rad s/m
    offset_ref : m; velocity_ref : m/s, what the gait itself has
    """

    offset: Array
    velocity: Array
    swing: Array
    legs: Array
    cd: Array | float = 0.0
    cv: Array | float = 0.0
    offset_ref: Array | float = 0.0
    velocity_ref: Array | float = 0.0

    def shift(self) -> Array:
        """The per-leg hip shifts (..., n_legs), rad."""
        place = (jnp.asarray(self.cd) * (self.offset - self.offset_ref)
                 + jnp.asarray(self.cv) * (self.velocity - self.velocity_ref))
        return jnp.asarray(self.swing) * jnp.asarray(place)[..., None]

    def terms(self, dmp, params, state: DMPState) -> CouplingTerms:
        return CouplingTerms(z=goal_shift(dmp, _on_hips(self.legs, self.shift())))


def slope_lean_target(slope: Array, k: Array | float) -> Array:
    """The trunk's pitch target (rad, positive leaning back) on a ground of ``slope``
    rad (positive uphill): ``-k slope``, leaning into the slope for k > 0."""
    return -jnp.asarray(k) * slope


class SlopeLean(NamedTuple):
    """A trunk lean into the slope without the posture servo: every hip's goal shifts
    by ``k slope`` rad in its foot-forward direction, which, with the feet on the
    ground, tips the trunk forward relative to the legs by about that much. With
    :class:`Posture`, give its ``target`` :func:`slope_lean_target` instead.

    Attributes
    ----------
    slope : (...) rad, the ground's estimated slope (positive uphill; :func:`low_pass`
        of :func:`ground_slope`)
    legs : (n_legs, n_dofs) the leg map
    k : rad per rad
    """

    slope: Array
    legs: Array
    k: Array | float = 0.0

    def terms(self, dmp, params, state: DMPState) -> CouplingTerms:
        n_legs = jnp.shape(self.legs)[0]
        per_leg = jnp.broadcast_to((jnp.asarray(self.k) * self.slope)[..., None],
                                   jnp.shape(self.slope) + (n_legs,))
        return CouplingTerms(z=goal_shift(dmp, _on_hips(self.legs, per_leg)))


class SlopeShift(NamedTuple):
    """The gait's posture follows the slope: each DoF's goal shifts by ``k_j slope`` rad,
    so that a learner can bend the knees or swing the hips forward uphill and back
    downhill, joint by joint (no leg map: the gains say which joints move, and which
    way).

    Attributes
    ----------
    slope : (...) rad, the ground's estimated slope (positive uphill)
    k : (n_dofs,) or (..., n_dofs) rad per rad
    """

    slope: Array
    k: Array

    def shift(self) -> Array:
        """The goal shifts (..., n_dofs), rad."""
        return jnp.asarray(self.k) * jnp.asarray(self.slope)[..., None]

    def terms(self, dmp, params, state: DMPState) -> CouplingTerms:
        return CouplingTerms(z=goal_shift(dmp, self.shift()))


def ground_slope(points: Array, up: Array, forward: Array, weight: Array,
                 landed: Array) -> tuple[Array, Array]:
    """The slope (rad, positive uphill along ``forward``) of the ground under a foot
    that just landed, from the feet's contact points.

    ``points`` (..., n_feet, 3) m are the feet's lowest points; ``up`` (..., 3) the unit
    vector against gravity (an IMU's low-passed accelerometer); ``forward`` (..., 3) a
    unit vector perpendicular to ``up`` in the direction of travel; ``weight`` (...,
    n_feet) the feet in contact before the landing, and ``landed`` (..., n_feet) the
    foot that landed (one-hot, or all zero). The slope is ``atan2(h_l - h_s, s_l -
    s_s)``: the landing point's height ``h`` and forward coordinate ``s`` minus the
    other feet's (weighted) mean.

    Returns ``(slope, valid)``: valid where a foot landed, another was in contact, and
    the two are at least 5 cm apart along ``forward``.
    """
    h = jnp.einsum("...fi,...i->...f", points, up)
    s = jnp.einsum("...fi,...i->...f", points, forward)
    w = weight * (1.0 - landed)
    n_w = jnp.sum(w, axis=-1)
    n_l = jnp.sum(landed, axis=-1)
    hs = jnp.sum(w * h, -1) / jnp.maximum(n_w, 1e-6)
    ss = jnp.sum(w * s, -1) / jnp.maximum(n_w, 1e-6)
    hl = jnp.sum(landed * h, -1) / jnp.maximum(n_l, 1e-6)
    sl = jnp.sum(landed * s, -1) / jnp.maximum(n_l, 1e-6)
    ds = sl - ss
    valid = (n_w > 0) & (n_l > 0) & (jnp.abs(ds) >= 0.05)
    slope = jnp.arctan2(hl - hs, jnp.where(valid, ds, 1.0))
    slope = jnp.arctan(jnp.tan(slope))  # a step backwards measures the same slope
    return jnp.where(valid, slope, 0.0), valid


def normal_slope(normal: Array, up: Array, forward: Array) -> Array:
    """The slope (..., ) rad, positive uphill along ``forward``, of the ground whose
    normal is ``normal`` (..., 3), of either sign (a contact's, as MuJoCo reports it):
    ``atan2(-n . forward, n . up)`` with ``n`` turned to point up. ``up`` (..., 3) is the
    unit vector against gravity and ``forward`` (..., 3) a unit vector perpendicular to
    it; the normal's sideways part does not count. A foot's contact normal is what a
    sole with a known curvature gives from its centre of pressure: the ground's slope
    under the foot while it stands, not only at a touchdown."""
    n = jnp.where(jnp.sum(normal * up, -1, keepdims=True) < 0, -normal, normal)
    return jnp.arctan2(-jnp.sum(n * forward, -1), jnp.sum(n * up, -1))


def low_pass(estimate: Array, measured: Array, valid: Array, rate: Array | float) -> Array:
    """One update of a first-order filter, where ``valid``: ``estimate + rate (measured
    - estimate)``, rate in [0, 1] (the share of each new measurement)."""
    return jnp.where(valid, estimate + rate * (measured - estimate), estimate)


def contact_slip(point: Array, center: Array, rot: Array, center_next: Array,
                 rot_next: Array, up: Array, dt: Array | float) -> Array:
    """The slip speed (..., n_feet) m/s of each foot at its contact: the horizontal
    speed of the foot's material point at ``point``, over one step of ``dt`` s.

    ``point`` (..., n_feet, 3) m is each foot's contact point before the step; ``center``
    (..., n_feet, 3) and ``rot`` (..., n_feet, 3, 3) its frame (position, and the
    rotation from foot to world) before the step, ``center_next`` and ``rot_next``
    after it; ``up`` (3,) the unit vector against gravity. The material point is carried
    with the foot, ``center_next + rot_next rot^T (point - center)``, so a round foot
    that rolls without slipping reads 0 (its centre moves, its contact point does not),
    and one that slides reads the sliding speed. Horizontal: perpendicular to ``up``.
    """
    local = jnp.einsum("...ji,...j->...i", rot, point - center)  # rot^T (point - center)
    moved = center_next + jnp.einsum("...ij,...j->...i", rot_next, local)
    v = (moved - point) / dt
    up = jnp.asarray(up, v.dtype)
    horizontal = v - jnp.einsum("...i,i->...", v, up)[..., None] * up
    return jnp.sqrt(jnp.sum(horizontal**2, axis=-1) + _EPS) - math.sqrt(_EPS)


class SlipResponse(NamedTuple):
    """Shorter, slower steps while the stance feet slip: each swing leg's hip goal
    shifts by ``-k_step slip`` rad in its foot-forward direction (a shorter step, so a
    more upright leg at touchdown, whose ground force needs less friction: its ratio of
    tangential to normal force is about the tangent of the leg's angle from the
    vertical), and the phase slows by ``k_cadence slip`` on ``tau dphi`` (clipped to
    ``[-MAX_SLOWING, MAX_SLOWING]``, so the gait never stops or reverses).

    Attributes
    ----------
    slip : (...) m/s, the stance feet's slip speed, low-passed (:func:`contact_slip`,
        :func:`low_pass`)
    swing : (..., n_legs) weights in [0, 1], 1 for a leg in swing
    legs : (n_legs, n_dofs) the leg map
    k_step : rad s/m; k_cadence : s/m
    """

    slip: Array
    swing: Array
    legs: Array
    k_step: Array | float = 0.0
    k_cadence: Array | float = 0.0

    MAX_SLOWING = 0.75

    def shift(self) -> Array:
        """The per-leg hip shifts (..., n_legs), rad."""
        return -jnp.asarray(self.swing) * (jnp.asarray(self.k_step) * self.slip)[..., None]

    def terms(self, dmp, params, state: DMPState) -> CouplingTerms:
        slowing = jnp.clip(jnp.asarray(self.k_cadence) * self.slip, -self.MAX_SLOWING,
                           self.MAX_SLOWING)
        return CouplingTerms(z=goal_shift(dmp, _on_hips(self.legs, self.shift())),
                             phase=-slowing)


class Sum(NamedTuple):
    """Couplings added: ``Sum((a, b)).terms(...) = a.terms(...) + b.terms(...)``, one
    pytree (it traces and batches like its parts)."""

    parts: tuple

    def terms(self, dmp, params, state: DMPState) -> CouplingTerms:
        z, phase = 0.0, 0.0
        for c in self.parts:
            t = c.terms(dmp, params, state)
            z, phase = z + t.z, phase + t.phase
        return CouplingTerms(z=z, phase=phase)
