"""Perturbations and terrain for the robots: pushes, slopes, rough ground, mass and
friction changes, and the fixed, seeded suite that measures a gait's robustness.

A :class:`Condition` is a pytree of arrays, one episode's physics changes, so a batch of
them (a leading axis on every leaf) runs as one vmapped MJX call:

* ``gravity`` (3,) m/s^2: a slope of angle theta is the flat floor under gravity
  tilted by theta (``g (-sin theta, 0, -cos theta)`` for an uphill slope in +x), so
  distances and the fall tests are measured along the slope;
* ``mass_scale`` (nbody,): each body's mass and inertia are multiplied by it;
* ``friction`` (npair,): the tangential friction coefficient of each foot-floor
  contact pair (1.0 in the models);
* ``push`` (3,) N, ``push_window`` (2,) int: a force on the trunk's centre of mass
  during the control steps ``[start, stop)``, a push of impulse ``push * (stop -
  start) * dt``;
* ``hfield`` (nhfielddata,): the heights of the rough-ground model's heightfield,
  normalized to [0, 1] of :data:`TERRAIN_RANGE` (empty for the flat model).

Rough ground is a second model, the robot's with its floor replaced by a heightfield
(:func:`terrain_model`): smooth random ground (:func:`rough_heights`) of a set RMS
roughness, flat within :data:`FLAT_START` m of the start. Every other condition runs on
the robot's own model, so the suite's nominal condition is the training episode.

:func:`suite` lists the robot's fixed conditions; :func:`evaluate` runs a gait (open
loop, or closed loop with :mod:`jaxdmp_envs.feedback`) over a batch of them and returns
its survival, speed and distance in each.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from jaxdmp_envs import common
from mujoco import mjx

from jaxdmp.cpu import scope

TERRAIN_RANGE = 0.3  # m: the heightfield spans heights -0.15 .. +0.15 m about the floor
FLAT_START = 0.6  # m: the ground is flat within this distance of the start (x = 0)
RAMP = 0.5  # m: beyond it the roughness ramps in over this distance
PUSH_DURATION = 0.1  # s


class Condition(NamedTuple):
    """One episode's physics changes (see the module docstring for the units)."""

    gravity: jax.Array
    mass_scale: jax.Array
    friction: jax.Array
    push: jax.Array
    push_window: jax.Array
    hfield: jax.Array


@dataclasses.dataclass(frozen=True)
class RobotSuite:
    """A robot's perturbation sizes.

    trunk : the body that pushes act on
    pushes : the pushes' sizes as the whole robot's velocity change, m/s (each is
        applied forward and backward)
    push_times : when pushes start, s (spread over one gait cycle)
    slopes_deg : slope angles, degrees (positive: uphill)
    mass_scales : whole-robot mass factors
    trunk_mass_scales : trunk-only mass factors (a payload)
    frictions : friction coefficients
    roughness : RMS heights of the rough ground, m
    terrain_seeds : seeds of the evaluation's rough grounds
    correlation : the rough ground's correlation length, m
    extent : (x_min, x_max, half_width) of the heightfield, m
    cell : the heightfield's grid spacing, m
    planar : the ground varies along x only (the planar walker)
    """

    trunk: str
    pushes: tuple[float, ...]
    push_times: tuple[float, ...]
    slopes_deg: tuple[float, ...] = (-6.0, -3.0, 3.0, 6.0)
    mass_scales: tuple[float, ...] = (0.8, 1.2)
    trunk_mass_scales: tuple[float, ...] = (0.8, 1.2)
    frictions: tuple[float, ...] = (0.5, 0.75, 1.25, 1.5)
    roughness: tuple[float, ...] = (0.01, 0.02)
    terrain_seeds: tuple[int, ...] = (0, 1, 2)
    correlation: float = 0.3
    extent: tuple[float, float, float] = (-2.0, 18.0, 0.5)
    cell: float = 0.05
    planar: bool = True


def body_id(mj_model: mujoco.MjModel, name: str) -> int:
    return mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_BODY, name)


def terrain_model(env: common.GaitEnv, s: RobotSuite) -> mujoco.MjModel:
    """The robot's model (tuned as ``env``'s) with the feet's contact pairs moved from
    the floor plane to a heightfield ``terrain`` covering ``s.extent``, flat at 0 until
    :func:`rough_heights` fills it."""
    spec = env.spec()
    x0, x1, half = s.extent
    ncol = round((x1 - x0) / s.cell) + 1
    nrow = 3 if s.planar else round(2 * half / s.cell) + 1
    h = spec.add_hfield(name="terrain", size=[(x1 - x0) / 2, half, TERRAIN_RANGE, 0.1],
                        nrow=nrow, ncol=ncol)
    h.userdata = list(np.linspace(0.0, 1.0, nrow * ncol))  # replaced below
    # on a static body after the robot's, so that every body and geom of the robot keeps
    # its id (the envs' feet, trunk and contacts are read by id)
    ground = spec.worldbody.add_body(name="terrain", pos=[(x0 + x1) / 2, 0.0, -TERRAIN_RANGE / 2])
    ground.add_geom(name="terrain", type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname="terrain")
    for pair in spec.pairs:
        pair.geomname2 = "terrain"
    if not spec.pairs:  # contacts by contype/conaffinity: the terrain replaces the floor
        floor = spec.geom("floor")
        floor.contype = floor.conaffinity = 0
        terrain = spec.geom("terrain")
        terrain.contype = terrain.conaffinity = 1
    m = spec.compile()
    m.hfield_data[:] = 0.5  # flat, at z = 0
    if env.mj_model.opt.iterations != m.opt.iterations:  # the env's tuned solver
        common.tune(m)
    return m


def rough_heights(mj_model: mujoco.MjModel, s: RobotSuite, roughness: float,
                  seed: int) -> np.ndarray:
    """Heightfield data (nrow * ncol,) of smooth random ground: white noise from
    ``seed`` smoothed by a Gaussian of ``s.correlation`` m, scaled to an RMS height of
    ``roughness`` m, faded in beyond :data:`FLAT_START` m of the start and normalized
    to [0, 1] of :data:`TERRAIN_RANGE` (0.5 is the floor's height)."""
    nrow, ncol = int(mj_model.hfield_nrow[0]), int(mj_model.hfield_ncol[0])
    x0, x1, half = s.extent
    rng = np.random.default_rng(seed)
    sd = s.correlation / s.cell  # cells
    k = np.exp(-0.5 * (np.arange(-math.ceil(3 * sd), math.ceil(3 * sd) + 1) / sd) ** 2)

    def smooth(a, axis):
        return np.apply_along_axis(lambda v: np.convolve(v, k, "same"), axis, a)

    if s.planar:
        z = smooth(rng.standard_normal(ncol), 0)[None, :].repeat(nrow, 0)
    else:
        z = smooth(smooth(rng.standard_normal((nrow, ncol)), 0), 1)
    z *= roughness / z.std()
    x = np.linspace(x0, x1, ncol)
    y = np.linspace(-half, half, nrow)
    r = np.hypot(x[None, :], 0.0 if s.planar else y[:, None])
    z *= np.clip((r - FLAT_START) / RAMP, 0.0, 1.0)
    return np.clip(0.5 + z / TERRAIN_RANGE, 0.0, 1.0).ravel().astype(np.float32)


def nominal(mj_model: mujoco.MjModel, hfield: np.ndarray | None = None) -> Condition:
    """The model as it is: gravity, masses, friction unchanged, no push."""
    g = np.asarray(mj_model.opt.gravity, np.float32)
    return Condition(g, np.ones(mj_model.nbody, np.float32),
                     np.asarray(mj_model.pair_friction[:, 0], np.float32),
                     np.zeros(3, np.float32), np.zeros(2, np.int32),
                     np.zeros(0, np.float32) if hfield is None else hfield)


def slope_label(degrees: float) -> str:
    """The suite's label of a slope of ``degrees`` (positive uphill): "+6 deg"."""
    return f"{degrees:+g} deg"


def slope_of(label: str) -> float | None:
    """The slope, degrees, that a label of :func:`slope_label` names ("+6 deg" -> 6.0);
    None for a label of any other condition."""
    if not (isinstance(label, str) and label.endswith(" deg")):
        return None
    try:
        return float(label[:-len(" deg")])
    except ValueError:
        return None


def slope_gravity(g: float, degrees: float) -> np.ndarray:
    """Gravity (3,) that makes the flat floor a slope of ``degrees`` (uphill in +x)."""
    t = math.radians(degrees)
    return np.array([-g * math.sin(t), 0.0, -g * math.cos(t)], np.float32)


def push_condition(mj_model, s: RobotSuite, dv: float, t: float, dt: float) -> Condition:
    """A push on ``s.trunk`` that changes the whole robot's velocity by ``dv`` m/s
    (impulse ``M dv``, over :data:`PUSH_DURATION` s) starting at ``t`` s."""
    c = nominal(mj_model)
    force = float(np.sum(mj_model.body_mass)) * dv / PUSH_DURATION
    start = round(t / dt)
    stop = start + round(PUSH_DURATION / dt)
    return c._replace(push=np.array([force, 0.0, 0.0], np.float32),
                      push_window=np.array([start, stop], np.int32))


def stack(conditions: list[Condition]) -> Condition:
    """A batch (leading axis) of conditions."""
    return jax.tree.map(lambda *a: np.stack(a), *conditions)


def suite(env: common.GaitEnv, s: RobotSuite) -> tuple[list[tuple[str, str]], Condition,
                                                    list[tuple[str, str]], Condition,
                                                    mujoco.MjModel]:
    """The robot's fixed evaluation suite.

    Returns ``(flat_names, flat, rough_names, rough, rough_model)``: the conditions on
    the robot's own model (nominal, pushes forward and backward at each size and time,
    slopes, whole-robot and trunk mass changes, frictions) and on the rough-ground
    model (each roughness with each of ``terrain_seeds``), as (group, label) names and
    stacked :class:`Condition` batches; ``s``: the robot's suite
    (:attr:`jaxdmp_envs.robot.Robot.suite`)."""
    m = env.mj_model
    g = float(np.linalg.norm(m.opt.gravity))
    names, flat = [("nominal", "nominal")], [nominal(m)]
    for dv in s.pushes:
        for sign, word in ((1.0, "forward"), (-1.0, "backward")):
            for t in s.push_times:
                names.append(("push", f"{word} {dv:g} m/s at {t:g} s"))
                flat.append(push_condition(m, s, sign * dv, t, env.dt))
    for deg in s.slopes_deg:
        names.append(("slope", slope_label(deg)))
        flat.append(nominal(m)._replace(gravity=slope_gravity(g, deg)))
    trunk = body_id(m, s.trunk)
    for f in s.mass_scales:
        names.append(("mass", f"robot x{f:g}"))
        flat.append(nominal(m)._replace(mass_scale=np.full(m.nbody, f, np.float32)))
    for f in s.trunk_mass_scales:
        names.append(("mass", f"trunk x{f:g}"))
        flat.append(nominal(m)._replace(mass_scale=_scaled_body(m.nbody, trunk, f)))
    for mu in s.frictions:
        names.append(("friction", f"mu {mu:g}"))
        flat.append(nominal(m)._replace(friction=np.full(m.npair, mu, np.float32)))
    tm = terrain_model(env, s)
    rough_names, rough = [], []
    for r in s.roughness:
        for seed in s.terrain_seeds:
            rough_names.append(("rough", f"{100 * r:g} cm, ground {seed}"))
            rough.append(nominal(tm, rough_heights(tm, s, r, seed)))
    return names, stack(flat), rough_names, stack(rough), tm


def named(env: common.GaitEnv, s: RobotSuite, label: str, any_slope: bool = False
          ) -> tuple[Condition, mujoco.MjModel | None]:
    """The suite's condition labelled ``label`` (as :func:`suite` names it: "+6 deg",
    "mu 0.5", "2 cm, ground 0") and the rough-ground model it runs on (None: the robot's
    own model). With ``any_slope``, a slope label that is not the suite's ("+4.5 deg")
    names that slope, made as the suite makes its own: a slope off the suite, to train
    on. ValueError, listing the suite's labels, for an unknown one."""
    flat_names, flat, rough_names, rough, terrain = suite(env, s)
    for names, batch, model in ((flat_names, flat, None), (rough_names, rough, terrain)):
        found = [i for i, (_, name) in enumerate(names) if name == label]
        if found:
            return jax.tree.map(lambda a, i=found[0]: np.asarray(a[i]), batch), model
    degrees = slope_of(label)
    if any_slope and degrees is not None:
        m = env.mj_model
        g = float(np.linalg.norm(m.opt.gravity))
        return nominal(m)._replace(gravity=slope_gravity(g, degrees)), None
    labels = [name for _, name in flat_names + rough_names]
    raise ValueError(f"no condition {label!r}; the suite's: {', '.join(labels)}")


def rough_ground(env: common.GaitEnv, s: RobotSuite, roughness: float | None = None,
                 seed: int | None = None) -> tuple[mujoco.MjModel, Condition, int]:
    """One of the evaluation's rough grounds (default: the suite's first, the suite ``s``'s
    smaller roughness on its first terrain seed): ``(model, condition, trunk)``, the
    rough-ground model with the heights in its data (so that it renders them), the
    condition that runs it on MJX and the pushed body's id."""
    tm = terrain_model(env, s)
    heights = rough_heights(tm, s, min(s.roughness) if roughness is None else roughness,
                            s.terrain_seeds[0] if seed is None else seed)
    tm.hfield_data[:] = heights
    return tm, nominal(tm, heights), body_id(env.mj_model, s.trunk)


TERRAIN_RGBA = (0.55, 0.5, 0.42, 1.0)  # the rough ground in videos


def shown(tm: mujoco.MjModel) -> mujoco.MjModel:
    """A copy of the rough-ground model ``tm`` for videos: the floor plane (which
    nothing touches there) hidden and the heightfield coloured, so that the ground the
    robot walks on is the one seen. The physics are ``tm``'s."""
    m = copy.deepcopy(tm)
    m.geom_rgba[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "floor"), 3] = 0.0
    m.geom_rgba[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "terrain")] = TERRAIN_RGBA
    return m


def rough_run(env: common.GaitEnv, s: RobotSuite, on) -> tuple[mujoco.MjModel, object]:
    """``(model, run)``: :func:`rough_ground`'s model as videos show it (:func:`shown`)
    and ``run(weights) -> on(weights, sys, condition, trunk)``, jitted, the episode on
    that ground (``on`` as :func:`jaxdmp_envs.feedback.recorded` makes it)."""
    tm, c, trunk = rough_ground(env, s)
    sys = common.put_model(tm, env.mjx_hint)
    return shown(tm), jax.jit(lambda w: on(w, sys, jax.tree.map(jnp.asarray, c), trunk))


def _scaled_body(nbody: int, body: int, f: float) -> np.ndarray:
    a = np.ones(nbody, np.float32)
    a[body] = f
    return a


# --- episodes under a condition -----------------------------------------------------------

def apply(sys: mjx.Model, c: Condition) -> mjx.Model:
    """The MJX model ``sys`` with the condition's gravity, masses, friction and (when
    ``c.hfield`` is not empty) heightfield; traceable, so it vmaps over conditions."""
    dtype = sys.body_mass.dtype
    mu = jnp.asarray(c.friction, dtype)[:, None]
    # the robot's bodies' factors; the terrain model's static ground body, last, keeps 1
    scale = jnp.asarray(c.mass_scale)
    scale = jnp.concatenate([scale, jnp.ones(sys.body_mass.shape[0] - scale.shape[-1],
                                             scale.dtype)])
    sys = sys.replace(opt=sys.opt.replace(gravity=jnp.asarray(c.gravity, dtype)),
                      body_mass=sys.body_mass * scale,
                      body_inertia=sys.body_inertia * scale[:, None],
                      pair_friction=sys.pair_friction.at[:, :2].set(mu))
    if c.hfield.shape[-1]:
        sys = sys.replace(hfield_data=jnp.asarray(c.hfield, sys.hfield_data.dtype))
    return sys


def start(env: common.GaitEnv, m: mjx.Model, q0: jax.Array,
          root_vx: jax.Array | float = 0.0) -> mjx.Data:
    """The episode's first state on model ``m``: ``env.reset_to(q0, root_vx)``'s."""
    d = mjx.make_data(m).replace(qpos=env.initial_qpos(q0), qvel=env.initial_qvel(root_vx),
                                 ctrl=q0)
    with scope():
        return mjx.forward(m, d)


def advance(env: common.GaitEnv, m: mjx.Model, d: mjx.Data, q: jax.Array, c: Condition,
            i: jax.Array, trunk: int) -> mjx.Data:
    """Control step ``i`` on model ``m``: the servo targets ``q`` (nu,) rad, clipped as
    ``env.step`` clips them, held for ``env.n_frames`` physics steps, with the
    condition's push on body ``trunk`` while ``i`` is in its window."""
    u = env.targets_from_action(env.action_from_targets(q))
    on = (i >= c.push_window[0]) & (i < c.push_window[1])
    push = jnp.where(on, jnp.asarray(c.push, env.dtype), 0.0)
    d = d.replace(ctrl=u, xfrc_applied=jnp.zeros((m.nbody, 6), env.dtype).at[trunk, :3].set(push))
    with scope():
        return jax.lax.fori_loop(0, env.n_frames, lambda _, d: mjx.step(m, d), d)


def episode(env: common.GaitEnv, sys: mjx.Model, targets: jax.Array, c: Condition,
            trunk: int, root_vx: jax.Array | float = 0.0, record: Callable | None = None):
    """The open-loop episode of the servo ``targets`` (n + 1, nu) rad under condition
    ``c``, on the MJX model ``sys`` (``env.sys`` or a :func:`terrain_model`): as the
    tasks' episodes (:func:`jaxdmp_envs.common.run_episode` from ``env.reset_to
    (targets[0], root_vx)``), with the push on body ``trunk``. Returns the
    :class:`jaxdmp_envs.common.Episode` of the ``n + 1`` control instants; with
    ``record(d) -> pytree`` of an ``mjx.Data``, ``(Episode, recorded)``, what it returned
    at each instant, stacked (n + 1, ...)."""
    m = apply(sys, c)
    targets = jnp.asarray(targets, env.dtype)
    d = start(env, m, targets[0], root_vx)

    def seen(d):
        return common.snapshot(d) if record is None else (common.snapshot(d), record(d))

    def body(d, inp):
        i, q = inp
        d = advance(env, m, d, q, c, i, trunk)
        return d, seen(d)

    _, rec = jax.lax.scan(body, d, (jnp.arange(targets.shape[0] - 1), targets[1:]))
    return common.stack_instants(seen(d), rec)


def evaluate(env: common.GaitEnv, run, conditions: Condition, t_max: float
             ) -> dict[str, jax.Array]:
    """Run ``run(c) -> Episode`` (an open-loop :func:`episode` or a closed-loop
    :func:`jaxdmp_envs.feedback.episode`) under each of a batch of ``conditions``:
    returns ``survived`` (batch,) bool (no fall in the ``t_max`` s episode),
    ``speed_mps`` and ``distance_m`` (batch,) (:func:`jaxdmp_envs.common.gait_metrics`'s,
    along the floor or slope), and ``late_speed_mps`` (batch,): the root's forward speed
    over the episode's second half, m/s (``(x(T) - x(T / 2)) / (T / 2)``, along the floor
    or slope; read it where the episode ``survived``: it counts no fall), which tells a
    gait that walks on from one that stands, stalls or is carried backwards."""

    def one(c):
        rec = env.record(run(c))
        m = common.gait_metrics(rec, env.dt, t_max)
        x = rec.qpos[:, 0]
        n = x.shape[0] - 1
        half = n // 2
        late = (x[n] - x[half]) / ((n - half) * env.dt)
        return dict(survived=~m["fell"], speed_mps=m["speed_mps"], distance_m=m["distance_m"],
                    late_speed_mps=late)

    return jax.vmap(one)(conditions)


# --- random conditions, for training ---------------------------------------------------------

GROUPS = ("nominal", "push", "slope", "mass", "friction", "rough")


def sample(key: jax.Array, s: RobotSuite, mj_model: mujoco.MjModel,
           terrain: mujoco.MjModel, dt: float, t_max: float,
           weights: tuple[float, ...] | None = None) -> tuple[Condition, jax.Array]:
    """One random condition from the suite's distribution: a group drawn from
    :data:`GROUPS`, uniformly or in proportion to ``weights`` (one per group, >= 0, see
    :func:`group_weights`), then its size uniformly within the suite's range (a push of up to
    ``max(s.pushes)`` m/s either way at a time in [1, t_max - 1] s; a slope of up to
    ``max |s.slopes_deg|``; robot and trunk masses x0.8-1.2; friction 0.5-1.5; rough
    ground of RMS height up to ``max(s.roughness)``, from ``key``).

    Returns ``(condition, rough)``: the condition with the heightfield of ``terrain``
    (flat unless ``rough``), and whether it is rough ground (then it runs on the
    terrain model; otherwise on the robot's own, without the ``hfield``). jax.random
    draws training's grounds; the evaluation's come from NumPy seeds
    (:func:`rough_heights`), so training never sees them.
    """
    kg, k1, k2, k3, k4 = jax.random.split(key, 5)
    if weights is None:
        group = jax.random.randint(kg, (), 0, len(GROUPS))
    else:
        p = np.asarray(weights, np.float64)
        group = jax.random.choice(kg, len(GROUPS), p=jnp.asarray(p / p.sum(), jnp.float32))
    u = jax.random.uniform(k1, (4,), minval=-1.0, maxval=1.0)
    base = nominal(mj_model)
    g = float(np.linalg.norm(mj_model.opt.gravity))
    is_ = {name: group == i for i, name in enumerate(GROUPS)}
    # push
    total = float(np.sum(mj_model.body_mass))
    force = jnp.where(is_["push"], total * max(s.pushes) * u[0] / PUSH_DURATION, 0.0)
    start = jnp.round(jax.random.uniform(k2, (), minval=1.0, maxval=t_max - 1.0) / dt)
    start = start.astype(jnp.int32)
    window = jnp.stack([start, start + round(PUSH_DURATION / dt)])
    # slope
    theta = jnp.where(is_["slope"], jnp.deg2rad(max(abs(a) for a in s.slopes_deg)) * u[1], 0.0)
    gravity = jnp.stack([-g * jnp.sin(theta), 0.0, -g * jnp.cos(theta)])
    # masses
    trunk = body_id(mj_model, s.trunk)
    robot = 1.0 + 0.2 * u[2]
    payload = 1.0 + 0.2 * jax.random.uniform(k3, (), minval=-1.0, maxval=1.0)
    scale = jnp.full(mj_model.nbody, robot).at[trunk].mul(payload)
    scale = jnp.where(is_["mass"], scale, 1.0)
    # friction
    mu = jnp.where(is_["friction"], 1.0 + 0.5 * u[3], jnp.asarray(base.friction))
    # rough ground
    roughness = jax.random.uniform(k4, (), maxval=max(s.roughness))
    heights = random_heights(jax.random.fold_in(k4, 1), terrain, s, roughness)
    hfield = jnp.where(is_["rough"], heights, 0.5).astype(jnp.float32)
    c = Condition(gravity.astype(jnp.float32), scale.astype(jnp.float32),
                  jnp.broadcast_to(mu, base.friction.shape).astype(jnp.float32),
                  jnp.stack([force, 0.0, 0.0]).astype(jnp.float32),
                  jnp.where(is_["push"], window, 0), hfield)
    return c, is_["rough"]


def random_heights(key: jax.Array, terrain: mujoco.MjModel, s: RobotSuite,
                   roughness: jax.Array) -> jax.Array:
    """:func:`rough_heights` in JAX, from ``key``: (nrow * ncol,) in [0, 1]."""
    nrow, ncol = int(terrain.hfield_nrow[0]), int(terrain.hfield_ncol[0])
    x0, x1, half = s.extent
    sd = s.correlation / s.cell
    k = np.exp(-0.5 * (np.arange(-math.ceil(3 * sd), math.ceil(3 * sd) + 1) / sd) ** 2)
    k = jnp.asarray(k, jnp.float32)

    def smooth(a, axis):
        return jnp.apply_along_axis(lambda v: jnp.convolve(v, k, mode="same"), axis, a)

    if s.planar:
        z = jnp.repeat(smooth(jax.random.normal(key, (ncol,)), 0)[None, :], nrow, 0)
    else:
        z = smooth(smooth(jax.random.normal(key, (nrow, ncol)), 0), 1)
    z = z * roughness / jnp.std(z)
    x = np.linspace(x0, x1, ncol)
    y = np.linspace(-half, half, nrow)
    r = np.hypot(x[None, :], 0.0 if s.planar else y[:, None])
    z = z * jnp.asarray(np.clip((r - FLAT_START) / RAMP, 0.0, 1.0), jnp.float32)
    return jnp.clip(0.5 + z / TERRAIN_RANGE, 0.0, 1.0).ravel()


def flat_part(c: Condition) -> Condition:
    """The condition without its heightfield (for the robot's own model)."""
    return c._replace(hfield=jnp.zeros(c.hfield.shape[:-1] + (0,), jnp.float32))


def group_weights(weights: dict[str, float]) -> tuple[float, ...]:
    """How often :func:`sample` draws each of :data:`GROUPS`, relative, from
    ``{group: weight}`` (the groups left out weigh 1): ``{"slope": 3}`` draws slopes three
    times as often as each other group. ValueError for an unknown group, a weight that
    is negative or not finite, or weights that are all zero."""
    unknown = sorted(set(weights) - set(GROUPS))
    if unknown:
        raise ValueError(f"condition weights: unknown group {', '.join(unknown)} (the groups: "
                         f"{', '.join(GROUPS)})")
    w = tuple(float(weights.get(g, 1.0)) for g in GROUPS)
    if not all(math.isfinite(v) and v >= 0.0 for v in w) or sum(w) == 0.0:
        raise ValueError(f"condition weights must be finite, >= 0 and not all 0; got "
                         f"{dict(zip(GROUPS, w, strict=True))}")
    return w


def randomized(env: common.GaitEnv, s: RobotSuite, t_max: float,
               weights: tuple[float, ...] | None = None):
    """``run(key, on) -> on(sys, condition, trunk)``: a random condition from ``key``
    (:func:`sample`, from the robot's suite ``s``, its groups drawn by ``weights``) and
    ``on`` called with the MJX
    model it runs on (the rough-ground model for rough ground, else ``env.sys``), the
    condition and the trunk's body id. ``key`` must be the same for a whole population
    (common random numbers); the two models are then a ``lax.cond``, and only one runs."""
    terrain = terrain_model(env, s)
    terrain_sys = common.put_model(terrain, env.mjx_hint)
    trunk = body_id(env.mj_model, s.trunk)

    def run(key, on):
        c, rough = sample(key, s, env.mj_model, terrain, env.dt, t_max, weights)
        return jax.lax.cond(rough, lambda: on(terrain_sys, c, trunk),
                            lambda: on(env.sys, flat_part(c), trunk))

    return run
