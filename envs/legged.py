"""Any legged robot's gait task, from its :class:`jaxdmp_envs.robot.Robot` description:
the Brax environment (:class:`LeggedEnv`), the rhythmic-DMP gait made from the stand
pose (:class:`LegGait`), metrics that work for any robot, and the generic cost and
criterion, gathered by :func:`plan` for the task builder
(:func:`jaxdmp_envs.task.gait_task`).

The gait. Every pitch joint of a leg (a hinge whose axis is the trunk's lateral axis
in the stand pose) follows a rhythmic DMP (K = 8 von Mises basis functions, alpha_z =
25) about its stand angle; the other joints (ab/adduction, yaw) hold their stand
angles. The legs of one kind share their weights: a quadruped's two fore legs share
one set and its two hind legs another, a biped's two legs one; each leg runs them at
its phase in the gait's pattern (:data:`jaxdmp_envs.robot.GAITS`), and a joint whose
axis is mirrored runs them negated. A quadruped with two pitch joints a leg has 2 kinds
x 2 joints x 8 = 32 weights.

The start gait is a small motion about the stand pose: each leg's first pitch joint
(the hip) swings :data:`HIP_SWING` rad either way as ``sin(phi)``, the foot forward
first, and its second (the knee) flexes by :data:`KNEE_SWING` rad as ``cos(phi)``
while the foot swings forward; its DMP weights are a least-squares fit of two cycles.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from jaxdmp_envs import common
from jaxdmp_envs import feedback as closed_loop
from jaxdmp_envs.robot import SENSOR_PREFIX, GaitPlan, Robot, lowest_offset
from mujoco import mjx

import jaxdmp

CONTROL_DT = 0.01  # s: the control step the environment's n_frames aims for
N_BASIS = 8
DMP = jaxdmp.RhythmicDMP(n_basis=N_BASIS, alpha_z=25.0)  # beta_z = 6.25
AMPLITUDE = DMP.alpha_z * DMP.beta_z  # a weight is the joint's offset from g, rad
HIP_SWING = 0.15  # rad, the start gait's hip swing either way
KNEE_SWING = 0.25  # rad, the start gait's knee flexion at mid-swing
PITCH_AXIS = 0.9  # a hinge is a pitch joint when |axis . lateral| exceeds this
LIMIT_BAND = 0.02  # rad: a joint this close to a bound of its range is at its limit


class LeggedEnv(common.GaitEnv):
    """Brax ``Env`` of a :class:`jaxdmp_envs.robot.Robot` on MJX
    (:class:`jaxdmp_envs.common.GaitEnv`): actions in [-1, 1]^nu map onto the servos'
    control ranges; ``done`` on a fall (the trunk below the robot's
    ``min_trunk_height`` or tilted more than its ``max_tilt``).

    Parameters
    ----------
    robot : the description
    tuned : the fast solver options (:data:`jaxdmp_envs.common.TUNED_OPTIONS`) instead
        of the file's
    n_frames : physics steps per control step; default the nearest to
        :data:`CONTROL_DT`
    reset_noise_scale : uniform noise on the reset pose, rad
    """

    def __init__(self, robot: Robot, tuned: bool = False, n_frames: int | None = None,
                 reset_noise_scale: float = 5e-3):
        self.robot = robot
        self.xml = robot.path
        self.foot_geoms = robot.feet
        self.stand = np.asarray(robot.stand)
        self.foot_radius = np.asarray(robot.foot_radius)
        self.height_qpos = 2 if robot.root == "free" else 1
        model = robot.model(tuned)
        n_frames = n_frames or max(1, round(CONTROL_DT / model.opt.timestep))
        self._model = model
        super().__init__(tuned=tuned, n_frames=n_frames, reset_noise_scale=reset_noise_scale)
        self.cache_key = ("LeggedEnv", robot.cache_key) + self.cache_key[1:]

    def load_model(self, tuned: bool) -> mujoco.MjModel:
        return self._model

    @property
    def mjx_hint(self) -> str:
        own = ("--contacts floor leaves out the collisions between the robot's own bodies, "
               "or " if self.robot.contacts == "file" else "")
        return f"{own}--physics native runs it on C MuJoCo"

    def spec(self) -> mujoco.MjSpec:
        return self.robot.spec()

    @property
    def foot_sensors(self) -> tuple[str, ...]:
        return tuple(SENSOR_PREFIX + f for f in self.robot.feet)

    com_sensor = SENSOR_PREFIX + "com"

    @property
    def round_feet(self) -> bool:
        """Every foot is a sphere: its lowest point is its radius below its centre."""
        return all(k == int(mujoco.mjtGeom.mjGEOM_SPHERE) for k, _ in self.robot.foot_shapes)

    def foot_bottoms(self, data: mjx.Data) -> jax.Array:
        """As :meth:`jaxdmp_envs.common.GaitEnv.foot_bottoms`, each foot's lowest point
        as the foot is turned (a flat foot's heel or toe)."""
        if self.round_feet:
            return super().foot_bottoms(data)
        z_rows = data.geom_xmat[self._feet, 2, :]  # (n_feet, 3)
        return jnp.stack([
            data.geom_xpos[g, 2] - lowest_offset(k, jnp.asarray(size, self.dtype), z_rows[i], jnp)
            for i, (g, (k, size)) in enumerate(zip(self._feet, self.robot.foot_shapes,
                                                   strict=True))])

    def foot_bottoms_mj(self, d: mujoco.MjData) -> np.ndarray:
        """:meth:`foot_bottoms` of C MuJoCo's data ``d`` (float64)."""
        return np.array([d.geom_xpos[g, 2] - lowest_offset(k, np.asarray(size),
                                                           d.geom_xmat[g].reshape(3, 3)[2], np)
                         for g, (k, size) in zip(self.feet, self.robot.foot_shapes, strict=True)])

    def record(self, ep: common.Episode) -> common.EpisodeRecord:
        """As :meth:`jaxdmp_envs.common.GaitEnv.record`, with the sensors (the metrics
        read the trunk's axes) and each foot's height that of its lowest point as the
        foot turns (from its axes' sensors, for a foot that is not a sphere)."""
        rec = super().record(ep)._replace(sensordata=ep.sensordata)
        if self.round_feet:
            return rec
        heights = []
        for foot, (k, size) in zip(self.robot.feet, self.robot.foot_shapes, strict=True):
            z = self.sensor(ep.sensordata, SENSOR_PREFIX + foot)[..., 2]
            if k == int(mujoco.mjtGeom.mjGEOM_SPHERE):
                heights.append(z - size[0])
                continue
            z_row = jnp.stack([self.sensor(ep.sensordata, f"{SENSOR_PREFIX}{foot}/{a}")[..., 2]
                               for a in "xyz"], -1)
            heights.append(z - lowest_offset(k, jnp.asarray(size, z.dtype), z_row, jnp))
        return rec._replace(foot_h=jnp.stack(heights, -1))

    def fallen(self, qpos: jax.Array, sensordata: jax.Array) -> jax.Array:
        """The trunk below ``robot.min_trunk_height`` m or its up axis tilted more than
        ``robot.max_tilt`` rad from vertical."""
        z = self.sensor(sensordata, SENSOR_PREFIX + "trunk_pos")[..., 2]
        up_z = self.sensor(sensordata, SENSOR_PREFIX + "trunk_up")[..., 2]
        return ((z < self.robot.min_trunk_height) | (up_z < math.cos(self.robot.max_tilt))
                ).astype(jnp.float32)


# --- the gait -------------------------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class LegGait:
    """How the weights become the servo targets (see the module's docstring).

    Attributes
    ----------
    rows : the names of the weight rows, e.g. ``("fore hip", "fore knee", ...)``
    dofs : (n_dofs,) the actuator driven by each DMP DoF
    row : (n_dofs,) the weight row that each DoF runs
    sign : (n_dofs,) +1, or -1 for a joint whose axis is mirrored
    goal : (n_dofs,) rad, the DoF's stand angle
    phase_offset : (n_dofs,) rad, the DoF's leg's phase lag
    stand : (nu,) the targets of the joints that hold
    period : s, one cycle
    """

    rows: tuple[str, ...]
    dofs: tuple[int, ...]
    row: tuple[int, ...]
    sign: tuple[float, ...]
    goal: tuple[float, ...]
    phase_offset: tuple[float, ...]
    stand: tuple[float, ...]
    period: float

    @property
    def weight_shape(self) -> tuple[int, int]:
        return (len(self.rows), N_BASIS)

    @property
    def n_params(self) -> int:
        return math.prod(self.weight_shape)

    @property
    def tau(self) -> float:
        return self.period / (2.0 * math.pi)

    def params(self, weights: jax.Array) -> jaxdmp.RhythmicParams:
        """The DMP's parameters from weights (..., *weight_shape)."""
        shape = tuple(np.shape(weights))
        if shape[-2:] != self.weight_shape:
            raise ValueError(f"gait weights must have shape (..., {len(self.rows)}, {N_BASIS}) "
                             f"(rows {', '.join(self.rows)}); got {shape}")
        w = weights[..., np.asarray(self.row), :] * jnp.asarray(self.sign, weights.dtype)[:, None]
        batch = w.shape[:-2]
        return jaxdmp.rhythmic_params(
            w, jnp.broadcast_to(jnp.asarray(self.goal, w.dtype), batch + (len(self.dofs),)),
            jnp.full(batch, self.tau, w.dtype), AMPLITUDE,
            jnp.asarray(self.phase_offset, w.dtype))

    def joint_targets(self, y: jax.Array) -> jax.Array:
        """The nu servo targets (..., nu) from the DMP's positions (..., n_dofs)."""
        held = jnp.broadcast_to(jnp.asarray(self.stand, y.dtype), y.shape[:-1] + (len(self.stand),))
        return held.at[..., np.asarray(self.dofs)].set(y)

    def warm_steps(self, dt: float) -> int:
        """DMP steps before an episode: one cycle from g, onto the limit cycle."""
        return round(self.period / dt)

    def targets(self, weights: jax.Array, n_steps: int, dt: float) -> jax.Array:
        """Servo targets (..., n_steps + 1, nu) from weights (..., *weight_shape)."""
        warm = self.warm_steps(dt)
        y = jaxdmp.rollout(DMP, self.params(weights), n_steps=warm + n_steps, dt=dt,
                           method="rk4", derivatives=False).y
        return self.joint_targets(y[..., warm:, :])


def leg_gait(env: LeggedEnv) -> LegGait:
    """The :class:`LegGait` of ``env``'s robot (its ``gait`` and ``period``)."""
    robot, m = env.robot, env.mj_model
    d = stand_data(env)
    lateral = d.xmat[_body(m, robot.trunk)].reshape(3, 3)[:, 1]
    joint = m.actuator_trnid[:, 0]
    hinge = int(mujoco.mjtJoint.mjJNT_HINGE)

    def pitch(lj):
        return [a for a in lj if int(m.jnt_type[joint[a]]) == hinge
                and abs(d.xaxis[joint[a]] @ lateral) > PITCH_AXIS]

    kinds = ([("fore", [i for i, p in enumerate(robot.legs) if p[0] == "F"]),
              ("hind", [i for i, p in enumerate(robot.legs) if p[0] == "H"])]
             if len(robot.legs) == 4 else [("leg", [0, 1])])
    rows, dofs, row, sign, offset = [], [], [], [], []
    for kind, legs in kinds:
        lead = pitch(robot.leg_joints[legs[0]])
        names = ("hip", "knee", "ankle") + tuple(f"joint {k + 4}" for k in range(len(lead) - 3))
        first = len(rows)
        rows += [f"{kind} {names[k]}" for k in range(len(lead))]
        for leg in legs:
            own = pitch(robot.leg_joints[leg])
            if len(own) != len(lead):
                raise ValueError(f"the {kind} legs have different numbers of pitch joints "
                                 f"({len(lead)} and {len(own)}); they share a gait")
            for k, a in enumerate(own):
                dofs.append(a)
                row.append(first + k)
                s = (d.xaxis[joint[a]] @ lateral) * (d.xaxis[joint[lead[k]]] @ lateral)
                sign.append(1.0 if s > 0 else -1.0)
                offset.append(2.0 * math.pi * float(robot.phase[leg]))
    if not dofs:
        raise ValueError(f"{robot.path}: no leg has a pitch joint (a hinge about the trunk's "
                         "lateral axis) for the gait to drive")
    stand = tuple(robot.stand)
    return LegGait(tuple(rows), tuple(dofs), tuple(row), tuple(sign),
                   tuple(stand[a] for a in dofs), tuple(offset), stand, robot.period)


def stand_data(env: LeggedEnv) -> mujoco.MjData:
    """C MuJoCo's data of the robot in its stand pose, after the kinematics and the
    centre-of-mass quantities (what Jacobians read)."""
    m = env.mj_model
    d = mujoco.MjData(m)
    d.qpos[env.joint_qpos] = env.robot.stand
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)
    return d


def _body(m: mujoco.MjModel, name: str) -> int:
    return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)


def _directions(env: LeggedEnv, g: LegGait) -> tuple[np.ndarray, np.ndarray]:
    """For each weight row, on its kind's first leg: the sign of a joint turn that moves
    the foot forward, and that of one that draws the foot towards the hip."""
    m, robot = env.mj_model, env.robot
    d = stand_data(env)
    fwd = d.xmat[_body(m, robot.trunk)].reshape(3, 3)[:, 0]
    forward, flex = np.ones(len(g.rows)), np.ones(len(g.rows))
    seen = set()
    for a, r in zip(g.dofs, g.row, strict=True):
        if r in seen:
            continue
        seen.add(r)
        leg = next(i for i, lj in enumerate(robot.leg_joints) if a in lj)
        foot = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, robot.feet[leg])
        hip = d.xanchor[m.actuator_trnid[robot.leg_joints[leg][0], 0]]
        jac = np.zeros((3, m.nv))
        mujoco.mj_jacGeom(m, d, jac, None, foot)
        v = jac[:, m.jnt_dofadr[m.actuator_trnid[a, 0]]]  # foot velocity per rad/s
        forward[r] = 1.0 if v @ fwd >= 0 else -1.0
        flex[r] = 1.0 if v @ (d.geom_xpos[foot] - hip) < 0 else -1.0
    return forward, flex


def start_targets(env: LeggedEnv, g: LegGait, t) -> np.ndarray:
    """The start gait's DMP positions (len(t), n_dofs): each hip row ``g + HIP_SWING
    sin(phi)`` (the foot forward first), each knee row ``g + KNEE_SWING cos(phi)`` (drawn
    in while the foot swings forward); a leg's third pitch joint (an ankle) turns so
    that the foot keeps its stand-pose pitch, and further ones hold;
    ``phi = 2 pi t / period - offset``."""
    forward, flex = _directions(env, g)
    phi = 2 * math.pi * np.asarray(t)[:, None] / g.period - np.asarray(g.phase_offset)
    kind = np.array([g.rows[r].split()[-1] for r in g.row])
    r = np.asarray(g.row)
    sign = np.asarray(g.sign)
    swing = np.where(kind == "hip", HIP_SWING * forward[r] * np.sin(phi),
                     np.where(kind == "knee", KNEE_SWING * flex[r] * np.cos(phi), 0.0))
    # the row's joints turn about parallel axes: the foot's pitch is the sum of the
    # angles (the kind's first leg's signs), which the ankle undoes
    ankle = np.flatnonzero(kind == "ankle")
    for a in ankle:
        same_leg = [i for i in range(len(g.dofs)) if g.phase_offset[i] == g.phase_offset[a]
                    and g.rows[g.row[i]].split()[0] == g.rows[g.row[a]].split()[0]
                    and kind[i] in ("hip", "knee")]
        swing[:, a] = -np.sum(swing[:, same_leg], axis=1)
    return np.asarray(g.goal) + sign * swing


def start_weights(env: LeggedEnv, g: LegGait) -> np.ndarray:
    """Weights (*g.weight_shape) of the start gait: a least-squares fit
    (``method="ridge"``) of two cycles of :func:`start_targets`, each row from its
    kind's first leg."""
    t = np.arange(0.0, 2 * g.period, 0.005)
    p = jaxdmp.fit(DMP, jnp.asarray(t), jnp.asarray(start_targets(env, g, t)), method="ridge",
                   tau=g.tau, goal=jnp.asarray(g.goal), amplitude=AMPLITUDE,
                   phase_offset=jnp.asarray(g.phase_offset))
    w = np.asarray(p.weights) * np.asarray(g.sign)[:, None]
    first = [g.row.index(r) for r in range(len(g.rows))]
    return w[first].astype(np.float32)


# --- metrics, cost and criterion ---------------------------------------------------------

@dataclasses.dataclass(frozen=True)
class GaitCriterion:
    """What counts as the gait asked for (:func:`meets`), thresholds on
    :func:`metrics`.

    Attributes
    ----------
    speed_bl : body lengths per second, the least mean forward speed, with no fall
    phase_error : cycles, the most that any leg's measured phase may differ from the
        gait's pattern
    tilt_rms : rad, the most RMS tilt of the trunk
    steps_per_cycle : the least touchdowns per cycle of every foot
    """

    speed_bl: float = 1.0
    phase_error: float = 0.1
    tilt_rms: float = 0.1
    steps_per_cycle: float = 0.5


DEFAULT_CRITERION = GaitCriterion()
# the cost: - body lengths per second + FALL_WEIGHT x (time not standing, fraction)
# + TILT_WEIGHT x tilt RMS (rad) + PHASE_WEIGHT x phase error (cycles)
FALL_WEIGHT, TILT_WEIGHT, PHASE_WEIGHT = 2.0, 2.0, 1.0
DIVERGED_COST = 10.0  # worse than any episode that stays finite


def phase_error(foot_h: jax.Array, alive: jax.Array, phase: np.ndarray, period: float,
                dt: float) -> jax.Array:
    """Cycles: the largest difference, over the legs, between each leg's measured phase
    lag behind the first leg and the pattern's (``phase``, cycles), on a circle of one
    cycle. Each foot's phase is that of its height's Fourier component at the gait's
    frequency (1 / ``period``) over the instants before a fall (``alive``)."""
    n = foot_h.shape[0]
    t = jnp.arange(n) * dt
    w = alive[:, None].astype(foot_h.dtype)
    mean = jnp.sum(foot_h * w, 0) / jnp.maximum(jnp.sum(w), 1.0)
    x = (foot_h - mean) * w
    arg = 2 * jnp.pi * t / period
    re = jnp.sum(x * jnp.cos(arg)[:, None], 0)
    im = -jnp.sum(x * jnp.sin(arg)[:, None], 0)
    theta = jnp.arctan2(im, re)
    lag = (theta[0] - theta) / (2 * jnp.pi)
    diff = lag - (jnp.asarray(phase, lag.dtype) - phase[0])
    return jnp.max(jnp.abs(diff - jnp.round(diff)))


def metrics(env: LeggedEnv, rec: common.EpisodeRecord, targets: jax.Array, t_max: float
            ) -> dict:
    """One episode's metrics (no batch axes), from its record (with its sensors,
    :meth:`LeggedEnv.record`) and the servo targets (n + 1, nu).

    distance_m, stable_time_s, fell, diverged, speed_mps, n_touchdowns :
        :func:`jaxdmp_envs.common.gait_metrics`
    speed_bl_s : body lengths per second (``robot.body_length``), before a fall
    duty_factor : the mean over the feet of the fraction of the time on the ground
    steps_per_cycle : the least, over the feet, of touchdowns per gait cycle
    phase_error_cycles : :func:`phase_error` against the robot's gait
    roll_rms_rad, pitch_rms_rad, tilt_rms_rad : the trunk's roll and pitch about its
        heading, and the tilt of its up axis from vertical, RMS before a fall
    limit_fraction : the fraction of the time some joint is within :data:`LIMIT_BAND` of
        a bound of its range
    targets_out_of_range : the fraction of the targets outside their servo's range
    """
    robot = env.robot
    dt = env.dt
    m = common.gait_metrics(rec, dt, t_max)
    touchdown = m.pop("_touchdown")
    alive = common.alive_mask(rec.fallen)
    w = alive.astype(rec.foot_h.dtype)
    n_alive = jnp.maximum(jnp.sum(w), 1.0)
    contact = common.contact_states(rec.foot_h)
    cycles = jnp.maximum(m["stable_time_s"] / robot.period, 1.0)
    m["speed_bl_s"] = m["speed_mps"] / robot.body_length
    m["duty_factor"] = jnp.mean(jnp.sum(contact * w[:, None], 0) / n_alive)
    m["steps_per_cycle"] = jnp.min(jnp.sum(touchdown, 0)) / cycles
    m["phase_error_cycles"] = phase_error(rec.foot_h, alive, robot.phase, robot.period, dt)
    up = env.sensor(rec.sensordata, SENSOR_PREFIX + "trunk_up")
    fwd = env.sensor(rec.sensordata, SENSOR_PREFIX + "trunk_forward")
    head = fwd[:, :2] / jnp.maximum(jnp.linalg.norm(fwd[:, :2], axis=-1, keepdims=True), 1e-9)
    along = up[:, 0] * head[:, 0] + up[:, 1] * head[:, 1]
    across = up[:, 1] * head[:, 0] - up[:, 0] * head[:, 1]

    def rms(a):
        return jnp.sqrt(jnp.sum(w * a**2) / n_alive)

    m["pitch_rms_rad"] = rms(jnp.arctan2(along, up[:, 2]))
    m["roll_rms_rad"] = rms(jnp.arctan2(across, up[:, 2]))
    m["tilt_rms_rad"] = rms(jnp.arccos(jnp.clip(up[:, 2], -1.0, 1.0)))
    mj = env.mj_model
    limited = mj.jnt_limited[mj.actuator_trnid[:, 0]].astype(bool)
    lo, hi = (mj.jnt_range[mj.actuator_trnid[:, 0], k] for k in (0, 1))
    q = rec.qpos[:, env.joint_qpos]
    at = limited & ((q < lo + LIMIT_BAND) | (q > hi - LIMIT_BAND))
    m["limit_fraction"] = jnp.sum(w * jnp.any(at, -1)) / n_alive
    low, high = mj.actuator_ctrlrange[:, 0], mj.actuator_ctrlrange[:, 1]
    m["targets_out_of_range"] = jnp.mean((targets < low) | (targets > high))
    return m


def cost_from_metrics(m: dict, t_max: float) -> jax.Array:
    """The generic gait cost:

    ``J = - X / (L t_max) + 2 (1 - T / t_max) + 2 tilt_rms + phase_error``

    with X the forward distance before a fall (m), L the body length (m), T the time
    standing (s), the trunk's tilt RMS in rad and the phase error in cycles: walking
    forward at one body length per second for the whole episode is worth -1, falling at
    once +2, a 0.1 rad tilt +0.2 and a leg a tenth of a cycle out of the pattern +0.1.
    A diverged simulation gets :data:`DIVERGED_COST`.
    """
    j = (-m["speed_bl_s"] * m["stable_time_s"] / t_max
         + FALL_WEIGHT * (1.0 - m["stable_time_s"] / t_max)
         + TILT_WEIGHT * m["tilt_rms_rad"] + PHASE_WEIGHT * m["phase_error_cycles"])
    return common.finite_or(j, ~m["diverged"], DIVERGED_COST)


def meets(m: dict, c: GaitCriterion = DEFAULT_CRITERION) -> jax.Array:
    """No fall, at least ``c.speed_bl`` body lengths per second forward, every leg within
    ``c.phase_error`` cycles of the pattern, the trunk's tilt RMS at most
    ``c.tilt_rms`` rad and every foot stepping at least ``c.steps_per_cycle`` times a
    cycle."""
    return ((~m["fell"]) & (m["speed_bl_s"] >= c.speed_bl)
            & (m["phase_error_cycles"] <= c.phase_error) & (m["tilt_rms_rad"] <= c.tilt_rms)
            & (m["steps_per_cycle"] >= c.steps_per_cycle))


def criterion(task_metrics: dict) -> jax.Array:
    """The learning criterion: the gait asked for (:func:`meets`) from the stand pose."""
    return task_metrics["meets"] > 0


SUMMARY = ("distance_m", "speed_mps", "speed_bl_s", "fell", "stable_time_s", "duty_factor",
           "steps_per_cycle", "phase_error_cycles", "roll_rms_rad", "pitch_rms_rad",
           "tilt_rms_rad", "limit_fraction", "targets_out_of_range", "diverged")


# --- the plan --------------------------------------------------------------------------

def gait_loop(env: LeggedEnv, g: LegGait, kind: str, cfg: common.GaitConfig) -> closed_loop.Loop:
    """The closed-loop form of ``g`` (:mod:`jaxdmp_envs.feedback`) with feedback
    ``kind``: each foot's touchdown sets the phase at which the start gait
    (:func:`start_weights`) touches down, plus the leg's lag in the gait's pattern."""
    closed_loop.check_feedback(kind)
    loop = closed_loop.Loop(DMP, g.params, g.joint_targets, cfg.dt, g.warm_steps(cfg.dt),
                            (math.nan,) * len(env.robot.feet), kind)
    return closed_loop.with_foot_phase(env, loop, start_weights(env, g),
                                       2.0 * math.pi * env.robot.phase, cfg.n_steps)


def plan(robot: Robot, *, gait: str | None = None, init: str = "start", t_max: float = 10.0,
         tuned: bool = False, thresholds: GaitCriterion = DEFAULT_CRITERION) -> GaitPlan:
    """The generic :class:`jaxdmp_envs.robot.GaitPlan` of any legged robot: the weights of
    :class:`LegGait` from the start gait (``init`` "start", :func:`start_weights`), the
    cost :func:`cost_from_metrics` and the criterion :func:`meets` with ``thresholds``.

    ``gait``: another of the robot's gaits than its own; ``tuned``: the fast solver
    options instead of the file's."""
    if gait is not None:
        robot = robot.replace(gait=gait)
    if init != "start":
        raise ValueError(f"a legged robot's init must be 'start' (the start gait); got {init!r}")
    env = LeggedEnv(robot, tuned=tuned)
    cfg = common.GaitConfig(t_max=t_max, dt=env.dt)
    g = leg_gait(env)

    def score(rec, q):
        m = metrics(env, rec, q, cfg.t_max)
        return cost_from_metrics(m, cfg.t_max), m

    return GaitPlan(
        env=env, cfg=cfg, name=robot.name,
        describe=f"{robot.name} ({{physics}} physics, {robot.path.name}), {robot.gait} at a "
                 f"{robot.period} s cycle, {g.n_params} DMP weights, {t_max} s episodes",
        x0=start_weights(env, g), sigma=0.1, final="best",
        targets=lambda w: g.targets(w, cfg.n_steps, cfg.dt), score=score,
        ok=lambda m: meets(m, thresholds), ok_name="meets", reported=SUMMARY,
        plot=lambda fig, t, qpos, q: plot_joints(env, g, fig, t, qpos, q),
        loop=lambda kind: gait_loop(env, g, kind, cfg),
        cache_key=(env.cache_key, g, cfg, thresholds),
        speed=thresholds.speed_bl * robot.body_length, speed_credit=1.0 / robot.body_length)


def plot_joints(env: LeggedEnv, g: LegGait, fig, t, qpos, q):
    """The driven joints' angles (solid) and targets (dashed), one panel per leg kind."""
    joints = env.robot.joints
    kinds = list(dict.fromkeys(r.split()[0] for r in g.rows))  # fore, hind; or leg
    axes = np.atleast_1d(fig.subplots(len(kinds), 1, sharex=True))
    for kind, ax in zip(kinds, axes, strict=True):
        for a, r in zip(g.dofs, g.row, strict=True):
            if not g.rows[r].startswith(kind):
                continue
            line, = ax.plot(t, qpos[:, env.joint_qpos[a]], label=joints[a])
            ax.plot(t, q[:, a], "--", color=line.get_color(), lw=0.8)
        ax.set_ylabel(f"{kind} joints (rad)")
        ax.legend(loc="upper right", fontsize=7, ncol=2)
    axes[-1].set_xlabel("time (s)")
    axes[0].set_title(f"{env.robot.name}: joint angles (solid) and DMP targets (dashed)")
    return fig
