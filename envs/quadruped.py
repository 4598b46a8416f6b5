"""The cat-sized quadruped (Oncilla-like) in MJX: Brax environment, rhythmic-DMP trot,
the report's cost (section IV.C), tasks.

Joints, in actuator order: legs LF, RF, LH, RH (left/right, fore/hind), each with
``abad`` (hip ab/adduction, about +x), ``hip`` (pro/retraction, about -y: positive
swings the leg forward) and ``knee`` (about -y, bends at negative angles). The MJCF
(``assets/quadruped.xml``) documents the masses, lengths and servo gains.

Two gait modes share one canonical system (a rhythmic DMP with K = 8 von Mises basis
functions per DoF, period :data:`PERIOD`):

* ``trot`` (the report's): ab/adduction held at 0, so 8 joints are driven; the DMP
  has 4 DoFs, the left-fore and right-fore hips and knees, and the hind legs copy
  the diagonal fore leg (report eqs. 10-11: LF = RH, LH = RF). The right-fore DoFs
  have a phase offset of pi (the fore legs half a period apart). 4 x 8 = 32 weights.
* ``full``: all 12 joints have their own DMP (12 x 8 = 96 weights); the phase
  offsets start as the trot's (LF, RH at 0; RF, LH at pi).
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from jaxdmp_envs import common
from jaxdmp_envs import feedback as closed_loop
from jaxdmp_envs.robot import GaitPlan, Robot
from jaxdmp_envs.robustness import RobotSuite
from jaxdmp_envs.task import gait_task

import jaxdmp
from jaxdmp.training import Task

XML = common.ASSETS / "quadruped.xml"
LEGS = ("LF", "RF", "LH", "RH")
JOINTS = tuple(f"{leg}_{j}" for leg in LEGS for j in ("abad", "hip", "knee"))
KP = 40.0  # N m / rad, every servo
KV = 0.8  # N m s / rad
FOOT_RADIUS = 0.012  # m
STAND = np.tile([0.0, 0.5, -1.0], 4)  # rad, the reset pose (trunk at 0.24 m)
MIN_TRUNK_HEIGHT = 0.12  # m; the trunk stands at about 0.24 m
MAX_TILT = 0.8  # rad; fallen when the trunk's up axis tilts further from vertical


class Quadruped(common.GaitEnv):
    """Brax ``Env`` of the 12-joint quadruped on MJX
    (:class:`jaxdmp_envs.common.GaitEnv`).

    Actions are in [-1, 1]^12 and map linearly onto the joint ranges (the servos'
    targets); :meth:`action_from_targets` converts joint targets in rad. Observation:
    qpos without the root's x and y, then qvel (35 values). ``done`` when it falls:
    trunk below :data:`MIN_TRUNK_HEIGHT` or tilted by more than :data:`MAX_TILT`.

    Parameters: see :class:`jaxdmp_envs.common.GaitEnv`.
    """

    xml = XML
    foot_geoms = tuple(f"{leg}_foot" for leg in LEGS)
    stand = STAND
    foot_radius = FOOT_RADIUS
    height_qpos = 2  # the free joint's z; qpos[:2] is its x, y

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._trunk = mujoco.mj_name2id(self.mj_model, mujoco.mjtObj.mjOBJ_BODY, "trunk")

    def fallen(self, qpos: jax.Array, sensordata: jax.Array) -> jax.Array:
        """Trunk below :data:`MIN_TRUNK_HEIGHT` m or tilted more than :data:`MAX_TILT`
        (its up axis from the ``trunk_up`` sensor)."""
        up_z = self.sensor(sensordata, "trunk_up")[..., 2]
        return ((qpos[..., 2] < MIN_TRUNK_HEIGHT) | (up_z < math.cos(MAX_TILT))
                ).astype(jnp.float32)


# --- the DMP gait ---------------------------------------------------------------------

GAIT_DMP = jaxdmp.RhythmicDMP(n_basis=8, alpha_z=25.0)  # beta_z = 6.25
PERIOD = 2.0  # s: one gait cycle, a 0.5 Hz step frequency (the report's)
TAU = PERIOD / (2.0 * math.pi)
# A = alpha_z beta_z makes y ~ g + sum psi w / sum psi: a weight is (to within the
# filter's lag) the joint's offset from g in rad at its basis centre.
AMPLITUDE = GAIT_DMP.alpha_z * GAIT_DMP.beta_z
START_PHASE = 0.0  # episodes start here: hips at g, LF/RH knees flexed
# the initial oscillators: hip = g + HIP_SWING sin(phi), knee = g - KNEE_SWING cos(phi)
HIP_SWING, KNEE_SWING = 0.3, 0.15
LEG_PHASE = np.array([0.0, math.pi, math.pi, 0.0])  # LF, RF, LH, RH: a trot
MODES = ("trot", "full")


@dataclasses.dataclass(frozen=True)
class Gait:
    """Static description of a gait mode: which DMP DoFs there are and how they map
    onto the 12 joints.

    Attributes
    ----------
    mode : "trot" or "full"
    dofs : names of the DMP's DoFs
    goal : (n_dofs,) rad, centre of each DoF's oscillation
    phase_offset : (n_dofs,) rad
    joint_dof : (12,) index of the DoF that drives each joint, -1 for a joint held at 0
    """

    mode: str
    dofs: tuple
    goal: np.ndarray
    phase_offset: np.ndarray
    joint_dof: np.ndarray

    @property
    def n_dofs(self) -> int:
        return len(self.dofs)

    @property
    def n_params(self) -> int:
        return self.n_dofs * GAIT_DMP.n_basis


def gait(mode: str = "trot") -> Gait:
    """The :class:`Gait` of ``mode`` ("trot": 32 weights, "full": 96)."""
    if mode == "trot":
        dofs = ("LF_hip", "LF_knee", "RF_hip", "RF_knee")
        goal = np.array([STAND[1], STAND[2]] * 2)
        offset = np.array([0.0, 0.0, math.pi, math.pi])
        # LF, RF drive themselves; LH copies RF and RH copies LF (report eqs. 10-11)
        leg_source = {"LF": 0, "RF": 2, "LH": 2, "RH": 0}
        joint_dof = np.array([d for leg in LEGS for d in (-1, leg_source[leg], leg_source[leg] + 1)])
    elif mode == "full":
        dofs = JOINTS
        goal = STAND.copy()
        offset = np.repeat(LEG_PHASE, 3)
        joint_dof = np.arange(12)
    else:
        raise ValueError(f"quadruped mode must be one of {MODES}; got {mode!r}")
    return Gait(mode, dofs, goal, offset, joint_dof)


gait_of_mode = gait  # the planner's keyword ``gait`` names a mode

GaitConfig = common.GaitConfig  # episode length and control step
DEFAULT_CONFIG = GaitConfig()  # 10 s episodes at 100 Hz


def oscillator_targets(g: Gait, t) -> np.ndarray:
    """The simple sinusoidal oscillators the report starts from, (len(t), n_dofs) rad:
    each hip ``g + HIP_SWING sin(phi)``, each knee ``g - KNEE_SWING cos(phi)`` (it flexes
    while the leg swings forward), ab/adduction at 0; ``phi = 2 pi t / PERIOD - offset``."""
    phi = 2 * math.pi * np.asarray(t)[:, None] / PERIOD - g.phase_offset
    kind = np.array([name.split("_")[1] for name in g.dofs])
    swing = np.where(kind == "hip", HIP_SWING * np.sin(phi),
                     np.where(kind == "knee", -KNEE_SWING * np.cos(phi), 0.0))
    return g.goal + swing


def oscillator_weights(g: Gait) -> np.ndarray:
    """DMP weights (n_dofs, 8) that reproduce :func:`oscillator_targets`: a global least
    squares fit (``method="ridge"``) of two cycles of the oscillators."""
    t = np.arange(0.0, 2 * PERIOD, 0.01)
    p = jaxdmp.fit(GAIT_DMP, jnp.asarray(t), jnp.asarray(oscillator_targets(g, t)),
                   method="ridge", tau=TAU, goal=jnp.asarray(g.goal), amplitude=AMPLITUDE,
                   phase_offset=jnp.asarray(g.phase_offset))
    return np.asarray(p.weights, np.float32)


def check_weights(g: Gait, weights) -> None:
    shape = tuple(np.shape(weights))
    if shape[-2:] != (g.n_dofs, GAIT_DMP.n_basis):
        raise ValueError(f"quadruped {g.mode} weights must have shape (..., {g.n_dofs}, "
                         f"{GAIT_DMP.n_basis}) ({g.n_params} parameters: {g.n_dofs} DoFs x "
                         f"K = {GAIT_DMP.n_basis}); got {shape}")


def gait_params(g: Gait, weights: jax.Array) -> jaxdmp.RhythmicParams:
    """The gait's DMP parameters from weights (..., n_dofs, 8)."""
    check_weights(g, weights)
    batch = weights.shape[:-2]
    return jaxdmp.rhythmic_params(
        weights, jnp.broadcast_to(jnp.asarray(g.goal, weights.dtype), batch + (g.n_dofs,)),
        jnp.full(batch, TAU, weights.dtype), AMPLITUDE, jnp.asarray(g.phase_offset, weights.dtype))


def joint_targets(g: Gait, y: jax.Array) -> jax.Array:
    """The 12 joints' targets (..., 12) rad from the DMP's positions (..., n_dofs): each
    joint its DoF's, an ab/adduction the trot holds at 0."""
    held = jnp.zeros_like(y[..., :1])
    return jnp.concatenate([y, held], axis=-1)[..., jnp.asarray(np.where(g.joint_dof < 0, g.n_dofs,
                                                                          g.joint_dof))]


def warm_steps(dt: float) -> int:
    """DMP steps before an episode: one cycle plus :data:`START_PHASE`, from g."""
    return round((1.0 + START_PHASE / (2.0 * math.pi)) * PERIOD / dt)


def gait_targets(g: Gait, weights: jax.Array, n_steps: int, dt: float) -> jax.Array:
    """Joint targets (..., n_steps + 1, 12) rad from weights (..., n_dofs, 8).

    The DMP starts at g and runs one cycle plus :data:`START_PHASE` first (discarded),
    so that the targets start on its limit cycle.
    """
    params = gait_params(g, weights)
    warm = warm_steps(dt)
    y = jaxdmp.rollout(GAIT_DMP, params, n_steps=warm + n_steps, dt=dt, method="rk4").y
    return joint_targets(g, y[..., warm:, :])


def gait_loop(env: Quadruped, g: Gait, kind: str = "phase_reset",
              cfg: GaitConfig | None = None) -> closed_loop.Loop:
    """The closed-loop form of gait ``g`` (:mod:`jaxdmp_envs.feedback`) with feedback
    ``kind``: a touchdown of LF or RH sets the phase at which the start gait
    (:func:`oscillator_weights`) touches down, one of RF or LH that plus pi
    (:data:`LEG_PHASE`)."""
    closed_loop.check_feedback(kind)
    cfg = cfg or DEFAULT_CONFIG
    loop = closed_loop.Loop(GAIT_DMP, functools.partial(gait_params, g),
                            functools.partial(joint_targets, g), cfg.dt, warm_steps(cfg.dt),
                            (math.nan,) * len(LEGS), kind)
    return closed_loop.with_foot_phase(env, loop, oscillator_weights(g), LEG_PHASE, cfg.n_steps)


# --- episode, metrics and cost ----------------------------------------------------------

COST_WEIGHTS = (-0.25e-4, 0.4, 1e-3)  # the report's alpha_0, alpha_1, alpha_2 as printed
DIVERGED_COST = 100.0  # worse than any episode that stays finite


def episode(env: Quadruped, g: Gait, weights: jax.Array, cfg: GaitConfig = DEFAULT_CONFIG,
            root_vx: jax.Array | float = 0.0):
    """One DMP-driven episode from the pose ``targets[0]`` with forward velocity
    ``root_vx`` (m/s): returns (EpisodeRecord, targets (n + 1, 12))."""
    q = gait_targets(g, weights, cfg.n_steps, cfg.dt)
    state = env.reset_to(q[0], root_vx)
    rec = env.record(common.run_episode(env, state, env.action_from_targets(q[1:])))
    return rec, q


def desired_height(env: Quadruped) -> float:
    """The CoM height (m) of the robot standing at rest in :data:`STAND`.

    It runs the stand pose's forward pass op by op (about 1,200 small programs), once per
    kind of env (its ``cache_key``) and dtype in a process: later tasks of the same robot
    reuse the value.
    """
    key = (env.cache_key, env.dtype.name)
    if key not in _STAND_HEIGHTS:
        ps = env.reset_to(jnp.asarray(STAND, jnp.float32)).pipeline_state
        _STAND_HEIGHTS[key] = float(ps.subtree_com[env._trunk, 2])
    return _STAND_HEIGHTS[key]


_STAND_HEIGHTS: dict[tuple, float] = {}  # desired_height's values, by env kind and dtype


def stride_frequency(foot_h: jax.Array, alive: jax.Array, dt: float) -> jax.Array:
    """The gait's step (stride) frequency in Hz: the peak of the power spectrum of the
    feet's heights (n + 1, n_feet), summed over the feet, over the instants before a
    fall (``alive``; the mean is removed and later instants are zero).

    Each foot lifts once per gait cycle, so the spectrum peaks at the cycle frequency,
    even when a foot bounces or scuffs and touches down twice in a cycle (which a count
    of touchdowns would take for a faster gait). Resolution: 1 / (episode length).
    """
    w = alive[:, None].astype(foot_h.dtype)
    mean = jnp.sum(foot_h * w, axis=0) / jnp.maximum(jnp.sum(w), 1.0)
    x = (foot_h - mean) * w
    power = jnp.sum(jnp.abs(jnp.fft.rfft(x, axis=0)) ** 2, axis=-1)
    freqs = jnp.fft.rfftfreq(foot_h.shape[0], dt)
    return freqs[1 + jnp.argmax(power[1:])]


def metrics(rec: common.EpisodeRecord, h_des: float, cfg: GaitConfig = DEFAULT_CONFIG) -> dict:
    """:func:`jaxdmp_envs.common.gait_metrics` plus the quadruped's measures.

    step_frequency_hz : gait cycles per second, the spectral peak of the feet's
        heights (:func:`stride_frequency`)
    touchdown_rate_hz : touchdowns per foot per second while standing (the walker's
        ``step_frequency_hz``); above the step frequency when feet bounce or scuff
    height_error_sum : ``sum_n (h_n - h_des)^2`` (m^2) over the ``N = t_max / dt``
        control instants after t = 0, where h is the CoM height; an instant after a
        fall counts as a CoM on the floor (error ``h_des``): the episode stops at a
        fall, and a shorter episode must not collect a smaller sum
    com_height_rmse_m : root mean square of h - h_des while standing
    """
    m = common.gait_metrics(rec, cfg.dt, cfg.t_max)
    m.pop("_touchdown")
    m["touchdown_rate_hz"] = m["step_frequency_hz"]
    m["step_frequency_hz"] = stride_frequency(rec.foot_h, common.alive_mask(rec.fallen), cfg.dt)
    alive = common.alive_mask(rec.fallen)[1:]
    err = jnp.where(alive, rec.com_h[1:] - h_des, h_des)
    m["height_error_sum"] = jnp.sum(err**2)
    m["com_height_rmse_m"] = jnp.sqrt(jnp.sum(jnp.where(alive, err**2, 0.0))
                                      / jnp.maximum(jnp.sum(alive), 1))
    return m


def cost_from_metrics(m: dict) -> jax.Array:
    """The report's cost with its weights as printed and the signs fixed:

    ``J = -0.25e-4 T + 0.4 sum_n (h_n - h_des)^2 - 1e-3 X``

    with T the time before a fall in ms, h the CoM height in m (:func:`metrics`'s
    ``height_error_sum``) and X the forward distance in mm. The report gives no units;
    read this way (the simulator's ms and mm) standing 10 s is worth -0.25, a 0.02 m
    height error +0.16 and 1.8 m forward -1.8. Staying up and walking forward lower
    J; the report's +1e-3 on distance would reward walking backwards. A diverged
    simulation gets :data:`DIVERGED_COST`.
    """
    a0, a1, a2 = COST_WEIGHTS
    j = (a0 * 1e3 * m["stable_time_s"] + a1 * m["height_error_sum"]
         - a2 * 1e3 * m["distance_m"])
    return common.finite_or(j, ~m["diverged"], DIVERGED_COST)


TROT_SPEED = 0.18  # m/s, the least forward speed of a trot (the criterion's)


def trots(m: dict, speed: float = TROT_SPEED, freq: tuple[float, float] = (0.4, 0.6)) -> jax.Array:
    """No fall, at least ``speed`` m/s forward and a step frequency within ``freq`` Hz
    (near the report's 0.5 Hz)."""
    f = m["step_frequency_hz"]
    return (~m["fell"]) & (m["speed_mps"] >= speed) & (f >= freq[0]) & (f <= freq[1])


def plot_joints(fig, env: Quadruped, t, qpos, q):
    """The report's Fig. 10: the fore legs' hip and knee angles (solid) and targets
    (dashed)."""
    axes = fig.subplots(2, 1, sharex=True)
    for leg, ax in zip(("LF", "RF"), axes, strict=True):
        for j in ("hip", "knee"):
            i = JOINTS.index(f"{leg}_{j}")
            line, = ax.plot(t, qpos[:, env.joint_qpos[i]], label=f"{leg} {j}")
            ax.plot(t, q[:, i], "--", color=line.get_color(), lw=0.8)
        ax.set_ylabel(f"{'left' if leg == 'LF' else 'right'} fore leg (rad)")
        ax.legend(loc="upper right", fontsize=8, ncol=2)
    axes[1].set_xlabel("time (s)")
    axes[0].set_title("quadruped fore legs: joint angles (solid) and DMP targets (dashed)")
    return fig


REPORTED = ("distance_m", "speed_mps", "fell", "stable_time_s", "step_frequency_hz",
            "touchdown_rate_hz", "com_height_rmse_m", "diverged")


def plan(robot: Robot, *, gait: str = "trot", init: str = "sinusoid", t_max: float = 10.0,
         tuned: bool = True) -> GaitPlan:
    """The quadruped's :class:`jaxdmp_envs.robot.GaitPlan`: the report's cost
    (:func:`cost_from_metrics`) over the ``gait`` mode's DMP ("trot", 32 weights, or
    "full", 96; :func:`gait`) from the fit of the report's sinusoids (``init``
    "sinusoid", :func:`oscillator_weights`), and the criterion :func:`trots` from the
    nominal start."""
    g = gait_of_mode(gait)
    if init != "sinusoid":
        raise ValueError(f"quadruped init must be 'sinusoid'; got {init!r}")
    env = Quadruped(tuned=tuned)
    cfg = GaitConfig(t_max=t_max)
    h_des = desired_height(env)

    def score(rec, q):  # the report's cost reads the CoM height, not the targets
        m = metrics(rec, h_des, cfg)
        return cost_from_metrics(m), m

    return GaitPlan(
        env=env, cfg=cfg, name="quadruped" if g.mode == "trot" else "quadruped_full",
        describe=f"quadruped ({{physics}} physics), {g.mode} mode, {g.n_params} DMP "
                 f"weights, {t_max} s episodes, init={init}",
        x0=oscillator_weights(g), sigma=0.05, final="best",
        targets=lambda w: gait_targets(g, w, cfg.n_steps, cfg.dt), score=score, ok=trots,
        ok_name="trots", reported=REPORTED,
        plot=lambda fig, t, qpos, q: plot_joints(fig, env, t, qpos, q),
        loop=lambda kind: gait_loop(env, g, kind, cfg), cache_key=(env.cache_key, g.mode, cfg),
        speed=TROT_SPEED, speed_credit=COST_WEIGHTS[2] * 1e3 * t_max)


# the quadruped as the task builder reads it: the free root, the four point feet, the
# trunk; a 2 s cycle and 0.26 m legs, the suite's pushes and roughness scaled to them
ROBOT = Robot.prepared_file(
    XML, stand=STAND, feet=tuple(f"{leg}_foot" for leg in LEGS), trunk="trunk", gait="trot",
    period=PERIOD, min_trunk_height=MIN_TRUNK_HEIGHT, max_tilt=MAX_TILT, planner=plan,
    name="quadruped",
    suite=RobotSuite(trunk="trunk", pushes=(0.15, 0.3),
                     push_times=tuple(3.0 + k * 0.5 for k in range(4)),
                     roughness=(0.005, 0.01), correlation=0.1, extent=(-1.0, 7.0, 1.0),
                     cell=0.04, planar=False))


def make_task(mode: str = "trot", init: str = "sinusoid", t_max: float = 10.0,
              tuned: bool = True, physics: str = "mjx", feedback: str = "none",
              randomize: bool = False, conditions: int = 1, fall_penalty: float = 0.0,
              speed_cap: float | None = None, friction_cap: float | None = None,
              condition_weights: dict[str, float] | None = None) -> Task:
    """The ``quadruped`` (trot, 32 weights) or ``quadruped_full`` (96) training task:
    :func:`jaxdmp_envs.task.gait_task` of :data:`ROBOT` (its :func:`plan`) with
    ``physics``, ``feedback``, ``randomize``, ``conditions``, ``fall_penalty``,
    ``speed_cap``, ``friction_cap`` and ``condition_weights`` as there."""
    return gait_task(ROBOT, gait=mode, init=init, physics=physics, t_max=t_max, tuned=tuned,
                     feedback=feedback, randomize=randomize, conditions=conditions,
                     fall_penalty=fall_penalty, speed_cap=speed_cap,
                     friction_cap=friction_cap, condition_weights=condition_weights)


def make_full_task(init: str = "sinusoid", t_max: float = 10.0, tuned: bool = True,
                   physics: str = "mjx", feedback: str = "none", randomize: bool = False,
                   conditions: int = 1, fall_penalty: float = 0.0,
                   speed_cap: float | None = None, friction_cap: float | None = None,
                   condition_weights: dict[str, float] | None = None) -> Task:
    """:func:`make_task` in ``full`` mode (96 weights)."""
    return make_task("full", init=init, t_max=t_max, tuned=tuned, physics=physics,
                     feedback=feedback, randomize=randomize, conditions=conditions,
                     fall_penalty=fall_penalty, speed_cap=speed_cap,
                     friction_cap=friction_cap, condition_weights=condition_weights)
