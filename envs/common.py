"""Shared pieces of the MJX environments: model loading with tuned solver settings,
DMP-driven episodes, gait metrics (falls, touchdowns, steps) and outputs.

An *episode* here is open loop: the DMP gives joint targets for every control step in
advance, ``run_episode`` steps a Brax environment through them in one ``lax.scan``,
and the gait metrics are computed afterwards from the recorded trajectory. The
functions are pure and vmap over a population of target sequences.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

ASSETS = Path(__file__).resolve().parent / "assets"

# MJX's fast settings on the CPU (see the README's performance section): one Newton
# iteration with four line-search steps; Euler damping off (our joints have no passive
# damping, so this changes nothing but the cost of the step).
TUNED_OPTIONS = {"iterations": 4, "ls_iterations": 8}


def load_mj_model(xml: str | Path, tuned: bool = True) -> mujoco.MjModel:
    """Load an MJCF file; ``tuned=False`` keeps MuJoCo's default solver settings
    (the reference that the tuned model is tested against)."""
    model = mujoco.MjModel.from_xml_path(str(xml))
    if tuned:
        tune(model)
    return model


def tune(model: mujoco.MjModel) -> mujoco.MjModel:
    """Apply :data:`TUNED_OPTIONS` in place (Newton solver, eulerdamp off)."""
    model.opt.solver = mujoco.mjtSolver.mjSOL_NEWTON
    model.opt.iterations = TUNED_OPTIONS["iterations"]
    model.opt.ls_iterations = TUNED_OPTIONS["ls_iterations"]
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_EULERDAMP
    return model


class EpisodeRecord(NamedTuple):
    """What an episode records at each of its ``n + 1`` control instants (t = 0 first).

    Attributes
    ----------
    qpos : (..., n + 1, nq) generalized positions
    foot_x : (..., n + 1, n_feet) horizontal position of each foot's contact point, m
    foot_h : (..., n + 1, n_feet) height of each foot's lowest point above the floor, m
    fallen : (..., n + 1) bool, the fall condition holds (or the state is not finite)
    finite : (..., n + 1) bool, the physics state is finite
    com_h : (..., n + 1) height of the robot's centre of mass (the subtree of body 1,
        the root body), m
    """

    qpos: jax.Array
    foot_x: jax.Array
    foot_h: jax.Array
    fallen: jax.Array
    finite: jax.Array
    com_h: jax.Array


def run_episode(env, state, actions: jax.Array, observe) -> EpisodeRecord:
    """Step ``env`` from ``state`` through ``actions`` (n, action_size) in a scan.

    ``observe(pipeline_state) -> (foot_x, foot_h, fallen)`` reads one instant. The whole
    episode always runs ``n`` steps (so that it vmaps); what happens after a fall is
    ignored by :func:`gait_metrics`.
    """

    def record(ps):
        foot_x, foot_h, fallen = observe(ps)
        finite = jnp.all(jnp.isfinite(ps.qpos)) & jnp.all(jnp.isfinite(ps.qvel))
        return EpisodeRecord(ps.qpos, foot_x, foot_h, fallen | ~finite, finite,
                             ps.subtree_com[1, 2])

    def body(s, a):
        s = env.step(s, a)
        return s, record(s.pipeline_state)

    _, rec = jax.lax.scan(body, state, actions)
    first = record(state.pipeline_state)
    return jax.tree.map(lambda a, b: jnp.concatenate([a[None], b]), first, rec)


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

def render_video(mj_model: mujoco.MjModel, qpos: np.ndarray, dt: float, path: str | Path,
                 fps: int = 30, size=(480, 640), camera: str = "side") -> str:
    """Render ``qpos`` (n, nq), sampled every ``dt`` s, to a GIF or MP4 at ``fps``.

    Needs an offscreen OpenGL context: set ``MUJOCO_GL=egl`` (Mesa's EGL works without a
    GPU) or ``osmesa``. Returns the path written.
    """
    import imageio.v2 as imageio

    data = mujoco.MjData(mj_model)
    stride = max(1, round(1.0 / (fps * dt)))
    frames = []
    with mujoco.Renderer(mj_model, *size) as renderer:
        for q in np.asarray(qpos)[::stride]:
            data.qpos[:] = q
            mujoco.mj_forward(mj_model, data)
            renderer.update_scene(data, camera=camera)
            frames.append(renderer.render())
    path = str(path)
    if path.endswith(".gif"):
        imageio.mimsave(path, frames, duration=1000.0 / fps, loop=0)
    else:
        imageio.mimsave(path, frames, fps=fps)
    return path
