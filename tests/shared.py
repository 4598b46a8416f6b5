"""Compiled episodes that several test files run.

Each is built once per process (``functools.cache``). Because the function and its
inputs' shapes are the same whichever file asks, its program is also the same, so JAX's
persistent compilation cache (tests/conftest.py) compiles it once per test session, on
whichever worker asks first.
"""

import functools

import jax
from jaxdmp_envs import common, walker

SHORT = walker.GaitConfig(t_max=1.0)  # 100 control steps: quick compiles


@functools.cache
def walker_env() -> walker.Walker:
    return walker.Walker()


@functools.cache
def walker_physics():
    """``run(q) -> Episode`` (qpos and sensors at each control instant): the walker from
    the pose ``q[0]`` at rest, its servos tracking the targets ``q[1:]`` (rad), as
    :func:`jaxdmp_envs.walker.episode` runs a gait's targets; ``q`` is
    (SHORT.n_steps + 1, 4)."""
    env = walker_env()

    def run(q):
        return common.run_episode(env, env.reset_to(q[0]), env.action_from_targets(q[1:]))

    return jax.jit(run)


def walker_short_episode(w, gait: walker.Gait = walker.DEFAULT_GAIT):
    """(EpisodeRecord, targets): :func:`jaxdmp_envs.walker.episode` of the weights ``w``
    over :data:`SHORT`, through :func:`walker_physics`."""
    q = _targets(gait)(w)
    return _record()(walker_physics()(q)), q


@functools.cache
def _targets(gait: walker.Gait):
    return jax.jit(lambda w: walker.gait_targets(w, SHORT.n_steps, SHORT.dt, gait))


@functools.cache
def _record():
    return jax.jit(walker_env().record)
