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

A foot is in contact when its nearest contact with the ground is closer than
``DOWN`` m; it lifts off above ``UP`` m (the gait metrics' hysteresis). The contacts are
MuJoCo's, so they hold on rough ground and slopes. A foot's set phase is the phase at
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

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from jaxdmp_envs import common, native, robustness
from mujoco import mjx

import jaxdmp
from jaxdmp.dmp.coupling import PhaseCoupling, reset_phase
from jaxdmp.dmp.integrate import step_unchecked

FEEDBACKS = ("none", "phase_reset", "phase_coupling")
DOWN, UP = 0.002, 0.006  # m: contact hysteresis, as common.contact_states
COUPLING_GAIN = 2.0  # k of phase_coupling (per unit of tau): errors decay as exp(-k t / tau)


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
    feedback : one of :data:`FEEDBACKS`
    gain : k of ``phase_coupling``
    """

    dmp: jaxdmp.RhythmicDMP
    params: Callable
    to_targets: Callable
    dt: float
    warm: int
    foot_phase: tuple[float, ...]
    feedback: str = "none"
    gain: float = COUPLING_GAIN


def check_feedback(feedback: str) -> None:
    if feedback not in FEEDBACKS:
        raise ValueError(f"feedback must be one of {', '.join(FEEDBACKS)}; got {feedback!r}")


def check_options(physics: str, feedback: str, randomize: bool) -> None:
    """A robot task's options: ``physics`` one of :data:`jaxdmp_envs.native.PHYSICS`,
    ``feedback`` one of :data:`FEEDBACKS`; closed-loop gaits and random conditions run on
    MJX only (ValueError otherwise)."""
    native.check_physics(physics)
    check_feedback(feedback)
    if feedback != "none" and physics != "mjx":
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


def foot_distances(env: common.GaitEnv, d: mjx.Data) -> jax.Array:
    """Each foot's nearest contact distance to the ground (n_feet,) m: the contact pairs'
    signed distances (negative in penetration), a large value for a foot without one."""
    con = d._impl.contact  # MJX's contact list: one entry (or a heightfield's few) per pair
    feet = jnp.asarray(env.feet)
    mine = jnp.any(con.geom[None, :, :] == feet[:, None, None], axis=-1)  # (n_feet, ncon)
    return jnp.min(jnp.where(mine, con.dist[None, :], 1.0), axis=-1)


def episode(env: common.GaitEnv, sys: mjx.Model, loop: Loop, weights: jax.Array,
            n_steps: int, c: robustness.Condition | None = None, trunk: int = 1,
            root_vx: jax.Array | float = 0.0):
    """One closed-loop episode of ``n_steps`` control steps on the MJX model ``sys``
    under condition ``c`` (default: the model as it is; ``trunk``: the id of the body
    that its push acts on), from ``env.reset_to(q0,
    root_vx)`` with q0 the DMP's targets at the start.

    Returns ``(Episode, targets (n + 1, nu) rad, phase (n + 1,) rad, touchdown (n + 1,
    n_feet) bool)``: the phase after each step's feedback, and the touchdowns it saw.
    """
    check_feedback(loop.feedback)
    c = robustness.nominal(env.mj_model) if c is None else c
    m = robustness.apply(sys, c)
    params = loop.params(weights)
    dt = jnp.asarray(loop.dt, weights.dtype)
    tau = params.tau
    s0 = dmp_start(loop, params)
    q0 = loop.to_targets(s0.y).astype(env.dtype)
    d0 = robustness.start(env, m, q0, root_vx)
    foot_phase = jnp.asarray(loop.foot_phase, weights.dtype)
    contact0 = foot_distances(env, d0) < DOWN
    couple = loop.feedback == "phase_coupling"

    def body(carry, i):
        d, s, contact, measured, seen = carry
        coupling = None
        if couple:  # pulls towards the stepping's phase once a touchdown was seen; the
            # measured phase at the step's midpoint (it advances at 1 / tau meanwhile)
            coupling = PhaseCoupling(measured + dt / (2 * tau), jnp.where(seen, loop.gain, 0.0))
        s = step_unchecked(loop.dmp, params, s, dt, coupling=coupling)
        q = loop.to_targets(s.y).astype(env.dtype)
        d = robustness.advance(env, m, d, q, c, i, trunk)
        h = foot_distances(env, d)
        now = jnp.where(contact, h < UP, h < DOWN)
        td = now & ~contact
        landed = jnp.any(td)
        value = foot_phase[jnp.argmax(td)]  # the first foot that landed
        if loop.feedback == "phase_reset":
            s = reset_phase(s, landed, value)
        measured = jnp.where(landed, value, jnp.mod(measured + dt / tau, 2 * math.pi))
        carry = (d, s, now, measured, seen | landed)
        return carry, (common.snapshot(d), q, s.phase, td)

    carry0 = (d0, s0, contact0, s0.phase, jnp.asarray(False))
    _, (ep, q, phase, td) = jax.lax.scan(body, carry0, jnp.arange(n_steps))
    first = (common.snapshot(d0), q0, s0.phase, jnp.zeros_like(contact0))
    return common.stack_instants(first, (ep, q, phase, td))


def recorded(env: common.GaitEnv, loop: Loop | None, open_targets: Callable, n_steps: int
             ) -> Callable:
    """``run(weights, sys, c=None, trunk=1, root_vx=0.0) -> (EpisodeRecord, targets (n + 1,
    nu) rad)``: a gait's episode of ``n_steps`` control steps on the MJX model ``sys``
    under condition ``c`` (default: the model as it is; ``trunk`` is the pushed body's
    id). Open loop when ``loop`` is None (the targets ``open_targets(weights)``, run by
    :func:`jaxdmp_envs.robustness.episode`), else closed loop (:func:`episode`)."""
    def run(weights, sys, c=None, trunk=1, root_vx=0.0):
        if loop is None:
            q = open_targets(weights)
            c = robustness.nominal(env.mj_model) if c is None else c
            return env.record(robustness.episode(env, sys, q, c, trunk, root_vx)), q
        ep, q, _, _ = episode(env, sys, loop, weights, n_steps, c, trunk, root_vx)
        return env.record(ep), q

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
