"""Closed-loop DMP gaits on MJX: the DMP is stepped inside the physics scan and reads
the robot's foot contacts.

The open-loop episodes compute every servo target before the episode starts
(:func:`jaxdmp_envs.walker.gait_targets`). A closed-loop episode advances the gait's
rhythmic DMP by one control step, sends its position to the servos, steps the physics,
and then feeds the measured foot contacts back into the DMP's phase:

* ``none``: nothing is fed back; the episode is the open-loop one;
* ``phase_reset``: at a foot's touchdown the phase jumps to the foot's set phase
  (:func:`jaxdmp.dmp.coupling.reset_phase`), as the report recommends for the walker;
* ``phase_coupling``: a Kuramoto term ``k sin(phi_measured - phi)`` on the phase
  (:class:`jaxdmp.dmp.coupling.PhaseCoupling`). The measured phase is the stepping's: the
  set phase of the last foot that touched down, advanced at the gait's nominal rate
  ``1 / tau`` since.

and, SIMBICON-style balance feedback on the hips' goals (:mod:`jaxdmp.dmp.coupling`),
whose gains the task learns with the weights:

* ``posture``: each stance hip servos the trunk's pitch from the vertical to a target,
  ``kp (target - pitch) - kd pitch_rate`` (:class:`jaxdmp.dmp.coupling.Posture`);
* ``placement``: each swing hip follows the trunk's offset from the stance feet and its
  velocity, ``cd (offset - offset_ref) + cv (velocity - velocity_ref)``
  (:class:`jaxdmp.dmp.coupling.FootPlacement`);
* ``lean``: the trunk leans into the ground's slope, estimated at each touchdown from
  the feet's heights along gravity and low-passed
  (:func:`jaxdmp.dmp.coupling.ground_slope`): with ``posture``, its pitch target is
  ``pitch_ref - k_lean slope``; without, the hips shift by ``k_lean slope``
  (:class:`jaxdmp.dmp.coupling.SlopeLean`);
* ``slope_shift``: every DMP DoF's goal shifts by its own ``k_slope[j] slope``, with the
  same slope estimate (:class:`jaxdmp.dmp.coupling.SlopeShift`): the gait's posture
  follows the slope, joint by joint;
* ``slip``: while the loaded feet slip, shorter and slower steps: the swing hips shift
  back by ``k_step slip`` and the phase slows by ``k_cadence slip``, with ``slip`` the
  low-passed sliding speed of the feet's contact points
  (:class:`jaxdmp.dmp.coupling.SlipResponse`, :func:`jaxdmp.dmp.coupling.contact_slip`):
  the gait needs less friction where the ground gives less;
* ``contact_slope`` (no gains; with a balance term): the slope estimate that ``lean``,
  ``slope_shift`` and a slope schedule read comes from the stance feet's contact
  normals at every control step (:func:`jaxdmp.dmp.coupling.normal_slope`, the mean
  over the feet in contact, low-passed at :data:`CONTACT_SLOPE_RATE` per step) instead
  of from the feet's heights at each touchdown: a foot that stands on the slope reads
  it from the first instant, before the gait's first step.

A gait with balance terms can also be *scheduled on the slope* (:func:`slope_schedule`):
its weights and gains, and those of gaits trained for an uphill and a downhill slope
(``scripts/train_condition.py``), blended at every control step by the slope estimate,
:func:`scheduled_params`. It is gain scheduling, with the slope as the scheduling
variable: on flat ground the gait runs as trained, on the uphill slope it runs as the
uphill gait, and in between it runs a linear blend of the two.

A feedback is a comma-separated combination of these terms, for example
``posture,placement,phase_coupling`` (:func:`parse_feedback`). The pitch and the
slope are measured against gravity, as an IMU's accelerometer would give them; the
trunk's offset and velocity are its centre of mass's, along the ground's forward
direction perpendicular to gravity; "stance" is foot contact.

A foot is in contact when its distance to the ground is below ``DOWN`` m; it lifts off
above ``UP`` m (the gait metrics' hysteresis). The distance is its nearest contact's
(MuJoCo's, so it holds on slopes) and, over a heightfield, where MJX reports contacts
only in penetration, at most the height of the foot's lowest point over the surface
below it (:func:`foot_distances`). A foot's set phase is the phase at
which it touches down in the gait's start (:func:`touchdown_phase`, measured once in C
MuJoCo when the task is made): the walker's left foot and the quadruped's LF and RH
feet set it, the other feet set it plus pi.

Everything here is a pure JAX function of the weights, so it vmaps over a population
and shards like the open-loop episodes.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from jaxdmp_envs import common, native, robustness
from mujoco import mjx

import jaxdmp
from jaxdmp.dmp import coupling as couplings
from jaxdmp.dmp.coupling import PhaseCoupling, reset_phase
from jaxdmp.dmp.integrate import step_unchecked

TERMS = ("phase_reset", "phase_coupling", "posture", "placement", "lean", "slope_shift", "slip",
         "contact_slope")
BALANCE = ("posture", "placement", "lean", "slope_shift", "slip")  # the terms with learned gains
FEEDBACKS = ("none",) + TERMS[:-1]  # the terms that run alone; any combination runs too
DOWN, UP = 0.002, 0.006  # m: contact hysteresis, as common.contact_states
COUPLING_GAIN = 2.0  # k of phase_coupling (per unit of tau): errors decay as exp(-k t / tau)
SLOPE_RATE = 0.3  # the share of each touchdown's slope measurement in the estimate
SLIP_RATE = 0.1  # the share of each control step's slip measurement in the estimate
CONTACT_SLOPE_RATE = 0.1  # with contact_slope: each control step's share in the slope estimate


@dataclasses.dataclass(frozen=True)
class Gain:
    """One learned feedback gain: the parameter vector holds ``value / scale``, so that
    one CMA-ES sigma (about 0.1-0.2) explores each gain over a sensible range."""

    name: str
    term: str
    scale: float
    unit: str


GAINS = (Gain("kp", "posture", 2.0, "rad/rad"), Gain("kd", "posture", 0.2, "rad s/rad"),
         Gain("pitch_ref", "posture", 0.2, "rad"),
         Gain("cd", "placement", 2.0, "rad/m"), Gain("cv", "placement", 0.5, "rad s/m"),
         Gain("offset_ref", "placement", 0.1, "m"),
         Gain("velocity_ref", "placement", 1.0, "m/s"),
         Gain("k_lean", "lean", 1.0, "rad/rad"),
         Gain("k_step", "slip", 2.0, "rad s/m"), Gain("k_cadence", "slip", 2.0, "s/m"))
# gains with one entry per DMP DoF, ``k_slope[0]``, ``k_slope[1]``, ... (:func:`gains_of`)
PER_DOF_GAINS = (Gain("k_slope", "slope_shift", 2.0, "rad/rad"),)


def parse_feedback(feedback: str) -> tuple[str, ...]:
    """The terms of a feedback combination (``"posture,placement,phase_coupling"``), in
    :data:`TERMS` order; () for "none". ValueError for an unknown or repeated term."""
    if feedback == "none":
        return ()
    names = [t.strip() for t in feedback.split(",")]
    unknown = [t for t in names if t not in TERMS]
    if unknown or not names:
        raise ValueError(f"feedback must be none or a comma-separated combination of "
                         f"{', '.join(TERMS)}; got {feedback!r}")
    if len(set(names)) != len(names):
        raise ValueError(f"feedback names a term twice: {feedback!r}")
    if "contact_slope" in names and not any(t in BALANCE for t in names):
        raise ValueError(f"contact_slope changes the slope estimate of the balance terms: "
                         f"combine it with one of {', '.join(BALANCE)}; got {feedback!r}")
    return tuple(t for t in TERMS if t in names)


def canonical(feedback: str) -> str:
    """``feedback`` with its terms in :data:`TERMS` order ("none" for none)."""
    return ",".join(parse_feedback(feedback)) or "none"


def gains_of(feedback: str, n_dofs: int | None = None) -> tuple[Gain, ...]:
    """The learned gains of a feedback combination: :data:`GAINS` in their order, then
    :data:`PER_DOF_GAINS`, each as ``n_dofs`` gains named ``name[j]`` (the DMP's DoFs;
    None: each once, by its bare name, to name what a combination learns)."""
    terms = parse_feedback(feedback)
    per_dof = tuple(g for g in PER_DOF_GAINS if g.term in terms)
    if n_dofs is not None:
        per_dof = tuple(dataclasses.replace(g, name=f"{g.name}[{j}]")
                        for g in per_dof for j in range(n_dofs))
    return tuple(g for g in GAINS if g.term in terms) + per_dof


@dataclasses.dataclass(frozen=True)
class Balance:
    """What the balance terms measure and act on (static, from the robot's model).

    legs : (n_feet, n_dofs) the leg map of :mod:`jaxdmp.dmp.coupling`: row f shifts the
        DMP DoF of foot f's fore-aft hip so that the foot moves forward
    trunk : the trunk's body id
    trunk_up : (3,) the trunk's up axis in its own frame (the world's up, standing)
    gains : the learned gains (:func:`gains_of`, per-DoF gains once per DMP DoF)
    """

    legs: tuple[tuple[float, ...], ...]
    trunk: int
    trunk_up: tuple[float, float, float]
    gains: tuple[Gain, ...]


@dataclasses.dataclass(frozen=True)
class Loop:
    """A robot's closed-loop gait (static: hashable, closed over by the programs).

    dmp : the gait's rhythmic DMP
    params : ``params(weights) -> RhythmicParams``
    to_targets : ``to_targets(y (..., n_dofs)) -> (..., nu)`` servo targets, rad
    dt : the control step, s (one DMP step per control step)
    warm : DMP steps run before the episode (open loop, from the DMP's start at g), so
        that the episode starts on the limit cycle at the gait's start phase
    foot_phase : (n_feet,) rad, the phase each foot's touchdown sets (NaN: not yet
        measured, see :func:`with_foot_phase`)
    feedback : "none" or a combination of :data:`TERMS` (:func:`parse_feedback`)
    gain : k of ``phase_coupling``
    balance : what the balance terms need (:func:`with_balance`); None without them
    """

    dmp: jaxdmp.RhythmicDMP
    params: Callable
    to_targets: Callable
    dt: float
    warm: int
    foot_phase: tuple[float, ...]
    feedback: str = "none"
    gain: float = COUPLING_GAIN
    balance: Balance | None = None

    @property
    def terms(self) -> tuple[str, ...]:
        return parse_feedback(self.feedback)

    def split(self, x):
        """``(weights, gains (n_gains,) in their units or None)`` from the parameters:
        the weights alone, or ``{"weights", "gains"}`` (gains over their scales) when
        the loop has balance terms."""
        if self.balance is None:
            return x, None
        scales = jnp.asarray([g.scale for g in self.balance.gains], x["gains"].dtype)
        return x["weights"], x["gains"] * scales


def slope_schedule(flat, up=None, down=None, up_slope: float = 0.1, down_slope: float = -0.1,
                   dead_band: float = 0.0) -> dict:
    """A slope-scheduled gait's parameters: the gait's own (``flat``, ``{"weights",
    "gains"}``) and those it runs on an uphill slope of ``up_slope`` rad (> 0) and a
    downhill one of ``down_slope`` rad (< 0); ``None`` for either: the flat gait's, so that
    direction is not scheduled. ``dead_band`` rad (>= 0, below both slopes' size): the
    flat gait runs alone while the estimate is within it (:func:`scheduled_params`).
    Arrays may carry leading batch axes (one per gait). ValueError for a slope of the
    wrong sign, or a dead band out of range."""
    if not up_slope > 0 or not down_slope < 0:
        raise ValueError(f"a slope schedule needs up_slope > 0 and down_slope < 0 rad; got "
                         f"{up_slope} and {down_slope}")
    if not 0.0 <= dead_band < min(up_slope, -down_slope):
        raise ValueError(f"a slope schedule's dead band must be >= 0 rad and below both "
                         f"slopes' size; got {dead_band} for {up_slope} and {down_slope}")
    if not (isinstance(flat, dict) and "gains" in flat):
        raise ValueError("a slope schedule blends gaits with balance terms ({weights, gains})")
    batch = np.shape(flat["gains"])[:-1]
    x = dict(weights=flat["weights"], gains=flat["gains"],
             up=flat if up is None else up, down=flat if down is None else down,
             up_slope=np.full(batch, up_slope, np.float32),
             down_slope=np.full(batch, down_slope, np.float32))
    if dead_band > 0:  # (none: no key, so the schedules of gaits without one keep their shape)
        x["dead_band"] = np.full(batch, dead_band, np.float32)
    return x


def is_scheduled(x) -> bool:
    """Whether the parameters ``x`` are a slope schedule (:func:`slope_schedule`)."""
    return isinstance(x, dict) and "up" in x


def scheduled_params(loop: Loop, x: dict, slope: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The weights and the gains (in their units) that a slope schedule ``x`` runs on a
    ground of estimated ``slope`` rad: with ``a = clip(slope / up_slope, 0, 1)`` and ``b =
    clip(slope / down_slope, 0, 1)`` (at most one is non-zero),
    ``p = p_flat + a (p_up - p_flat) + b (p_down - p_flat)`` for the weights and for the
    gains alike. At slope 0 it is the flat gait, from ``up_slope`` up the uphill gait and
    from ``down_slope`` down the downhill one. With a dead band ``d`` (``x["dead_band"]``),
    ``a = clip((slope - d) / (up_slope - d), 0, 1)`` and ``b = clip((slope + d) /
    (down_slope + d), 0, 1)``: the flat gait alone while ``|slope| <= d``, the estimate's
    noise on flat ground."""
    w0, g0 = loop.split(x)
    wu, gu = loop.split(x["up"])
    wd, gd = loop.split(x["down"])
    d = x.get("dead_band", 0.0)  # none: 0, and the blend is slope / up_slope exactly
    a = jnp.clip((slope - d) / (x["up_slope"] - d), 0.0, 1.0).astype(w0.dtype)
    b = jnp.clip((slope + d) / (x["down_slope"] + d), 0.0, 1.0).astype(w0.dtype)
    return w0 + a * (wu - w0) + b * (wd - w0), g0 + a * (gu - g0) + b * (gd - g0)


def check_feedback(feedback: str) -> None:
    parse_feedback(feedback)


def check_options(physics: str, feedback: str, randomize: bool) -> None:
    """A robot task's options: ``physics`` one of :data:`jaxdmp_envs.native.PHYSICS`,
    ``feedback`` one of :data:`FEEDBACKS`; closed-loop gaits and random conditions run on
    MJX only (ValueError otherwise)."""
    native.check_physics(physics)
    check_feedback(feedback)
    if parse_feedback(feedback) and physics != "mjx":
        raise ValueError(f"closed-loop gaits (feedback {feedback!r}) run on MJX physics; "
                         f"got physics {physics!r}")
    if randomize and physics != "mjx":
        raise ValueError(f"randomized conditions run on MJX physics; got physics {physics!r}")


def dmp_start(loop: Loop, params) -> jaxdmp.DMPState:
    """The DMP's state at the episode's start: ``loop.warm`` steps from its start at g."""
    s0 = jaxdmp.initial_state(loop.dmp, params)
    dt = jnp.asarray(loop.dt, params.tau.dtype)
    return jax.lax.fori_loop(0, loop.warm, lambda _, s: step_unchecked(loop.dmp, params, s, dt),
                             s0)


@functools.partial(jax.jit, static_argnames=("loop", "n_steps"))
def open_loop_targets(loop: Loop, weights: jax.Array, n_steps: int) -> tuple[jax.Array, jax.Array]:
    """The servo targets (n + 1, nu) rad and the phases (n + 1,) rad of the loop's DMP
    run without feedback (the open-loop gait)."""
    params = loop.params(weights)
    dt = jnp.asarray(loop.dt, weights.dtype)

    def body(s, _):
        s = step_unchecked(loop.dmp, params, s, dt)
        return s, (loop.to_targets(s.y), s.phase)

    s0 = dmp_start(loop, params)
    _, out = jax.lax.scan(body, s0, None, length=n_steps)
    return common.stack_instants((loop.to_targets(s0.y), s0.phase), out)


def contact_distances(env: common.GaitEnv, d: mjx.Data) -> jax.Array:
    """Each foot's nearest contact distance to the ground (n_feet,) m: the contact pairs'
    signed distances (negative in penetration), a large value for a foot without one."""
    con = d._impl.contact  # MJX's contact list: one entry (or a heightfield's few) per pair
    feet = jnp.asarray(env.feet)
    mine = jnp.any(con.geom[None, :, :] == feet[:, None, None], axis=-1)  # (n_feet, ncon)
    return jnp.min(jnp.where(mine, con.dist[None, :], 1.0), axis=-1)


def contact_normals(env: common.GaitEnv, d: mjx.Data) -> jax.Array:
    """Each foot's nearest contact's normal (n_feet, 3), a unit vector in the world of
    either sign (MuJoCo's contact frame's first axis); the world's z for a foot without
    one."""
    con = d._impl.contact
    feet = jnp.asarray(env.feet)
    mine = jnp.any(con.geom[None, :, :] == feet[:, None, None], axis=-1)  # (n_feet, ncon)
    k = jnp.argmin(jnp.where(mine, con.dist[None, :], jnp.inf), axis=-1)
    z = jnp.asarray([0.0, 0.0, 1.0], con.frame.dtype)
    return jnp.where(jnp.any(mine, axis=-1)[:, None], con.frame[k, 0], z)


def contact_points(env: common.GaitEnv, d: mjx.Data) -> jax.Array:
    """Each foot's nearest contact's point (n_feet, 3) m, in the world (MuJoCo's: midway
    between the two surfaces); the foot's centre for a foot without one."""
    con = d._impl.contact
    feet = jnp.asarray(env.feet)
    mine = jnp.any(con.geom[None, :, :] == feet[:, None, None], axis=-1)  # (n_feet, ncon)
    dist = jnp.where(mine, con.dist[None, :], jnp.inf)
    k = jnp.argmin(dist, axis=-1)
    return jnp.where(jnp.any(mine, axis=-1)[:, None], con.pos[k], d.geom_xpos[feet])


def heightfield_geoms(m: mjx.Model | mujoco.MjModel) -> tuple[int, ...]:
    """The ids of the model's heightfield geoms (static)."""
    return tuple(int(g) for g in np.flatnonzero(np.asarray(m.geom_type)
                                                == int(mujoco.mjtGeom.mjGEOM_HFIELD)))


def ground_height(m: mjx.Model, d: mjx.Data, geom: int, xy: jax.Array) -> jax.Array:
    """The height (..., ) m of heightfield geom ``geom``'s surface at the world points
    ``xy`` (..., 2) m, as MuJoCo triangulates it: each grid cell split into two triangles
    along its diagonal from (row, col) to (row + 1, col + 1), with the heights of
    ``m.hfield_data`` (``nrow x ncol``, row-major, rows along y). The geom's frame is
    taken as axis-aligned (as :func:`jaxdmp_envs.robustness.terrain_model` builds it).
    Outside the heightfield's footprint: -inf (no ground there)."""
    h = int(m.geom_dataid[geom])
    nrow, ncol = int(m.hfield_nrow[h]), int(m.hfield_ncol[h])
    adr = int(m.hfield_adr[h])
    sx, sy, sz, _ = (float(v) for v in np.asarray(m.hfield_size[h]))
    z = m.hfield_data[adr:adr + nrow * ncol].reshape(nrow, ncol)
    local = xy - d.geom_xpos[geom, :2]
    u = (local[..., 0] + sx) / (2 * sx) * (ncol - 1)
    v = (local[..., 1] + sy) / (2 * sy) * (nrow - 1)
    inside = (u >= 0) & (u <= ncol - 1) & (v >= 0) & (v <= nrow - 1)
    c = jnp.clip(jnp.floor(u), 0, ncol - 2).astype(jnp.int32)
    r = jnp.clip(jnp.floor(v), 0, nrow - 2).astype(jnp.int32)
    fx, fy = jnp.clip(u - c, 0.0, 1.0), jnp.clip(v - r, 0.0, 1.0)
    z00, z10 = z[r, c], z[r, c + 1]
    z01, z11 = z[r + 1, c], z[r + 1, c + 1]
    lower = z00 + fx * (z10 - z00) + fy * (z11 - z10)  # fx >= fy: (0,0), (1,0), (1,1)
    upper = z00 + fy * (z01 - z00) + fx * (z11 - z01)  # fx < fy: (0,0), (0,1), (1,1)
    top = d.geom_xpos[geom, 2] + sz * jnp.where(fx >= fy, lower, upper)
    return jnp.where(inside, top, -jnp.inf)


def foot_distances(env: common.GaitEnv, d: mjx.Data, m: mjx.Model | None = None
                   ) -> jax.Array:
    """Each foot's distance to the ground (n_feet,) m, negative in penetration: its
    nearest contact's (:func:`contact_distances`), and, on a model ``m`` with a
    heightfield, at most the height of the foot's lowest point over the heightfield's
    surface below the foot's centre (:func:`ground_height`).

    On a plane MuJoCo reports the distance of a foot that hovers above it, so the contacts
    alone give it. Over a heightfield MJX reports a contact only where the foot
    penetrates, so a foot that hovers a few millimetres up would read as no contact at all
    (a lift-off, and its next contact a touchdown); its height over the surface gives the
    hover. ``m`` None, or a model without a heightfield: the contacts alone."""
    dist = contact_distances(env, d)
    if m is None or not heightfield_geoms(m):
        return dist
    feet = jnp.asarray(env.feet)
    ground = jnp.max(jnp.stack([ground_height(m, d, g, d.geom_xpos[feet, :2])
                                for g in heightfield_geoms(m)]), axis=0)
    return jnp.minimum(dist, (env.foot_bottoms(d) - ground).astype(dist.dtype))


def episode(env: common.GaitEnv, sys: mjx.Model, loop: Loop, weights,
            n_steps: int, c: robustness.Condition | None = None, trunk: int = 1,
            root_vx: jax.Array | float = 0.0, record: Callable | None = None,
            estimates: bool = False):
    """One closed-loop episode of ``n_steps`` control steps on the MJX model ``sys``
    under condition ``c`` (default: the model as it is; ``trunk``: the id of the body
    that its push acts on), from ``env.reset_to(q0,
    root_vx)`` with q0 the DMP's targets at the start. ``weights``: the gait's weights,
    or ``{"weights", "gains"}`` for a loop with balance terms (:meth:`Loop.split`), or a
    slope schedule of such gaits (:func:`slope_schedule`: the gait's weights and gains at
    each control step are :func:`scheduled_params` of the slope estimated before it).

    Returns ``(Episode, targets (n + 1, nu) rad, phase (n + 1,) rad, touchdown (n + 1,
    n_feet) bool)``: the phase after each step's feedback, and the touchdowns it saw.
    With ``record(d) -> pytree`` of an ``mjx.Data``, what it returned at each instant,
    stacked (n + 1, ...), comes fifth. With ``estimates`` (balance terms only), the slope
    estimate (n + 1,) rad comes last: the one that step ``i`` reads at ``i``, and after
    the last step at ``n``.
    """
    terms = loop.terms
    c = robustness.nominal(env.mj_model) if c is None else c
    m = robustness.apply(sys, c)
    schedule = weights if is_scheduled(weights) else None
    balance = loop.balance is not None and any(t in BALANCE for t in terms)
    if estimates and not balance:
        raise ValueError("the slope estimate is a balance feedback's "
                         f"({', '.join(BALANCE)}); got {loop.feedback!r}")
    if schedule is not None and not balance:
        raise ValueError("a slope schedule needs the slope estimate of a feedback with "
                         f"balance terms ({', '.join(BALANCE)}); got {loop.feedback!r}")
    weights, gains = loop.split(weights)
    params = loop.params(weights)
    dt = jnp.asarray(loop.dt, weights.dtype)
    tau = params.tau
    s0 = dmp_start(loop, params)
    q0 = loop.to_targets(s0.y).astype(env.dtype)
    d0 = robustness.start(env, m, q0, root_vx)
    foot_phase = jnp.asarray(loop.foot_phase, weights.dtype)
    contact0 = foot_distances(env, d0, m) < DOWN
    couple = "phase_coupling" in terms
    slipping = balance and "slip" in terms
    if balance:
        sense = _Sensing(env, m, loop.balance, loop.dt, weights.dtype,
                         from_contacts="contact_slope" in terms)
        def named(values):  # the gains by name, as the balance terms read them
            return dict(zip((g.name for g in loop.balance.gains), values, strict=True))

        gain = named(gains)
        felt0 = sense.start(d0)

    def body(carry, i):
        d, s, contact, measured, seen = carry[:5]
        slip_state = carry[6] if slipping else None  # (estimate m/s, distances (n_feet,) m)
        coupling = None
        if couple:  # pulls towards the stepping's phase once a touchdown was seen; the
            # measured phase at the step's midpoint (it advances at 1 / tau meanwhile)
            coupling = PhaseCoupling(measured + dt / (2 * tau), jnp.where(seen, loop.gain, 0.0))
        step_params = params
        if balance:
            felt = carry[5]
            step_gain = gain
            if schedule is not None:  # the gait for the slope estimated so far
                w_now, g_now = scheduled_params(loop, schedule, felt.slope)
                step_params = loop.params(w_now)
                step_gain = named(g_now)
            slip = slip_state[0] if slipping else None
            parts = _balance_terms(loop.balance, terms, step_gain, felt, contact, slip)
            coupling = couplings.Sum(tuple(parts) + (() if coupling is None else (coupling,)))
        s = step_unchecked(loop.dmp, step_params, s, dt, coupling=coupling)
        q = loop.to_targets(s.y).astype(env.dtype)
        before = d
        d = robustness.advance(env, m, d, q, c, i, trunk)
        h = foot_distances(env, d, m)
        now = jnp.where(contact, h < UP, h < DOWN)
        td = now & ~contact
        landed = jnp.any(td)
        value = foot_phase[jnp.argmax(td)]  # the first foot that landed
        if "phase_reset" in terms:
            s = reset_phase(s, landed, value)
        measured = jnp.where(landed, value, jnp.mod(measured + dt / tau, 2 * math.pi))
        carry = (d, s, now, measured, seen | landed)
        if balance:
            carry += (sense.update(felt, d, contact, now, td),)
        if slipping:
            carry += (sense.slip(slip_state, before, d, h),)
        out = (common.snapshot(d), q, s.phase, td)
        if record is not None:
            out += (record(d),)
        return carry, out + ((carry[5].slope,) if estimates else ())

    carry0 = (d0, s0, contact0, s0.phase, jnp.asarray(False))
    if balance:
        carry0 += (felt0,)
    if slipping:
        carry0 += ((jnp.zeros((), weights.dtype), foot_distances(env, d0, m)),)
    _, outs = jax.lax.scan(body, carry0, jnp.arange(n_steps))
    first = (common.snapshot(d0), q0, s0.phase, jnp.zeros_like(contact0))
    if record is not None:
        first += (record(d0),)
    if estimates:
        first += (felt0.slope,)
    return common.stack_instants(first, outs)


class Felt(NamedTuple):
    """What the balance terms read, measured after each control step (scalars, m, rad,
    s): the trunk's pitch from the vertical and its rate, the centre of mass's forward
    position and velocity, its offset from the stance feet, and the slope estimate."""

    pitch: jax.Array
    pitch_rate: jax.Array
    com: jax.Array
    velocity: jax.Array
    offset: jax.Array
    slope: jax.Array


class _Sensing:
    """The balance terms' measurements on model ``m`` (its gravity gives the vertical)."""

    def __init__(self, env: common.GaitEnv, m: mjx.Model, b: Balance, dt, dtype,
                 from_contacts: bool = False):
        self.env, self.m, self.b, self.dt = env, m, b, jnp.asarray(dt, dtype)
        self.from_contacts = from_contacts  # contact_slope: the slope from contact normals
        g = jnp.asarray(m.opt.gravity, dtype)
        self.up = -g / jnp.linalg.norm(g)
        x = jnp.asarray([1.0, 0.0, 0.0], dtype)
        f = x - jnp.dot(x, self.up) * self.up
        self.forward = f / jnp.linalg.norm(f)
        self.feet = jnp.asarray(env.feet)
        self.dtype = dtype

    def pitch(self, d: mjx.Data) -> jax.Array:
        """rad, positive leaning back: the trunk's up axis against the vertical, in the
        plane of the vertical and the forward direction."""
        u = d.xmat[self.b.trunk] @ jnp.asarray(self.b.trunk_up, d.xmat.dtype)
        return jnp.arctan2(-jnp.dot(u, self.forward), jnp.dot(u, self.up)).astype(self.dtype)

    def com(self, d: mjx.Data) -> jax.Array:
        return jnp.dot(d.subtree_com[self.b.trunk], self.forward).astype(self.dtype)

    def feet_s(self, d: mjx.Data) -> jax.Array:
        return (d.geom_xpos[self.feet] @ self.forward).astype(self.dtype)

    def offset(self, d, contact, last) -> jax.Array:
        w = contact.astype(self.dtype)
        n = jnp.sum(w)
        feet = jnp.sum(w * self.feet_s(d)) / jnp.maximum(n, 1.0)
        return jnp.where(n > 0, self.com(d) - feet, last)

    def start(self, d0: mjx.Data) -> Felt:
        z = jnp.zeros((), self.dtype)
        contact = foot_distances(self.env, d0, self.m) < DOWN
        slope = z
        if self.from_contacts:  # the filter starts at the first measurement
            measured, valid = self.stance_slope(d0, contact)
            slope = jnp.where(valid, measured, z)
        return Felt(self.pitch(d0), z, self.com(d0), z, self.offset(d0, contact, z), slope)

    def stance_slope(self, d: mjx.Data, contact) -> tuple[jax.Array, jax.Array]:
        """``(slope rad, valid)``: the mean slope of the contact normals of the feet in
        ``contact`` (n_feet,) bool, valid where one is."""
        each = couplings.normal_slope(contact_normals(self.env, d).astype(self.dtype),
                                      self.up, self.forward)
        w = contact.astype(self.dtype)
        n = jnp.sum(w)
        return jnp.sum(w * each) / jnp.maximum(n, 1.0), n > 0

    def update(self, felt: Felt, d: mjx.Data, before, now, td) -> Felt:
        pitch, com = self.pitch(d), self.com(d)
        if self.from_contacts:
            slope, valid = self.stance_slope(d, now)
            estimate = couplings.low_pass(felt.slope, slope, valid, CONTACT_SLOPE_RATE)
        else:
            first = jnp.arange(td.shape[0]) == jnp.argmax(td)
            landed = (first & td).astype(self.dtype)
            slope, valid = couplings.ground_slope(
                d.geom_xpos[self.feet].astype(self.dtype), self.up, self.forward,
                before.astype(self.dtype), landed)
            estimate = couplings.low_pass(felt.slope, slope, valid, SLOPE_RATE)
        return Felt(pitch, (pitch - felt.pitch) / self.dt, com, (com - felt.com) / self.dt,
                    self.offset(d, now, felt.offset), estimate)

    def slip(self, state, before: mjx.Data, d: mjx.Data, h: jax.Array):
        """The slip estimate after a control step from ``before`` to ``d``: ``state`` is
        ``(estimate m/s, the feet's distances (n_feet,) m before the step)``, ``h`` their
        distances after it. The step's measurement is the fastest sliding speed of a
        foot loaded (in penetration) before and after the step
        (:func:`jaxdmp.dmp.coupling.contact_slip`); the estimate low-passes it
        (:data:`SLIP_RATE`) and holds while no foot is loaded."""
        estimate, h_before = state
        speed = couplings.contact_slip(
            contact_points(self.env, before).astype(self.dtype),
            before.geom_xpos[self.feet].astype(self.dtype),
            before.geom_xmat[self.feet].astype(self.dtype),
            d.geom_xpos[self.feet].astype(self.dtype),
            d.geom_xmat[self.feet].astype(self.dtype), self.up, self.dt)
        loaded = (h_before < 0) & (h < 0)
        measured = jnp.max(jnp.where(loaded, speed, 0.0))
        return couplings.low_pass(estimate, measured, jnp.any(loaded), SLIP_RATE), h


def _balance_terms(b: Balance, terms, gain: dict, felt: Felt, contact,
                   slip: jax.Array | None = None) -> list:
    """The balance couplings of ``terms`` from the measurements ``felt``, the feet's
    contacts (n_feet,) bool (stance) and, for ``slip``, the slip estimate (m/s)."""
    legs = jnp.asarray(b.legs, felt.pitch.dtype)
    stance = contact.astype(felt.pitch.dtype)
    parts = []
    if "posture" in terms:
        target = gain["pitch_ref"]
        if "lean" in terms:
            target = target + couplings.slope_lean_target(felt.slope, gain["k_lean"])
        parts.append(couplings.Posture(felt.pitch, felt.pitch_rate, stance, legs, gain["kp"],
                                       gain["kd"], target))
    elif "lean" in terms:
        parts.append(couplings.SlopeLean(felt.slope, legs, gain["k_lean"]))
    if "slope_shift" in terms:
        k = jnp.stack([gain[g.name] for g in b.gains if g.term == "slope_shift"])
        parts.append(couplings.SlopeShift(felt.slope, k))
    if "placement" in terms:
        parts.append(couplings.FootPlacement(felt.offset, felt.velocity, 1.0 - stance, legs,
                                             gain["cd"], gain["cv"], gain["offset_ref"],
                                             gain["velocity_ref"]))
    if "slip" in terms:
        parts.append(couplings.SlipResponse(slip, 1.0 - stance, legs, gain["k_step"],
                                            gain["k_cadence"]))
    return parts


def recorded(env: common.GaitEnv, loop: Loop | None, open_targets: Callable, n_steps: int,
             record: Callable | None = None) -> Callable:
    """``run(weights, sys, c=None, trunk=1, root_vx=0.0) -> (EpisodeRecord, targets (n + 1,
    nu) rad)``: a gait's episode of ``n_steps`` control steps on the MJX model ``sys``
    under condition ``c`` (default: the model as it is; ``trunk`` is the pushed body's
    id). Open loop when ``loop`` is None (the targets ``open_targets(weights)``, run by
    :func:`jaxdmp_envs.robustness.episode`), else closed loop (:func:`episode`). With
    ``record(d)``, what it recorded at each instant comes third (as the episodes'
    ``record``)."""
    def run(weights, sys, c=None, trunk=1, root_vx=0.0):
        if loop is None:
            q = open_targets(weights)
            c = robustness.nominal(env.mj_model) if c is None else c
            out = robustness.episode(env, sys, q, c, trunk, root_vx, record=record)
            if record is None:
                return env.record(out), q
            return env.record(out[0]), q, out[1]
        out = episode(env, sys, loop, weights, n_steps, c, trunk, root_vx, record=record)
        if record is None:
            return env.record(out[0]), out[1]
        return env.record(out[0]), out[1], out[4]

    return run


def touchdown_phase(env: common.GaitEnv, targets: np.ndarray, phase: np.ndarray,
                    offset: np.ndarray) -> float:
    """The phase (rad) at which an open-loop gait touches down: its ``targets`` (n + 1,
    nu) replayed in C MuJoCo (the env's tuned model) from ``env.reset_to(targets[0])``;
    at each touchdown of foot j before a fall, the DMP phase ``phase`` (n + 1,) minus
    the foot's ``offset[j]``; their circular mean. NaN if no foot touched down."""
    mj = env.mj_model
    d = mujoco.MjData(mj)
    targets = np.asarray(targets, np.float64)
    d.qpos[:] = mj.qpos0
    d.qpos[env.joint_qpos] = targets[0]
    mujoco.mj_kinematics(mj, d)  # env.initial_qpos: the lowest foot on the floor
    d.qpos[env.height_qpos] -= np.min(env.foot_bottoms_mj(d))
    d.ctrl[:] = targets[0]
    mujoco.mj_forward(mj, d)
    low, high = mj.actuator_ctrlrange.T
    heights, qpos, sensors = ([env.foot_bottoms_mj(d)], [d.qpos.copy()],
                              [d.sensordata.copy()])
    for q in targets[1:]:
        d.ctrl[:] = np.clip(q, low, high)
        for _ in range(env.n_frames):
            mujoco.mj_step(mj, d)
        heights.append(env.foot_bottoms_mj(d))
        qpos.append(d.qpos.copy())
        sensors.append(d.sensordata.copy())
    h = np.array(heights)
    fallen = np.asarray(env.fallen(np.array(qpos), np.array(sensors))) > 0
    alive = np.cumsum(fallen) == 0
    contact = np.zeros_like(h, bool)
    contact[0] = h[0] < DOWN
    for k in range(1, len(h)):
        contact[k] = np.where(contact[k - 1], h[k] < UP, h[k] < DOWN)
    td = contact[1:] & ~contact[:-1] & alive[1:, None]
    k, j = np.nonzero(td)
    if not len(k):
        return float("nan")
    angles = np.asarray(phase)[k + 1] - np.asarray(offset)[j]
    return float(np.mod(np.angle(np.mean(np.exp(1j * angles))), 2 * math.pi))


def with_foot_phase(env: common.GaitEnv, loop: Loop, weights, foot_offset, n_steps: int) -> Loop:
    """``loop`` with its feet's set phases measured on the open-loop gait of ``weights``
    (:func:`touchdown_phase`): ``phi_0 + foot_offset`` (n_feet,) rad, with phi_0 the
    touchdown phase of the feet at offset 0."""
    q, phase = jax.tree.map(np.asarray, open_loop_targets(loop, jnp.asarray(weights), n_steps))
    foot_offset = np.asarray(foot_offset, np.float64)
    phi0 = touchdown_phase(env, q, phase, foot_offset)
    return dataclasses.replace(loop, foot_phase=tuple(
        float(v) for v in np.mod(phi0 + foot_offset, 2 * math.pi)))


def with_balance(loop: Loop, env: common.GaitEnv, robot, weights) -> Loop:
    """``loop`` with what its balance terms need (:class:`Balance`), from the robot's
    description (:class:`jaxdmp_envs.robot.Robot`: its legs' joints, feet and trunk) and
    the env's model in the stand pose; ``loop`` itself when it has none. ``weights``: any
    of the gait's weights (the DMP's goal is read from them).

    Each foot's fore-aft hip is the first joint of its leg, from the trunk, whose axis
    is within 45 degrees of the lateral (y) axis; its sign is that of the foot's forward
    velocity per unit of the joint's (MuJoCo's Jacobian). Its DMP DoF, and the
    DoF's factor on the hip's target, come from the Jacobian of ``loop.to_targets`` at
    the DMP's goal; legs that share a DoF (a trot's diagonal pairs) share its shift."""
    if not gains_of(loop.feedback):
        return loop
    mj = env.mj_model
    d = mujoco.MjData(mj)
    d.qpos[:] = mj.qpos0
    d.qpos[env.joint_qpos] = np.asarray(robot.stand)
    mujoco.mj_kinematics(mj, d)
    mujoco.mj_comPos(mj, d)
    goal = np.asarray(loop.params(jnp.asarray(weights, jnp.float32)).goal, np.float32)
    a = np.asarray(jax.jacfwd(loop.to_targets)(jnp.asarray(goal)))
    a = np.where(np.abs(a) < 1e-6, 0.0, a)  # (nu, n_dofs)
    gains = gains_of(loop.feedback, n_dofs=a.shape[1])
    rows, dofs = [], []
    for foot, leg in zip(robot.feet, robot.leg_joints, strict=True):
        hip = None
        for k in leg:
            jid = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_JOINT, robot.joints[k])
            if abs(d.xaxis[jid][1]) >= math.cos(math.pi / 4):
                hip = (k, jid)
                break
        if hip is None:
            raise ValueError(f"balance feedback: the leg of foot {foot!r} has no joint about "
                             f"the lateral axis (a fore-aft hip)")
        k, jid = hip
        gid = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_GEOM, foot)
        jacp = np.zeros((3, mj.nv))
        mujoco.mj_jacGeom(mj, d, jacp, None, gid)
        sign = np.sign(jacp[0, mj.jnt_dofadr[jid]]) or 1.0
        row = a[k]
        if not np.any(row):
            raise ValueError(f"balance feedback: no DMP DoF drives the hip {robot.joints[k]!r}")
        rows.append(sign * row / np.dot(row, row))
        dofs.append(np.nonzero(row)[0])
    rows = np.array(rows)
    share = np.zeros(rows.shape[1])
    for nz in dofs:
        share[nz] += 1
    rows = rows / np.maximum(share, 1.0)
    trunk = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_BODY, robot.trunk)
    up = d.xmat[trunk].reshape(3, 3).T @ np.array([0.0, 0.0, 1.0])
    b = Balance(tuple(tuple(float(v) for v in r) for r in rows), int(trunk),
                tuple(float(v) for v in up), gains)
    return dataclasses.replace(loop, balance=b)


def initial_gains(loop: Loop, speed: float) -> np.ndarray:
    """The learned gains' start (n_gains,) over their scales: every gain 0 (the gait as
    it runs open loop), ``velocity_ref`` at ``speed`` m/s."""
    if loop.balance is None:
        return np.zeros(0, np.float32)
    return np.array([speed / g.scale if g.name == "velocity_ref" else 0.0
                     for g in loop.balance.gains], np.float32)
