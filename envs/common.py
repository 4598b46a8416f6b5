"""Shared pieces of the MJX environments: model loading with tuned solver settings,
DMP-driven episodes, gait metrics (falls, touchdowns, steps) and outputs.

An *episode* here is open loop: the DMP gives joint targets for every control step in
advance, ``run_episode`` steps a Brax environment through them in one ``lax.scan``
(or :mod:`jaxdmp_envs.native` runs them in C MuJoCo), recording qpos and the MJCF
sensors (:class:`Episode`); the gait metrics are computed afterwards from the
recorded trajectory. The functions are pure and vmap over a population of target
sequences.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import warnings
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs.base import Env, State
from jaxdmp_envs import opengl
from mujoco import mjx

from jaxdmp.cpu import scope
from jaxdmp.tasks import TaskFilesError

ASSETS = Path(__file__).resolve().parent / "assets"

# MJX's fast settings on the CPU (the benchmarks page measures them): the Newton solver
# with at most four iterations of at most eight line-search steps; Euler damping off
# (our joints have no passive damping, so this changes nothing but the cost of the
# step). tests/test_walker.py and tests/test_quadruped.py hold the tuned model to C
# MuJoCo's default settings.
TUNED_OPTIONS = {"iterations": 4, "ls_iterations": 8}


def load_mj_model(xml: str | Path, tuned: bool = True) -> mujoco.MjModel:
    """Load an MJCF file; ``tuned=False`` keeps MuJoCo's default solver settings
    (the reference that the tuned model is tested against).

    Raises
    ------
    jaxdmp.tasks.TaskFilesError : the file is missing or MuJoCo cannot load it (its
        message, with the file's path)
    """
    try:
        model = mujoco.MjModel.from_xml_path(str(xml))
    except (ValueError, OSError) as exc:  # MuJoCo raises ValueError for XML errors
        reason = " ".join(str(exc).split())
        raise TaskFilesError(f"cannot load the MJCF model {xml}: {reason}") from None
    if tuned:
        tune(model)
    return model


def put_model(model: mujoco.MjModel, hint: str = "") -> mjx.Model:
    """The MJX model of ``model`` on this process's device (MJX's default,
    ``jax.devices()[0]``, is process 0's in a multi-process run, where other processes
    can't read it).

    Raises
    ------
    jaxdmp.tasks.TaskFilesError : MJX cannot simulate the model (a pair of geoms it has
        no collision for, a margin on a heightfield...): MJX's reason, then ``hint``
    """
    try:
        with jax.ensure_compile_time_eval():  # concrete arrays, even when asked in a trace
            return mjx.put_model(model, device=jax.local_devices()[0])
    except NotImplementedError as exc:
        raise TaskFilesError(f"MJX cannot simulate this model: {str(exc).rstrip('.')}"
                             + (f"; {hint}" if hint else "")) from None


def tune(model: mujoco.MjModel) -> mujoco.MjModel:
    """Apply :data:`TUNED_OPTIONS` in place (Newton solver, eulerdamp off)."""
    model.opt.solver = mujoco.mjtSolver.mjSOL_NEWTON
    model.opt.iterations = TUNED_OPTIONS["iterations"]
    model.opt.ls_iterations = TUNED_OPTIONS["ls_iterations"]
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_EULERDAMP
    return model


@dataclasses.dataclass(frozen=True)
class GaitConfig:
    """Static episode settings: episode length (s) and control step (s)."""

    t_max: float = 10.0
    dt: float = 0.01

    @property
    def n_steps(self) -> int:
        return round(self.t_max / self.dt)


class GaitEnv(Env):
    """What the walker and the quadruped share: a Brax ``Env`` of a legged robot under
    PD position servos, stepped with MuJoCo MJX directly (``mjx.put_model``,
    ``mjx.step`` ``n_frames`` times per environment step), so Brax's trainers run on
    it. Subclasses set :attr:`stand` (the reset pose), :attr:`foot_radius` and
    :attr:`height_qpos`, and define :meth:`fallen`; :class:`jaxdmp_envs.legged.LeggedEnv`
    makes one from a robot's description.

    Actions are in [-1, 1]^nu and map linearly onto the servos' target ranges.
    Observation: qpos without its first ``height_qpos`` entries (the root's horizontal
    position), then qvel. Reward (for Brax's own RL algorithms): forward velocity + 1
    while standing - 1e-3 |a|^2; ``done`` on a fall. ``State.pipeline_state`` is the
    ``mjx.Data``.

    Parameters
    ----------
    tuned : use the fast solver settings (:data:`TUNED_OPTIONS`)
    n_frames : physics steps (5 ms each) per environment step; 2 gives 100 Hz control
    reset_noise_scale : uniform noise on the reset pose, rad
    """

    xml: Path  # the MJCF file
    foot_geoms: tuple[str, ...]  # names of the foot geoms, in metric order
    stand: np.ndarray
    foot_radius: float | np.ndarray  # m, each foot geom's centre above its lowest point
    height_qpos: int  # qpos index of the root's height; the entries before it are x (, y)

    com_sensor = "com"  # the sensor of the root subtree's centre of mass

    def __init__(self, tuned: bool = True, n_frames: int = 2, reset_noise_scale: float = 5e-3):
        self.mj_model = self.load_model(tuned)
        # what makes one environment's programs differ from another's (Task.cache_key)
        self.cache_key = (type(self).__name__, tuned, n_frames, reset_noise_scale)
        self._n_frames = n_frames
        self._noise = reset_noise_scale
        m = self.mj_model
        self._feet = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, g)
                               for g in self.foot_geoms])
        # qpos index of each actuated joint, in actuator order
        self.joint_qpos = np.asarray(m.jnt_qposadr[m.actuator_trnid[:, 0]])
        # the physics' dtype: float32, or float64 with jax_enable_x64 (MJX puts the
        # model in JAX's default float)
        self.dtype = jnp.dtype(jax.dtypes.canonicalize_dtype(np.float64))
        self._qpos0 = jnp.asarray(m.qpos0, self.dtype)
        self._sensors = {m.sensor(i).name: (int(m.sensor_adr[i]), int(m.sensor_dim[i]))
                         for i in range(m.nsensor)}
        self._low = jnp.asarray(m.actuator_ctrlrange[:, 0])
        self._high = jnp.asarray(m.actuator_ctrlrange[:, 1])

    def load_model(self, tuned: bool) -> mujoco.MjModel:
        """The ``MjModel`` of :attr:`xml` (:func:`load_mj_model`)."""
        return load_mj_model(self.xml, tuned=tuned)

    def spec(self) -> mujoco.MjSpec:
        """The model's ``MjSpec``, before tuning (what variants of the model, such as
        the rough ground's, are built from)."""
        return mujoco.MjSpec.from_file(str(self.xml))

    @property
    def foot_sensors(self) -> tuple[str, ...]:
        """The names of the feet's ``framepos`` sensors, in :attr:`foot_geoms` order."""
        return self.foot_geoms

    @property
    def dt(self) -> float:
        """Seconds per environment step."""
        return float(self.mj_model.opt.timestep) * self._n_frames

    @property
    def n_frames(self) -> int:
        """Physics steps per environment step (each target is held this long)."""
        return self._n_frames

    @property
    def feet(self) -> np.ndarray:
        """The feet's geom ids in the MuJoCo model, (n_feet,) int."""
        return self._feet

    @property
    def action_size(self) -> int:
        return self.mj_model.nu

    @property
    def backend(self) -> str:
        return "mjx"

    # -- physics ---------------------------------------------------------------------
    def pipeline_init(self, qpos: jax.Array, qvel: jax.Array, ctrl: jax.Array) -> mjx.Data:
        """``mjx.Data`` at (qpos, qvel) with the servo targets ``ctrl``, after a forward
        pass (so that its kinematics and sensors are those of this state)."""
        d = mjx.make_data(self.sys).replace(qpos=qpos, qvel=qvel, ctrl=ctrl)
        with scope():
            return mjx.forward(self.sys, d)

    def pipeline_step(self, d: mjx.Data, ctrl: jax.Array) -> mjx.Data:
        """``n_frames`` physics steps with the servo targets ``ctrl``."""
        d = d.replace(ctrl=ctrl)
        with scope():
            return jax.lax.fori_loop(0, self._n_frames, lambda _, d: mjx.step(self.sys, d), d)

    # -- actions ---------------------------------------------------------------------
    def action_from_targets(self, q: jax.Array) -> jax.Array:
        """Joint targets (..., nu) in rad -> actions in [-1, 1] (clipped)."""
        a = 2.0 * (q - self._low) / (self._high - self._low) - 1.0
        return jnp.clip(a, -1.0, 1.0)

    def targets_from_action(self, a: jax.Array) -> jax.Array:
        return self._low + 0.5 * (jnp.clip(a, -1.0, 1.0) + 1.0) * (self._high - self._low)

    # -- the MJX model ---------------------------------------------------------------
    @functools.cached_property
    def sys(self) -> mjx.Model:
        """The MJX model (:func:`put_model`), made when first asked for: the native
        backend never needs it. TaskFilesError where MJX cannot simulate the model."""
        return put_model(self.mj_model, self.mjx_hint)

    @functools.cached_property
    def kinematics_sys(self) -> mjx.Model:
        """An MJX model for the kinematics alone (the native backend's start poses):
        :attr:`sys`, or, where MJX cannot simulate the model's contacts, the model with
        no geom colliding by contype and conaffinity (the kinematics read neither)."""
        try:
            return self.sys
        except TaskFilesError:
            m = copy.deepcopy(self.mj_model)
            m.geom_contype[:] = 0
            m.geom_conaffinity[:] = 0
            return put_model(m, self.mjx_hint)

    #: what :attr:`sys`'s error suggests where MJX cannot simulate the model
    mjx_hint = "run it on C MuJoCo (--physics native)"

    # -- reset -----------------------------------------------------------------------
    def reset(self, rng: jax.Array) -> State:
        q = jnp.asarray(self.stand, self.dtype) + jax.random.uniform(
            rng, self.stand.shape, minval=-self._noise, maxval=self._noise)
        return self.reset_to(q)

    def initial_qpos(self, q_joints: jax.Array) -> jax.Array:
        """The reset pose's qpos (nq,): joints at ``q_joints`` (nu,) rad, the root level
        and the lowest foot on the floor."""
        q_joints = jnp.asarray(q_joints, self.dtype)
        qpos = self._qpos0.at[self.joint_qpos].set(q_joints)
        m = self.kinematics_sys
        data = mjx.kinematics(m, mjx.make_data(m).replace(qpos=qpos))
        return qpos.at[self.height_qpos].add(-jnp.min(self.foot_bottoms(data)))

    def foot_bottoms(self, data: mjx.Data) -> jax.Array:
        """(n_feet,) m: the height of each foot's lowest point after the kinematics of
        ``data``: a round foot's is its radius below its centre."""
        return data.geom_xpos[self._feet, 2] - self.foot_radius

    def foot_bottoms_mj(self, d: mujoco.MjData) -> np.ndarray:
        """:meth:`foot_bottoms` of C MuJoCo's data ``d`` (float64)."""
        return d.geom_xpos[self.feet, 2] - self.foot_radius

    def initial_qvel(self, root_vx: jax.Array | float = 0.0) -> jax.Array:
        """At rest but for a forward velocity ``root_vx`` m/s of the root: (nv,)."""
        return jnp.zeros(self.mj_model.nv).at[0].set(root_vx)

    def reset_to(self, q_joints: jax.Array, root_vx: float = 0.0) -> State:
        """Deterministic reset: :meth:`initial_qpos` at rest except for a forward
        velocity ``root_vx`` m/s (:meth:`initial_qvel`)."""
        q_joints = jnp.asarray(q_joints, self.dtype)
        ps = self.pipeline_init(self.initial_qpos(q_joints), self.initial_qvel(root_vx),
                                ctrl=q_joints)
        zero = jnp.zeros((), self.dtype)
        return State(ps, self._obs(ps), zero, zero, {"forward_velocity": zero})

    # -- step ------------------------------------------------------------------------
    def step(self, state: State, action: jax.Array) -> State:
        ps0 = state.pipeline_state
        ps = self.pipeline_step(ps0, self.targets_from_action(action))
        vx = (ps.qpos[0] - ps0.qpos[0]) / self.dt
        fallen = self.fallen(ps.qpos, ps.sensordata)
        reward = vx + (1.0 - fallen) - 1e-3 * jnp.sum(action**2)
        state.metrics.update(forward_velocity=vx)
        return state.replace(pipeline_state=ps, obs=self._obs(ps), reward=reward,
                             done=fallen.astype(self.dtype))

    @property
    def observation_size(self) -> int:
        """Static (Brax's default would run an un-jitted reset to find out)."""
        return self.mj_model.nq - self.height_qpos + self.mj_model.nv

    def _obs(self, ps) -> jax.Array:
        return jnp.concatenate([ps.qpos[self.height_qpos:], ps.qvel])

    # -- what an episode records ---------------------------------------------------
    def sensor(self, sensordata: jax.Array, name: str) -> jax.Array:
        """The named MJCF sensor's values from ``sensordata`` (..., nsensordata)."""
        adr, dim = self._sensors[name]
        return sensordata[..., adr:adr + dim]

    def fallen(self, qpos: jax.Array, sensordata: jax.Array) -> jax.Array:
        """1.0 where the robot has fallen, from qpos (..., nq) and sensordata (..., ns)."""
        raise NotImplementedError

    def record(self, ep: Episode) -> EpisodeRecord:
        """What the metrics read, from an :class:`Episode` (any leading axes): the feet
        from their ``framepos`` sensors (:attr:`foot_sensors`), the centre of mass
        from the :attr:`com_sensor`, the fall test from :meth:`fallen`."""
        feet = jnp.stack([self.sensor(ep.sensordata, g) for g in self.foot_sensors], -2)
        fallen = (self.fallen(ep.qpos, ep.sensordata) > 0) | ~ep.ok
        return EpisodeRecord(ep.qpos, feet[..., 0], feet[..., 2] - self.foot_radius, fallen,
                             ep.ok, self.sensor(ep.sensordata, self.com_sensor)[..., 2])

    def observe(self, ps):
        """(foot_x, foot_h, fallen) of one pipeline state."""
        r = self.record(snapshot(ps))
        return r.foot_x, r.foot_h, r.fallen


class Episode(NamedTuple):
    """What an episode records at each of its ``n + 1`` control instants (t = 0 first),
    on either physics backend.

    Attributes
    ----------
    qpos : (..., n + 1, nq) generalized positions
    sensordata : (..., n + 1, nsensordata) the MJCF sensors, as MuJoCo computes them in
        the last physics step's forward pass (at t = 0, at the initial state)
    ok : (..., n + 1) bool, the physics state is finite (and C MuJoCo's instability
        guard has not reset it)
    """

    qpos: jax.Array
    sensordata: jax.Array
    ok: jax.Array


class EpisodeRecord(NamedTuple):
    """What the gait metrics read at each of an episode's ``n + 1`` control instants,
    derived from an :class:`Episode` by :meth:`GaitEnv.record`.

    Attributes
    ----------
    qpos : (..., n + 1, nq) generalized positions
    foot_x : (..., n + 1, n_feet) horizontal position of each foot's contact point, m
    foot_h : (..., n + 1, n_feet) height of each foot's lowest point above the floor, m
    fallen : (..., n + 1) bool, the fall condition holds (or the state is not finite)
    finite : (..., n + 1) bool, the physics state is finite
    com_h : (..., n + 1) height of the robot's centre of mass (the subtree of body 1,
        the root body), m
    sensordata : (..., n + 1, nsensordata) the sensors, where an environment's metrics
        read more of them (:class:`jaxdmp_envs.legged.LeggedEnv`'s trunk axes); None
        otherwise
    """

    qpos: jax.Array
    foot_x: jax.Array
    foot_h: jax.Array
    fallen: jax.Array
    finite: jax.Array
    com_h: jax.Array
    sensordata: jax.Array | None = None


def snapshot(ps) -> Episode:
    """One instant of an MJX pipeline state as an :class:`Episode` entry."""
    ok = jnp.all(jnp.isfinite(ps.qpos)) & jnp.all(jnp.isfinite(ps.qvel))
    return Episode(ps.qpos, ps.sensordata, ok)


def stack_instants(first, rest):
    """One pytree of ``n + 1`` instants from the first (no time axis) and the ``n`` after
    it (a scan's stacked outputs)."""
    return jax.tree.map(lambda a, b: jnp.concatenate([a[None], b]), first, rest)


def run_episode(env, state, actions: jax.Array) -> Episode:
    """Step ``env`` from ``state`` through ``actions`` (n, action_size) in a scan and
    record qpos and the sensors at every control instant. The whole episode always
    runs ``n`` steps (so that it vmaps); what happens after a fall is ignored by
    :func:`gait_metrics`. The actions take the physics state's dtype (float32 DMP
    targets with float32 physics; float64 ones, from a float64 DMP, too).
    """
    actions = jnp.asarray(actions, state.pipeline_state.qpos.dtype)

    def body(s, a):
        s = env.step(s, a)
        return s, snapshot(s.pipeline_state)

    _, rec = jax.lax.scan(body, state, actions)
    return stack_instants(snapshot(state.pipeline_state), rec)


def contact_states(foot_h: jax.Array, down: float = 0.002, up: float = 0.006) -> jax.Array:
    """Foot contact with hysteresis: a foot lands when its lowest point is below
    ``down`` m and lifts off when it rises above ``up`` m. ``foot_h`` (n + 1, n_feet)
    gives a bool array of the same shape."""

    def body(c, h):
        c = jnp.where(c, h < up, h < down)
        return c, c

    c0 = foot_h[0] < down
    _, cs = jax.lax.scan(body, c0, foot_h[1:])
    return jnp.concatenate([c0[None], cs])


def alive_mask(fallen: jax.Array) -> jax.Array:
    """True at every instant before the first fall, shape (n + 1,)."""
    return jnp.cumsum(fallen.astype(jnp.int32)) == 0


def gait_metrics(rec: EpisodeRecord, dt: float, t_max: float) -> dict[str, jax.Array]:
    """Metrics of one episode (no batch axes; vmap for a population).

    distance_m : forward (x) displacement of the root from t = 0 to the last instant
        before a fall (or the end)
    stable_time_s : time before the first fall (``t_max`` when it never falls)
    fell : the fall condition held at some instant; diverged : the state became non-finite
    speed_mps : distance_m / stable_time_s
    step_frequency_hz : gait cycles per second, i.e. touchdowns per foot per second
        while standing
    n_touchdowns : touchdowns of all feet before the fall
    """
    alive = alive_mask(rec.fallen)
    n_alive = jnp.sum(alive)
    last = n_alive - 1
    stable = jnp.where(alive[-1], t_max, n_alive * dt)
    x = rec.qpos[:, 0]
    distance = x[last] - x[0]
    contact = contact_states(rec.foot_h)
    touchdown = contact[1:] & ~contact[:-1] & alive[1:, None]
    n_feet = rec.foot_h.shape[-1]
    n_td = jnp.sum(touchdown)
    safe = jnp.maximum(stable, dt)
    return {
        "distance_m": distance,
        "stable_time_s": stable,
        "fell": ~alive[-1],
        "diverged": ~jnp.all(rec.finite),
        "speed_mps": distance / safe,
        "step_frequency_hz": n_td / n_feet / safe,
        "n_touchdowns": n_td,
        "_touchdown": touchdown,
    }


def finite_or(value: jax.Array, ok: jax.Array, penalty: float) -> jax.Array:
    """``value`` where ``ok`` and it is finite, else ``penalty``."""
    return jnp.where(ok & jnp.isfinite(value), value, penalty)


# --- outputs -------------------------------------------------------------------------

def render_frames(mj_model: mujoco.MjModel, qpos: np.ndarray, size=(360, 480),
                  camera: str = "side", context=None) -> list[np.ndarray]:
    """RGB frames (height, width, 3) uint8 of each pose in ``qpos`` (n, nq), seen from
    the named camera, in an offscreen OpenGL context of class ``context`` (default:
    :func:`jaxdmp_envs.opengl.context_class`'s). Shadows, reflections and the skybox
    are off: with Mesa's software renderer they took three quarters of each frame's
    time."""
    return list(iter_frames(mj_model, qpos, size, camera, context))


def drawn(mj_model: mujoco.MjModel) -> mujoco.MjModel:
    """The model as the videos draw it. Public robot files put their collision geoms in
    group 3, which MuJoCo hides by default, beside visual meshes in group 2. Where the
    robot has no such visual geoms (drawn and colliding with nothing), a copy with its
    hidden geoms (groups 3-5) in group 0, so that a file without meshes shows its links;
    where it has them, a copy that draws only the links that show no geom at all; the
    model itself where nothing of the robot is hidden. Groups act on the drawing alone,
    not on the physics."""
    on = np.asarray(mujoco.MjvOption().geomgroup, bool)  # MuJoCo's default groups
    robot = mj_model.geom_bodyid > 0
    shows = on[np.clip(mj_model.geom_group, 0, len(on) - 1)]
    hidden = robot & ~shows
    visual = robot & shows & (mj_model.geom_contype == 0) & (mj_model.geom_conaffinity == 0)
    if visual.any():  # only the links that show nothing
        bare = ~np.isin(mj_model.geom_bodyid, mj_model.geom_bodyid[robot & shows])
        hidden &= bare
    if not hidden.any():
        return mj_model
    m = copy.deepcopy(mj_model)
    m.geom_group[hidden] = 0
    return m


def iter_frames(mj_model: mujoco.MjModel, qpos: np.ndarray, size=(360, 480),
                camera: str = "side", context=None):
    """:func:`render_frames` one frame at a time, as each is rendered (a generator: its
    OpenGL context lives in the thread that iterates it, until the last frame), of the
    model as :func:`drawn` gives it."""
    mj_model = drawn(mj_model)
    if context is None:
        context, why = opengl.context_class()
        if context is None:
            raise RuntimeError(f"no offscreen OpenGL ({why})")
    height, width = size
    gl = context(width, height)
    gl.make_current()
    con = None
    try:
        scene = mujoco.MjvScene(mj_model, maxgeom=10000)
        option, cam = mujoco.MjvOption(), mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        cam.fixedcamid = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if cam.fixedcamid < 0:
            raise ValueError(f"the model has no camera {camera!r}")
        con = mujoco.MjrContext(mj_model, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, con)
        rect = mujoco.MjrRect(0, 0, width, height)
        data = mujoco.MjData(mj_model)
        for q in np.asarray(qpos):
            data.qpos[:] = q
            mujoco.mj_forward(mj_model, data)
            mujoco.mjv_updateScene(mj_model, data, option, None, cam,
                                   mujoco.mjtCatBit.mjCAT_ALL, scene)
            for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION,
                         mujoco.mjtRndFlag.mjRND_SKYBOX):
                scene.flags[flag] = False
            mujoco.mjr_render(rect, scene, con)
            rgb = np.empty((height, width, 3), np.uint8)
            mujoco.mjr_readPixels(rgb, None, rect, con)
            yield np.flipud(rgb)
    finally:
        if con is not None:
            con.free()
        gl.free()


VIDEOS = ("mp4", "gif", "none")  # the video formats of the outputs (none: no video)
MP4_CRF = 23  # H.264 constant rate factor: x264's default quality


def mp4_encoder() -> str | None:
    """Why an MP4 cannot be written here (imageio's ffmpeg plugin needs the
    ``imageio-ffmpeg`` package and its ffmpeg binary), or None when it can."""
    try:
        import imageio_ffmpeg

        imageio_ffmpeg.get_ffmpeg_exe()
    except (ImportError, RuntimeError, OSError) as exc:
        return f"no H.264 encoder ({type(exc).__name__}: {exc}; pip install imageio-ffmpeg)"
    return None


def render_video(mj_model: mujoco.MjModel, qpos: np.ndarray, dt: float, path: str | Path,
                 fps: int = 20, size=(360, 480), camera: str = "side") -> str:
    """Render ``qpos`` (n, nq), sampled every ``dt`` s, at ``fps`` frames per second
    (:func:`iter_frames`, without multisampling: the software rasterizer spends half
    of each frame on it) to an MP4 (H.264 at :data:`MP4_CRF`, yuv420p, which browsers
    and players show; ffmpeg encodes each frame while the next renders) or a GIF, by
    ``path``'s suffix. Returns the path written."""
    import imageio.v2 as imageio

    stride = max(1, round(1.0 / (fps * dt)))
    plain = copy.deepcopy(mj_model)
    plain.vis.quality.offsamples = 0
    frames = iter_frames(plain, np.asarray(qpos)[::stride], size, camera)
    path = str(path)
    if path.endswith(".gif"):
        imageio.mimsave(path, list(frames), duration=1000.0 / fps, loop=0)
    else:  # each frame goes to the encoder (its own process) as soon as it is rendered
        with warnings.catch_warnings():  # the encoder's fork is followed by exec
            warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called",
                                    category=RuntimeWarning)
            with imageio.get_writer(path, format="FFMPEG", fps=fps, codec="libx264",
                                    quality=None, macro_block_size=2, ffmpeg_log_level="error",
                                    output_params=["-crf", str(MP4_CRF), "-preset", "veryfast"]
                                    ) as writer:
                for frame in frames:
                    writer.append_data(frame)
    return path


def save_episode_outputs(env: GaitEnv, run_episode, weights, dt: float, out_dir, joints,
                         plot, prefix: str = "", mj_model: mujoco.MjModel | None = None,
                         video: str = "mp4") -> list[str]:
    """Run one episode and save what a training run shows of it: ``trajectories.npz``
    (t, qpos, DMP targets, joint names), ``joint_trajectories.png`` and ``gait.gif``,
    each name after ``prefix``.

    ``run_episode(weights) -> (EpisodeRecord, targets (n + 1, nu))``, jitted;
    ``plot(fig, t, qpos, targets)`` draws the joint plot on a matplotlib ``Figure``
    (made here without pyplot, so that matplotlib's backend stays as it is); the video
    renders
    ``mj_model`` (default ``env.mj_model``; a model with the ground the episode ran on).
    Returns the paths.
    """
    from matplotlib.figure import Figure

    out = Path(out_dir)
    rec, q = jax.device_get(run_episode(jax.tree.map(jnp.asarray, weights)))
    # the video (rendering releases the GIL) renders while the files and the plot are made
    with ThreadPoolExecutor(1, thread_name_prefix="jaxdmp-video") as pool:
        rendered = pool.submit(try_render_video, env.mj_model if mj_model is None else mj_model,
                               rec.qpos, dt, out / f"{prefix}gait", video)
        t = np.arange(q.shape[0]) * dt
        paths = [str(out / f"{prefix}trajectories.npz")]
        np.savez(paths[0], t=t, qpos=rec.qpos, targets=q, joints=np.array(joints))
        fig = Figure(figsize=(8, 5))
        plot(fig, t, rec.qpos, q)
        fig.tight_layout()
        paths.append(str(out / f"{prefix}joint_trajectories.png"))
        fig.savefig(paths[-1], dpi=120)
        return paths + rendered.result()


def try_render_video(mj_model: mujoco.MjModel, qpos: np.ndarray, dt: float,
                     stem: str | Path, video: str = "mp4") -> list[str]:
    """:func:`render_video` to ``stem`` plus the ``video`` format's suffix (one of
    :data:`VIDEOS`; "none" writes nothing), or nothing (with one line that says why and
    what to install) where there is no offscreen OpenGL, so that a training run keeps its
    other outputs. An MP4 without an H.264 encoder (:func:`mp4_encoder`) is a GIF, with
    one line that says so."""
    if video not in VIDEOS:
        raise ValueError(f"video must be one of {', '.join(VIDEOS)}; got {video!r}")
    if video == "none":
        return []
    if video == "mp4" and (why := mp4_encoder()) is not None:
        print(f"{why}: writing a GIF")
        video = "gif"
    missing = opengl.missing_message()
    if missing is None:
        try:
            return [render_video(mj_model, qpos, dt, f"{stem}.{video}")]
        except Exception as exc:  # a backend that loads but cannot make a context
            missing = (f"{type(exc).__name__}: {exc}; on Debian or Ubuntu: apt-get install "
                       f"{opengl.DEBIAN_PACKAGES}")
    print(f"video skipped: {missing}")
    return []
