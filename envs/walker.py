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

import math

import jax
import jax.numpy as jnp
import numpy as np
from jaxdmp_envs import common

import jaxdmp
from jaxdmp import optimize, programs
from jaxdmp.tasks import Task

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
    """Brax ``PipelineEnv`` (mjx backend) of the five-link biped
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

    def fallen(self, ps) -> jax.Array:
        """Hip below 0.5 m or torso pitch outside the report's torso limits."""
        hip = ROOT_Z0 + ps.qpos[1]
        pitch = ps.qpos[2]
        return ((hip < MIN_HIP_HEIGHT) | (pitch < PITCH_RANGE[0]) | (pitch > PITCH_RANGE[1])
                ).astype(jnp.float32)


# --- the DMP gait ---------------------------------------------------------------------

GAIT_DMP = jaxdmp.RhythmicDMP(n_basis=4, alpha_z=25.0)  # beta_z = 6.25
PERIOD = 0.6  # s, one gait cycle (two steps)
TAU = PERIOD / (2.0 * math.pi)
GOAL = np.array([0.45, 0.45, -0.2, -0.2])  # rad, centre of each joint's oscillation
# A = alpha_z beta_z makes y ~ g + sum psi w / sum psi: each weight is, to within the
# filter's small lag, the joint's offset from g (rad) at its basis centre.
AMPLITUDE = GAIT_DMP.alpha_z * GAIT_DMP.beta_z
PHASE_OFFSET = np.array([0.0, math.pi, 0.0, math.pi])  # right leg half a cycle behind
START_PHASE = math.pi  # episodes start here: legs together, right knee bending
N_PARAMS = 4 * GAIT_DMP.n_basis


GaitConfig = common.GaitConfig  # episode length and control step
DEFAULT_CONFIG = GaitConfig()  # 10 s episodes at 100 Hz


def hand_tuned_weights(hip: float = 0.2, knee: float = 0.2) -> np.ndarray:
    """The hand-tuned start, (4, 4): hips swing ``hip`` rad either side of g as
    sin(phi), knees flex by up to ``2 knee`` rad during the first half of each leg's
    cycle (its swing)."""
    c = GAIT_DMP.centres
    hip_w = hip * np.sin(c)
    knee_w = -2.0 * knee * np.maximum(np.sin(c), 0.0)
    return np.stack([hip_w, hip_w, knee_w, knee_w]).astype(np.float32)


def reference_gait(t) -> np.ndarray:
    """A reference joint trajectory for imitation, (len(t), 4) rad: the same gait as
    :func:`hand_tuned_weights` drawn as continuous curves (hip sinusoid, knee flexion
    during swing), right leg half a cycle behind."""
    phi = 2 * math.pi * np.asarray(t)[:, None] / PERIOD - PHASE_OFFSET[:2]  # (n, legs)
    hips = GOAL[0] + 0.2 * np.sin(phi)
    knees = GOAL[2] - 0.4 * np.maximum(np.sin(phi), 0.0)
    return np.concatenate([hips, knees], axis=-1)


def imitation_weights(t=None, q=None) -> np.ndarray:
    """Fit the gait DMP to a joint trajectory ``q`` (n, 4) rad sampled at times ``t``
    (n,) s covering a whole cycle; default :func:`reference_gait`. Returns weights (4, 4).

    Global least squares (``method="ridge"``): with only K = 4 wide von Mises functions,
    LWR (report eqs. 6-7) averages each weight over a third of the cycle and shrinks the
    hip swing from 0.2 to 0.07 rad.
    """
    if q is None:
        t = np.arange(0.0, 2 * PERIOD, 0.005)
        q = reference_gait(t)
    p = jaxdmp.fit(GAIT_DMP, jnp.asarray(t), jnp.asarray(q), method="ridge", tau=TAU,
                   goal=jnp.asarray(GOAL), amplitude=AMPLITUDE,
                   phase_offset=jnp.asarray(PHASE_OFFSET))
    return np.asarray(p.weights, np.float32)


def check_weights(weights) -> None:
    shape = tuple(np.shape(weights))
    if shape[-2:] != (4, GAIT_DMP.n_basis):
        raise ValueError(f"walker gait weights must have shape (..., 4, {GAIT_DMP.n_basis}) "
                         f"({N_PARAMS} parameters: 4 joints x K = {GAIT_DMP.n_basis}); got {shape}")


def gait_params(weights: jax.Array) -> jaxdmp.RhythmicParams:
    batch = weights.shape[:-2]
    return jaxdmp.rhythmic_params(weights, jnp.broadcast_to(jnp.asarray(GOAL, weights.dtype),
                                                            batch + (4,)),
                                  jnp.full(batch, TAU, weights.dtype), AMPLITUDE,
                                  jnp.asarray(PHASE_OFFSET, weights.dtype))


def gait_targets(weights: jax.Array, n_steps: int, dt: float) -> jax.Array:
    """Joint targets (..., n_steps + 1, 4) rad from weights (..., 4, 4).

    The DMP starts at g and runs 1.5 cycles first (discarded), so that the targets
    start on its limit cycle at phase :data:`START_PHASE`.
    """
    check_weights(weights)
    warm = round((1.0 + START_PHASE / (2.0 * math.pi)) * PERIOD / dt)
    traj = jaxdmp.rollout(GAIT_DMP, gait_params(weights), n_steps=warm + n_steps, dt=dt,
                          method="rk4")
    return traj.y[..., warm:, :]


# --- episode, metrics and cost ----------------------------------------------------------

EVAL_BATCH = 32  # populations are evaluated in vmapped chunks of this many episodes
PUSH = 0.15  # m/s; training starts get a forward velocity uniform in [-PUSH, PUSH]
COST_WEIGHTS = (0.6, 0.2, 0.1)  # step length, time not stable, distance (the report's)
DIVERGED_COST = 0.2 * 10.0 + 1.0  # worse than falling at t = 0


def episode(env: Walker, weights: jax.Array, cfg: GaitConfig = DEFAULT_CONFIG,
            root_vx: jax.Array | float = 0.0):
    """One DMP-driven episode from the pose ``targets[0]`` with forward velocity
    ``root_vx`` (m/s): returns (EpisodeRecord, targets (n + 1, 4))."""
    q = gait_targets(weights, cfg.n_steps, cfg.dt)
    state = env.reset_to(q[0], root_vx)
    rec = common.run_episode(env, state, env.action_from_targets(q[1:]), env.observe)
    return rec, q


def metrics(rec: common.EpisodeRecord, cfg: GaitConfig = DEFAULT_CONFIG) -> dict:
    """:func:`jaxdmp_envs.common.gait_metrics` plus the step measures.

    At each touchdown before a fall, the step is the landing foot's x minus the other
    foot's x (m). ``step_length_m`` is their mean (0 without steps); ``step_progress_m``
    (the cost's term) is their sum over the steps the gait commands while it stands,
    ``2 stable_time / PERIOD``, so a missed step counts as zero and one long step
    followed by standing still is worth nothing.
    """
    m = common.gait_metrics(rec, cfg.dt, cfg.t_max)
    td = m.pop("_touchdown")  # (n, 2)
    sep = rec.foot_x[1:, 0] - rec.foot_x[1:, 1]
    total = jnp.sum(jnp.where(td[:, 0], sep, 0.0) + jnp.where(td[:, 1], -sep, 0.0))
    m["step_length_m"] = total / jnp.maximum(m["n_touchdowns"], 1)
    commanded = 2.0 * m["stable_time_s"] / PERIOD
    m["step_progress_m"] = total / jnp.maximum(commanded, 1.0)
    return m


def cost_from_metrics(m: dict, cfg: GaitConfig = DEFAULT_CONFIG) -> jax.Array:
    """``J = -0.6 step_progress + 0.2 (t_max - stable_time) - 0.1 distance`` (m, s, m).

    Longer steps, standing longer and walking further all lower J; a diverged
    simulation gets :data:`DIVERGED_COST`.
    """
    a0, a1, a2 = COST_WEIGHTS
    j = (-a0 * m["step_progress_m"] + a1 * (cfg.t_max - m["stable_time_s"])
         - a2 * m["distance_m"])
    return common.finite_or(j, ~m["diverged"], DIVERGED_COST)


def walks(m: dict, speed: float = 0.4) -> jax.Array:
    """No fall in the episode and at least ``speed`` m/s forward."""
    return (~m["fell"]) & (m["speed_mps"] >= speed)


def criterion(task_metrics: dict) -> jax.Array:
    """The learning criterion: the gait walks (:func:`walks`) from the nominal start and
    from every pushed start (-PUSH .. +PUSH m/s), so that it is no lucky trajectory."""
    return (task_metrics["walks"] > 0) & (task_metrics["walks_pushed_fraction"] >= 1.0)


def make_task(init: str = "hand", t_max: float = 10.0, tuned: bool = True) -> Task:
    """The ``walker`` training task: 16 DMP weights (4 joints x K = 4), report cost.

    ``init``: "hand" (the hand-tuned start) or "imitation" (LWR fit of
    :func:`reference_gait`).
    """
    env = Walker(tuned=tuned)
    cfg = GaitConfig(t_max=t_max)
    if init == "hand":
        x0 = hand_tuned_weights()
    elif init == "imitation":
        x0 = imitation_weights()
    else:
        raise ValueError(f"walker init must be 'hand' or 'imitation'; got {init!r}")

    def evaluate(w, root_vx=0.0):
        rec, _ = episode(env, w, cfg, root_vx)
        m = metrics(rec, cfg)
        return cost_from_metrics(m, cfg), m

    def cost(w, key):
        # every generation draws one start velocity for the whole population
        return evaluate(w, PUSH * jax.random.uniform(key, (), minval=-1.0, maxval=1.0))[0]

    def task_metrics(w):
        j, m = evaluate(w)
        out = {k: m[k] for k in ("distance_m", "speed_mps", "fell", "stable_time_s",
                                 "step_length_m", "step_frequency_hz", "diverged")}
        out["cost"] = j
        out["walks"] = walks(m)
        # robustness: the same gait from starts pushed by -PUSH .. +PUSH m/s
        pushed = jax.vmap(lambda v: walks(evaluate(w, v)[1]))(jnp.linspace(-PUSH, PUSH, 4))
        out["walks_pushed_fraction"] = jnp.mean(pushed)
        return out

    def save_outputs(w, out_dir):
        return save_gait_outputs(env, w, cfg, out_dir, cache=True)

    return Task(name="walker", x0=jnp.asarray(x0),
                cost=optimize.stochastic(cost, batch_size=EVAL_BATCH),
                metrics=task_metrics, sigma=0.2, final="mean",
                describe=f"five-link MJX walker, {N_PARAMS} DMP weights, {t_max} s episodes, "
                         f"init={init}",
                save_outputs=save_outputs, criterion=criterion)


def save_gait_outputs(env: Walker, weights, cfg: GaitConfig, out_dir,
                      cache: bool = False) -> list[str]:
    """Joint trajectories (npz + plot, the report's Fig. 7) and a video of the gait.
    ``cache``: the episode's program through :mod:`jaxdmp.programs`."""
    run = programs.cached_jit(lambda w: episode(env, w, cfg), name="walker-episode",
                              key=(env.cache_key, cfg) if cache else None)

    def plot(plt, t, qpos, q):
        fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
        for i, name in enumerate(JOINTS):
            ax = axes[i // 2]
            line, = ax.plot(t, qpos[:, env.joint_qpos[i]], label=name)
            ax.plot(t, q[:, i], "--", color=line.get_color(), lw=0.8)
        axes[0].set_ylabel("hip angle (rad)")
        axes[1].set_ylabel("knee angle (rad)")
        axes[1].set_xlabel("time (s)")
        for ax in axes:
            ax.legend(loc="upper right", fontsize=8, ncol=2)
        axes[0].set_title("walker joint angles (solid) and DMP targets (dashed)")
        return fig

    return common.save_episode_outputs(env, run, weights, cfg.dt, out_dir, JOINTS, plot)
