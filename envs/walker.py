"""The five-link planar biped in MJX: Brax environment, rhythmic-DMP gait, cost, task.

Joint order (the report's Table II order): hip_left, hip_right, knee_left, knee_right.

Angle convention. All hinges turn about -y, so a positive hip angle swings the thigh
forward (flexion) and a knee bends at negative angles; 0 is the straight, vertical
leg. The report measures hips from the torso's axis, so a straight hip reads pi there:
``q_ours = q_report - (pi, pi, 0, 0)`` (:func:`from_report`). Its joint limits
``q_min = (2.8, 2.8, -2.6, -2.6)``, ``q_max = (4.7, 4.7, 0, 0)`` become hips in
[-0.342, 1.558] rad and knees in [-2.6, 0] rad; its torso limits [-1.04, 1.0] rad are
our fall condition on the torso pitch (positive pitch leans the torso back).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxdmp_envs import common
from jaxdmp_envs import feedback as closed_loop
from jaxdmp_envs.robot import GaitPlan, Robot
from jaxdmp_envs.robustness import RobotSuite
from jaxdmp_envs.task import gait_task

import jaxdmp
from jaxdmp.training import Task

XML = common.ASSETS / "walker.xml"
JOINTS = ("hip_left", "hip_right", "knee_left", "knee_right")
REPORT_OFFSET = np.array([math.pi, math.pi, 0.0, 0.0])
KP = np.array([632.5, 885.6, 463.4, 643.7])  # Table II k_pos, N m / rad
KV = np.array([14.5, 13.2, 38.6, 40.6])  # Table II k_vel, N m s / rad
Q_MIN = np.array([2.8, 2.8, -2.6, -2.6]) - REPORT_OFFSET
Q_MAX = np.array([4.7, 4.7, 0.0, 0.0]) - REPORT_OFFSET
PITCH_RANGE = (-1.04, 1.0)  # Table II torso limits, rad
MIN_HIP_HEIGHT = 0.5  # m; the hip stands at 0.8 m
FOOT_RADIUS = 0.2  # m, arc feet (see the MJCF)
ROOT_Z0 = 0.82  # m, the torso body's height in the MJCF (root_z = 0 there)
STAND = np.array([0.15, 0.15, -0.3, -0.3])  # rad, the reset pose for generic RL


def from_report(q_report) -> np.ndarray:
    """Map joint angles from the report's convention (hips about pi) to ours."""
    return np.asarray(q_report) - REPORT_OFFSET


class Walker(common.GaitEnv):
    """Brax ``Env`` of the five-link biped on MJX
    (:class:`jaxdmp_envs.common.GaitEnv`).

    Actions are in [-1, 1]^4 and map linearly onto the joint ranges (the position
    servos' targets); :meth:`action_from_targets` converts joint targets in rad.
    Observation: qpos without root x, then qvel (13 values). ``done`` when the walker
    falls: hip below 0.5 m or torso pitch outside [-1.04, 1.0] rad.

    Parameters: see :class:`jaxdmp_envs.common.GaitEnv`.
    """

    xml = XML
    foot_geoms = ("foot_left", "foot_right")
    stand = STAND
    foot_radius = FOOT_RADIUS
    height_qpos = 1  # root_z; qpos[0] is root_x

    def fallen(self, qpos: jax.Array, sensordata: jax.Array) -> jax.Array:
        """Hip below 0.5 m or torso pitch outside the report's torso limits."""
        hip = ROOT_Z0 + qpos[..., 1]
        pitch = qpos[..., 2]
        return ((hip < MIN_HIP_HEIGHT) | (pitch < PITCH_RANGE[0]) | (pitch > PITCH_RANGE[1])
                ).astype(jnp.float32)


# --- the DMP gait ---------------------------------------------------------------------

PERIOD = 0.6  # s, one gait cycle (two steps)
TAU = PERIOD / (2.0 * math.pi)
GOAL = np.array([0.45, 0.45, -0.2, -0.2])  # rad, the report's centres of oscillation (Table II)
PHASE_OFFSET = np.array([0.0, math.pi, 0.0, math.pi])  # right leg half a cycle behind
START_PHASE = math.pi  # episodes start here: legs together (both hips at g)
TARGET_MARGIN = 0.05  # rad: squashed targets stay this far inside the joint ranges
KNEE_BEND = 0.15  # rad: the least knee flexion a squashed target asks for
TARGET_SOFTNESS = 0.05  # rad: width of the squash's bend near each bound
# The squashed targets' range (rad), in JOINTS order. The knees' tops keep the servos
# pulling the knees bent: with targets up to 0.05 rad from straight, the stance knees
# of the gaits CMA-ES learned sat at their stops 21-32% of the time.
TARGET_LOW = Q_MIN + TARGET_MARGIN
TARGET_HIGH = np.minimum(Q_MAX - TARGET_MARGIN, [np.inf, np.inf, -KNEE_BEND, -KNEE_BEND])


@dataclasses.dataclass(frozen=True)
class Gait:
    """How a parameter vector becomes the four servo targets.

    Both gaits drive the four joints with rhythmic DMPs (alpha_z = 25, beta_z = 6.25,
    a 0.6 s cycle) that share one canonical system; the right leg's phase lags the
    left's by pi.

    symmetric : the parameters are the left leg's weights, (2, K) for (hip, knee); the
        right leg is the left leg half a cycle later, so the legs take turns by
        construction (as the quadruped's trot copies its diagonal legs). Otherwise each
        of the four joints has its own weights, (4, K) (the report's parameterization).
    squash : the DMP output passes through :func:`squash` into
        [:data:`TARGET_LOW`, :data:`TARGET_HIGH`] (the joint ranges shrunk by
        :data:`TARGET_MARGIN`, the knees kept :data:`KNEE_BEND` from straight), so
        every target is a reachable angle; otherwise the servo clips targets at the
        joint ranges.
    n_basis : K, von Mises basis functions per DMP
    goal : g, each joint's centre of oscillation (4,) rad, in :data:`JOINTS` order
    hand : (hip, knee) of the hand-tuned start (:func:`hand_tuned_weights`), rad
    knee_lead : rad, the phase by which the start's knee flexion leads the hip's
        sinusoid (0: the knee bends while the hip is forward of g)
    sigma : CMA-ES's initial step size for this gait's task (rad: the weights are
        joint offsets)
    """

    name: str
    symmetric: bool
    squash: bool
    n_basis: int = 4
    goal: tuple[float, ...] = tuple(GOAL)
    hand: tuple[float, float] = (0.2, 0.2)
    knee_lead: float = 0.0
    sigma: float = 0.2

    @property
    def dmp(self) -> jaxdmp.RhythmicDMP:
        return jaxdmp.RhythmicDMP(n_basis=self.n_basis, alpha_z=25.0)

    @property
    def weight_shape(self) -> tuple[int, int]:
        return (2 if self.symmetric else 4, self.n_basis)

    @property
    def n_params(self) -> int:
        return math.prod(self.weight_shape)

    @property
    def amplitude(self) -> float:
        """A = alpha_z beta_z makes y ~ g + sum psi w / sum psi: each weight is, to within
        the filter's small lag, the joint's offset from g (rad) at its basis centre."""
        return self.dmp.alpha_z * self.dmp.beta_z


# The symmetric gait's start walks. With the report's g (hips at 0.45 rad), each of 48
# hand-tuned starts (hip swings of 0.1-0.3 rad, knee bends of 0.2-0.6 rad, knee leads of
# 0 and +-pi/2) falls backwards within 1.2 s. With the hips at 0.2 rad, a 0.25 rad swing
# and knees bending by up to 0.3 rad a quarter cycle behind the hip, it walks 10 s at
# 0.87 m/s from rest (python scripts/walker_starts.py). From it, sigma = 0.1 met the
# criterion in 10 of 10 seeds on the native backend, sigma = 0.2 in 4 of 5: the seed that
# missed learned to step backwards (docs/experiments/walker.md).
SYMMETRIC = Gait("symmetric", symmetric=True, squash=True, n_basis=8,
                 goal=(0.2, 0.2, -0.2, -0.2), hand=(0.25, 0.15), knee_lead=-math.pi / 2,
                 sigma=0.1)
REPORT = Gait("report", symmetric=False, squash=False, n_basis=4)
GAITS = {g.name: g for g in (SYMMETRIC, REPORT)}
DEFAULT_GAIT = SYMMETRIC


def squash(y: jax.Array, low, high, softness: float = TARGET_SOFTNESS) -> jax.Array:
    """Smooth, monotone map of the real line onto (low, high):
    ``low + s softplus((y - low) / s) - s softplus((y - high) / s)``.

    Inside the interval and more than a few ``s`` from its ends it is the identity (to
    within ``s exp(-d / s)`` at a distance d), so DMP weights keep their meaning in rad;
    near the ends it bends smoothly instead of clipping.
    """
    s = softness
    q = low + s * jax.nn.softplus((y - low) / s) - s * jax.nn.softplus((y - high) / s)
    return jnp.clip(q, low, high)  # float rounding far out (1e-6 rad at |y| = 10)


GaitConfig = common.GaitConfig  # episode length and control step
DEFAULT_CONFIG = GaitConfig()  # 10 s episodes at 100 Hz


def hand_tuned_weights(gait: Gait = DEFAULT_GAIT, hip: float | None = None,
                       knee: float | None = None) -> np.ndarray:
    """The hand-tuned start, ``gait.weight_shape``: hips swing ``hip`` rad either side
    of g as sin(phi), knees flex by up to ``2 knee`` rad as ``max(sin(phi +
    gait.knee_lead), 0)``, half of each leg's cycle; by default ``gait.hand``."""
    hip = gait.hand[0] if hip is None else hip
    knee = gait.hand[1] if knee is None else knee
    c = gait.dmp.centres
    hip_w = hip * np.sin(c)
    knee_w = -2.0 * knee * np.maximum(np.sin(c + gait.knee_lead), 0.0)
    rows = [hip_w, knee_w] if gait.symmetric else [hip_w, hip_w, knee_w, knee_w]
    return np.stack(rows).astype(np.float32)


def reference_gait(t, gait: Gait = DEFAULT_GAIT) -> np.ndarray:
    """A reference joint trajectory for imitation, (len(t), 4) rad: the same gait as
    :func:`hand_tuned_weights` drawn as continuous curves (hip sinusoid, knee flexion
    half a cycle), right leg half a cycle behind."""
    phi = 2 * math.pi * np.asarray(t)[:, None] / PERIOD - PHASE_OFFSET[:2]  # (n, legs)
    hips = gait.goal[0] + gait.hand[0] * np.sin(phi)
    knees = gait.goal[2] - 2.0 * gait.hand[1] * np.maximum(np.sin(phi + gait.knee_lead), 0.0)
    return np.concatenate([hips, knees], axis=-1)


def imitation_weights(gait: Gait = DEFAULT_GAIT, t=None, q=None) -> np.ndarray:
    """Fit the gait's DMP to a joint trajectory ``q`` (n, 4) rad sampled at times ``t``
    (n,) s covering a whole cycle; default :func:`reference_gait`. Returns weights of
    ``gait.weight_shape`` (a symmetric gait fits the left leg's hip and knee).

    Global least squares (``method="ridge"``): with only K = 4 wide von Mises functions,
    LWR (report eqs. 6-7) averages each weight over a third of the cycle and shrinks the
    hip swing from 0.2 to 0.07 rad.
    """
    if q is None:
        t = np.arange(0.0, 2 * PERIOD, 0.005)
        q = reference_gait(t, gait)
    p = jaxdmp.fit(gait.dmp, jnp.asarray(t), jnp.asarray(q), method="ridge", tau=TAU,
                   goal=jnp.asarray(gait.goal), amplitude=gait.amplitude,
                   phase_offset=jnp.asarray(PHASE_OFFSET))
    w = np.asarray(p.weights, np.float32)
    return w[[0, 2]] if gait.symmetric else w


def check_weights(weights, gait: Gait = DEFAULT_GAIT) -> None:
    shape = tuple(np.shape(weights))
    if shape[-2:] != gait.weight_shape:
        rows = "(hip, knee) of the left leg" if gait.symmetric else "4 joints"
        raise ValueError(f"walker {gait.name} gait weights must have shape (..., "
                         f"{gait.weight_shape[0]}, {gait.n_basis}) ({gait.n_params} "
                         f"parameters: {rows} x K = {gait.n_basis}); got {shape}")


def joint_weights(weights: jax.Array, gait: Gait = DEFAULT_GAIT) -> jax.Array:
    """The four joints' weights (..., 4, K) in :data:`JOINTS` order: a symmetric gait's
    (hip, knee) rows serve both legs (the phase offset puts the right leg half a cycle
    later)."""
    check_weights(weights, gait)
    return jnp.repeat(weights, 2, axis=-2) if gait.symmetric else weights


def gait_params(weights: jax.Array, gait: Gait = DEFAULT_GAIT) -> jaxdmp.RhythmicParams:
    w = joint_weights(weights, gait)
    batch = w.shape[:-2]
    return jaxdmp.rhythmic_params(w, jnp.broadcast_to(jnp.asarray(gait.goal, w.dtype),
                                                      batch + (4,)),
                                  jnp.full(batch, TAU, w.dtype), gait.amplitude,
                                  jnp.asarray(PHASE_OFFSET, w.dtype))


def gait_targets(weights: jax.Array, n_steps: int, dt: float, gait: Gait = DEFAULT_GAIT
                 ) -> jax.Array:
    """Servo targets (..., n_steps + 1, 4) rad from weights (..., *gait.weight_shape).

    The DMP starts at g and runs 1.5 cycles first (discarded), so that the targets
    start on its limit cycle at phase :data:`START_PHASE`. A squashing gait maps the
    DMP output into the joint ranges (:func:`squash`).
    """
    warm = warm_steps(dt)
    traj = jaxdmp.rollout(gait.dmp, gait_params(weights, gait), n_steps=warm + n_steps,
                          dt=dt, method="rk4", derivatives=False)
    y = traj.y[..., warm:, :]
    if gait.squash:
        y = squash(y, jnp.asarray(TARGET_LOW, y.dtype), jnp.asarray(TARGET_HIGH, y.dtype))
    return y


def warm_steps(dt: float) -> int:
    """DMP steps before an episode: 1.5 cycles from g, to :data:`START_PHASE`."""
    return round((1.0 + START_PHASE / (2.0 * math.pi)) * PERIOD / dt)


def gait_loop(env: Walker, gait: Gait = DEFAULT_GAIT, kind: str = "phase_reset",
              cfg: GaitConfig | None = None) -> closed_loop.Loop:
    """The closed-loop form of ``gait`` (:mod:`jaxdmp_envs.feedback`) with feedback
    ``kind``: the left foot's touchdown sets the phase at which the start gait
    (:func:`hand_tuned_weights`) touches down, the right foot's that plus pi."""
    closed_loop.check_feedback(kind)
    cfg = cfg or DEFAULT_CONFIG
    if gait.squash:
        to_targets = functools.partial(_squashed, low=tuple(TARGET_LOW), high=tuple(TARGET_HIGH))
    else:
        to_targets = _identity
    loop = closed_loop.Loop(gait.dmp, functools.partial(gait_params, gait=gait), to_targets,
                            cfg.dt, warm_steps(cfg.dt), (math.nan, math.nan), kind)
    return closed_loop.with_foot_phase(env, loop, hand_tuned_weights(gait), PHASE_OFFSET[:2],
                                       cfg.n_steps)


def _squashed(y, low, high):
    return squash(y, jnp.asarray(low, y.dtype), jnp.asarray(high, y.dtype))


def _identity(y):
    return y


# --- episode, metrics and cost ----------------------------------------------------------

PUSH = 0.15  # m/s; training starts get a forward velocity uniform in [-PUSH, PUSH]
# step progress, time not stable, distance (the report's), and gait penalty
COST_WEIGHTS = (0.6, 0.2, 0.1, 1.0)
DIVERGED_COST = 0.2 * 10.0 + 5.0  # worse than falling at t = 0 with the worst gait
# qpos index of each joint, in JOINTS order (the MJCF nests hip_left, knee_left, then
# hip_right, knee_right after the root's x, z and pitch)
JOINT_QPOS = np.array([3, 5, 4, 6])
LIMIT_BAND = 0.02  # rad: a joint this close to a bound of its range is at its limit


class WalkingCriterion(NamedTuple):
    """What counts as walking (:func:`walks`): thresholds on :func:`metrics`.

    Attributes
    ----------
    speed : m/s, the least mean forward speed, with no fall in the episode
    alternation : the least fraction of consecutive touchdowns made by different feet
    step_length : m, the least mean step length of each foot
    step_balance : the most that the feet's mean step lengths may differ, as a
        fraction of the longer one
    limit_fraction : the most time any joint may spend within :data:`LIMIT_BAND` of a
        bound of its range
    pitch_rms : rad, the most RMS torso pitch
    """

    speed: float = 0.4
    alternation: float = 0.9
    step_length: float = 0.1
    step_balance: float = 0.3
    limit_fraction: float = 0.1
    pitch_rms: float = 0.35


CRITERION = WalkingCriterion()


def episode(env: Walker, weights: jax.Array, cfg: GaitConfig = DEFAULT_CONFIG,
            root_vx: jax.Array | float = 0.0, gait: Gait = DEFAULT_GAIT):
    """One DMP-driven episode from the pose ``targets[0]`` with forward velocity
    ``root_vx`` (m/s): returns (EpisodeRecord, targets (n + 1, 4) rad)."""
    q = gait_targets(weights, cfg.n_steps, cfg.dt, gait)
    state = env.reset_to(q[0], root_vx)
    rec = env.record(common.run_episode(env, state, env.action_from_targets(q[1:])))
    return rec, q


def alternation(touchdown: jax.Array) -> jax.Array:
    """The fraction of consecutive touchdowns made by different feet, from touchdown
    flags (n, 2) (left, right); 0 with fewer than two touchdowns. Two touchdowns in one
    instant count left first."""

    def body(carry, row):
        last, pairs, swaps = carry
        for foot in (0, 1):
            follows = row[foot] & (last >= 0)
            pairs = pairs + follows
            swaps = swaps + (follows & (last != foot))
            last = jnp.where(row[foot], foot, last)
        return (last, pairs, swaps), None

    zero = jnp.zeros((), jnp.int32)
    (_, pairs, swaps), _ = jax.lax.scan(body, (zero - 1, zero, zero), touchdown)
    return swaps / jnp.maximum(pairs, 1)


def metrics(rec: common.EpisodeRecord, targets: jax.Array,
            cfg: GaitConfig = DEFAULT_CONFIG) -> dict:
    """:func:`jaxdmp_envs.common.gait_metrics` plus the walker's step and gait-quality
    measures, from an episode and its servo targets (n + 1, 4) rad. Every measure but
    the first three counts the instants before a fall only.

    step_length_m : mean step over all touchdowns (0 without steps); a step is the
        landing foot's x minus the other foot's x at its touchdown, m
    step_length_left_m, step_length_right_m : the same, per landing foot
    step_progress_m : (the cost's term) the steps' sum over the number of steps the
        gait commands while it stands, ``2 stable_time / PERIOD``, so a missed step
        counts as zero and one long step followed by standing still is worth nothing
    alternation : fraction of consecutive touchdowns made by different feet
        (:func:`alternation`)
    limit_fraction_<joint> : fraction of the time the joint is within
        :data:`LIMIT_BAND` rad of a bound of its range; ``limit_fraction_max``, the
        largest over the joints
    targets_outside_fraction : fraction of the servo targets (all joints) outside the
        joint ranges, which the servo clips
    pitch_rms_rad : RMS of the torso pitch
    """
    m = common.gait_metrics(rec, cfg.dt, cfg.t_max)
    td = m.pop("_touchdown")  # (n, 2)
    sep = rec.foot_x[1:, 0] - rec.foot_x[1:, 1]  # left ahead of right, m
    left = jnp.sum(jnp.where(td[:, 0], sep, 0.0))
    right = jnp.sum(jnp.where(td[:, 1], -sep, 0.0))
    n_left, n_right = jnp.sum(td[:, 0]), jnp.sum(td[:, 1])
    m["step_length_m"] = (left + right) / jnp.maximum(m["n_touchdowns"], 1)
    m["step_length_left_m"] = left / jnp.maximum(n_left, 1)
    m["step_length_right_m"] = right / jnp.maximum(n_right, 1)
    commanded = 2.0 * m["stable_time_s"] / PERIOD
    m["step_progress_m"] = (left + right) / jnp.maximum(commanded, 1.0)
    m["alternation"] = alternation(td)

    alive = common.alive_mask(rec.fallen)
    n_alive = jnp.maximum(jnp.sum(alive), 1)

    def fraction(flags):  # (n + 1, ...) -> share of the alive instants, per trailing entry
        return jnp.sum(flags & alive.reshape(alive.shape + (1,) * (flags.ndim - 1)), 0) / n_alive

    q = rec.qpos[:, JOINT_QPOS]
    at_limit = fraction((q - Q_MIN < LIMIT_BAND) | (Q_MAX - q < LIMIT_BAND))
    for name, f in zip(JOINTS, at_limit, strict=True):
        m[f"limit_fraction_{name}"] = f
    m["limit_fraction_max"] = jnp.max(at_limit)
    m["targets_outside_fraction"] = jnp.mean(fraction((targets < Q_MIN) | (targets > Q_MAX)))
    pitch = jnp.where(alive, rec.qpos[:, 2], 0.0)
    m["pitch_rms_rad"] = jnp.sqrt(jnp.sum(pitch**2) / n_alive)
    return m


def gait_penalty(m: dict) -> jax.Array:
    """How far an episode is from a walk, a sum of dimensionless terms that are 0 for
    an ideal one: ``(1 - alternation) + limit_fraction_max + |l - r| / (l + r) +
    pitch_rms / 1 rad``, where l and r are the feet's mean step lengths (the balance
    term is 1 when one foot steps back as far as the other steps forward)."""
    left, right = m["step_length_left_m"], m["step_length_right_m"]
    balance = jnp.abs(left - right) / jnp.maximum(jnp.abs(left) + jnp.abs(right), 0.05)
    return ((1.0 - m["alternation"]) + m["limit_fraction_max"] + balance
            + m["pitch_rms_rad"])


def cost_from_metrics(m: dict, cfg: GaitConfig = DEFAULT_CONFIG) -> jax.Array:
    """``J = -0.6 step_progress + 0.2 (t_max - stable_time) - 0.1 distance
    + 1.0 gait_penalty`` (m, s, m, 1).

    The first three terms are the report's: longer steps, standing longer and walking
    further all lower J. The last (:func:`gait_penalty`) makes it a walk: the feet take
    turns and step alike, no joint rests at a limit, the torso stays upright. Without
    it, CMA-ES met the speed with a scoot (one leg always in front) or a straight-legged
    gait with the knees at their limit. A diverged simulation gets
    :data:`DIVERGED_COST`.
    """
    a0, a1, a2, a3 = COST_WEIGHTS
    j = (-a0 * m["step_progress_m"] + a1 * (cfg.t_max - m["stable_time_s"])
         - a2 * m["distance_m"] + a3 * gait_penalty(m))
    return common.finite_or(j, ~m["diverged"], DIVERGED_COST)


def walks(m: dict, c: WalkingCriterion = CRITERION) -> jax.Array:
    """The episode is a walk: no fall, at least ``c.speed`` m/s forward, the feet take
    turns and both step forward by similar lengths, no joint rests at a limit, every
    target is inside the joint ranges, and the torso stays upright
    (:class:`WalkingCriterion`)."""
    left, right = m["step_length_left_m"], m["step_length_right_m"]
    return ((~m["fell"]) & (m["speed_mps"] >= c.speed)
            & (m["alternation"] >= c.alternation)
            & (jnp.minimum(left, right) >= c.step_length)
            & (jnp.abs(left - right) <= c.step_balance * jnp.maximum(left, right))
            & (m["limit_fraction_max"] <= c.limit_fraction)
            & (m["targets_outside_fraction"] == 0.0)
            & (m["pitch_rms_rad"] <= c.pitch_rms))


REPORTED = ("distance_m", "speed_mps", "fell", "stable_time_s", "step_length_m",
            "step_length_left_m", "step_length_right_m", "step_frequency_hz", "alternation",
            "limit_fraction_max", *(f"limit_fraction_{j}" for j in JOINTS),
            "targets_outside_fraction", "pitch_rms_rad", "diverged")


def plot_joints(fig, env: Walker, t, qpos, q):
    """The report's Fig. 7: each joint's angle (solid) and target (dashed), hips above
    and knees below, with the joint ranges (dotted)."""
    axes = fig.subplots(2, 1, sharex=True)
    for i, name in enumerate(JOINTS):
        ax = axes[i // 2]
        line, = ax.plot(t, qpos[:, env.joint_qpos[i]], label=name)
        ax.plot(t, q[:, i], "--", color=line.get_color(), lw=0.8)
    for ax, lo, hi in zip(axes, Q_MIN[::2], Q_MAX[::2], strict=True):
        for bound in (lo, hi):
            ax.axhline(bound, color="0.4", lw=0.8, ls=":")
    axes[0].set_ylabel("hip angle (rad)")
    axes[1].set_ylabel("knee angle (rad)")
    axes[1].set_xlabel("time (s)")
    for ax in axes:
        ax.legend(loc="upper right", fontsize=8, ncol=2)
    axes[0].set_title("walker joint angles (solid), DMP targets (dashed), "
                      "joint ranges (dotted)")
    return fig


def plan(robot: Robot, *, gait: str = DEFAULT_GAIT.name, init: str = "hand",
         t_max: float = 10.0, tuned: bool = True) -> GaitPlan:
    """The walker's :class:`jaxdmp_envs.robot.GaitPlan`: the report's cost over a DMP
    gait (:func:`cost_from_metrics`), and the criterion :func:`walks` from the nominal
    start and from every pushed start (-PUSH .. +PUSH m/s).

    ``gait``: "symmetric" (the default: the left leg's hip and knee, K = 8, so 16
    weights, the right leg half a cycle later, targets squashed into the joint ranges)
    or "report" (the report's 16 weights: 4 joints x K = 4, targets clipped by the
    servos); see :class:`Gait`. ``init``: "hand" (the hand-tuned start) or
    "imitation" (a ridge fit of :func:`reference_gait`). ``tuned``: the fast solver
    options.
    """
    if gait not in GAITS:
        raise ValueError(f"walker gait must be one of {sorted(GAITS)}; got {gait!r}")
    g = GAITS[gait]
    env = Walker(tuned=tuned)
    cfg = GaitConfig(t_max=t_max)
    if init == "hand":
        x0 = hand_tuned_weights(g)
    elif init == "imitation":
        x0 = imitation_weights(g)
    else:
        raise ValueError(f"walker init must be 'hand' or 'imitation'; got {init!r}")

    def score(rec, q):
        m = metrics(rec, q, cfg)
        return cost_from_metrics(m, cfg), m

    return GaitPlan(
        env=env, cfg=cfg, name="walker" if g is DEFAULT_GAIT else f"walker_{g.name}",
        describe=f"five-link walker ({{physics}} physics), {g.name} gait, {g.n_params} DMP "
                 f"weights, {t_max} s episodes, init={init}",
        x0=x0, sigma=g.sigma, final="mean",
        targets=lambda w: gait_targets(w, cfg.n_steps, cfg.dt, g), score=score, ok=walks,
        ok_name="walks", reported=REPORTED,
        plot=lambda fig, t, qpos, q: plot_joints(fig, env, t, qpos, q),
        loop=lambda kind: gait_loop(env, g, kind, cfg), cache_key=(env.cache_key, cfg, g),
        speed=CRITERION.speed, speed_credit=COST_WEIGHTS[2] * t_max, push=robot.push)


# the walker as the task builder reads it: the planar root, the arc feet, the torso
ROBOT = Robot.prepared_file(
    XML, stand=STAND, feet=("foot_left", "foot_right"), trunk="torso", gait="alternate",
    period=PERIOD, min_trunk_height=MIN_HIP_HEIGHT, max_tilt=min(-PITCH_RANGE[0], PITCH_RANGE[1]),
    push=PUSH, planner=plan, name="walker",
    # a 0.6 s cycle and 0.8 m legs: pushes over one cycle from 3 s
    suite=RobotSuite(trunk="torso", pushes=(0.15, 0.3),
                     push_times=tuple(3.0 + k * 0.15 for k in range(4))))


def make_task(init: str = "hand", t_max: float = 10.0, tuned: bool = True,
              gait: str = DEFAULT_GAIT.name, physics: str = "mjx",
              feedback: str = "none", randomize: bool = False, conditions: int = 1,
              fall_penalty: float = 0.0, speed_cap: float | None = None,
              friction_cap: float | None = None,
              condition_weights: dict[str, float] | None = None) -> Task:
    """The ``walker`` training task: :func:`jaxdmp_envs.task.gait_task` of :data:`ROBOT`
    (its :func:`plan`) with ``physics``, ``feedback``, ``randomize``, ``conditions``,
    ``fall_penalty``, ``speed_cap``, ``friction_cap`` and ``condition_weights`` as there."""
    return gait_task(ROBOT, gait=gait, init=init, physics=physics, t_max=t_max, tuned=tuned,
                     feedback=feedback, randomize=randomize, conditions=conditions,
                     fall_penalty=fall_penalty, speed_cap=speed_cap,
                     friction_cap=friction_cap, condition_weights=condition_weights)


# The ``walker_report`` task: :func:`make_task` with the report's gait (its options are
# make_task's).
make_report_task = functools.partial(make_task, gait=REPORT.name)
