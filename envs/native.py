"""The native physics backend: a population's episodes in C MuJoCo's ``mujoco.rollout``.

The DMP targets of every candidate come from JAX (batched, jitted); the physics runs
in C MuJoCo (float64) on a thread pool that lives as long as the :class:`Native`
object (one per training run, one thread per core); the metrics and costs are the same
JAX functions the MJX path uses, fed the same :class:`jaxdmp_envs.common.Episode`
(qpos and the MJCF sensors at every control instant). :func:`staged` puts the three
together as a :class:`jaxdmp.staged.Staged` function.

Open loop only: the targets are fixed before an episode starts.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import mujoco.rollout
import numpy as np
from jaxdmp_envs.common import Episode, GaitEnv

from jaxdmp.staged import Staged

PHYSICS = ("mjx", "native")


def check_physics(physics: str) -> None:
    if physics not in PHYSICS:
        raise ValueError(f"physics must be one of {PHYSICS}; got {physics!r}")


class Plan(NamedTuple):
    """One episode's inputs (any leading batch axes in front).

    qpos0 : (..., nq) initial generalized positions
    qvel0 : (..., nv) initial generalized velocities
    targets : (..., n + 1, nu) servo targets at the control instants, rad; ``targets[k]``
        is applied from instant k - 1 to k (``targets[0]`` is the reset pose's)
    """

    qpos0: jax.Array
    qvel0: jax.Array
    targets: jax.Array


def plan(env: GaitEnv, targets: jax.Array, root_vx: jax.Array | float = 0.0) -> Plan:
    """The :class:`Plan` of the episode that ``env.reset_to(targets[0], root_vx)`` and
    then the targets would run on MJX (JAX, one episode)."""
    return Plan(env.initial_qpos(targets[0]), env.initial_qvel(root_vx), targets)


class Native:
    """C MuJoCo episodes of ``env``'s model (the same tuned ``MjModel`` as MJX's), on
    a persistent pool of ``nthread`` threads (default: one per core).

    Calling it on a NumPy :class:`Plan` (leading batch axes allowed) returns the
    :class:`Episode` float32, the same instants as :func:`jaxdmp_envs.common.run_episode`
    records: each target is held for ``env``'s ``n_frames`` physics steps, and the
    sensors of an instant are those of the last step's forward pass. C MuJoCo resets a
    simulation that goes unstable (bad accelerations); the episode's ``ok`` is False
    from there on, as MJX's is for a non-finite state.
    """

    def __init__(self, env: GaitEnv, nthread: int | None = None):
        self.model = env.mj_model
        self.n_frames = env._n_frames
        self.nthread = (os.cpu_count() or 1) if nthread is None else nthread
        self._pool = mujoco.rollout.Rollout(nthread=self.nthread)
        self._datas = [mujoco.MjData(self.model) for _ in range(max(1, self.nthread))]
        self._lock = threading.Lock()  # one rollout at a time on the pool
        self._out = None
        m = self.model
        self._spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self._nstate = mujoco.mj_stateSize(m, self._spec)
        d = mujoco.MjData(m)
        self._state0 = np.zeros(self._nstate)
        mujoco.mj_getState(m, d, self._state0, self._spec)  # time, qpos, qvel, then the rest
        self._qpos = slice(1, 1 + m.nq)
        self._qvel = slice(1 + m.nq, 1 + m.nq + m.nv)

    def _buffers(self, b: int, nstep: int) -> tuple[np.ndarray, np.ndarray]:
        """The rollout's output arrays, kept from the last call of the same size (a
        population's 100 MB of fresh pages cost more than the copy out of them)."""
        if self._out is None or self._out[0].shape[:2] != (b, nstep):
            self._out = (np.empty((b, nstep, self._nstate)),
                         np.empty((b, nstep, self.model.nsensordata)))
        return self._out

    def close(self) -> None:
        """Stop the thread pool (also done when the object is garbage collected)."""
        self._pool.close()

    def episode_shape(self, p: Plan) -> Episode:
        """The :class:`Episode` shapes for a :class:`Plan` of shapes ``p``."""
        lead = p.targets.shape[:-1]  # (..., n + 1)
        f32 = jnp.float32
        return Episode(jax.ShapeDtypeStruct(lead + (self.model.nq,), f32),
                       jax.ShapeDtypeStruct(lead + (self.model.nsensordata,), f32),
                       jax.ShapeDtypeStruct(lead, jnp.bool_))

    def __call__(self, p: Plan) -> Episode:
        m = self.model
        targets = np.asarray(p.targets, np.float64)
        lead, (n1, nu) = targets.shape[:-2], targets.shape[-2:]
        targets = targets.reshape(-1, n1, nu)
        b = targets.shape[0]
        state0 = np.tile(self._state0, (b, 1))
        state0[:, self._qpos] = np.asarray(p.qpos0, np.float64).reshape(b, m.nq)
        state0[:, self._qvel] = np.asarray(p.qvel0, np.float64).reshape(b, m.nv)
        ctrl = np.repeat(targets[:, 1:], self.n_frames, axis=1)  # (b, n * n_frames, nu)
        nstep = ctrl.shape[1]
        with self._lock:
            state, sensordata = self._buffers(b, nstep)
            self._pool.rollout(m, self._datas, state0, ctrl, state=state,
                               sensordata=sensordata)
        # instant k >= 1 ends physics step k * n_frames; instant 0 is the initial state,
        # whose sensors the first step computed
        last = np.arange(self.n_frames - 1, nstep, self.n_frames)
        qpos = np.concatenate([state0[:, None, self._qpos], state[:, last, self._qpos]], 1)
        sens = np.concatenate([sensordata[:, :1], sensordata[:, last]], 1)
        # a reset restarts the clock: the time must be the steps taken, to rounding
        time = state[:, last, 0]
        expected = (1 + last) * m.opt.timestep
        ok = np.abs(time - expected) < 0.5 * m.opt.timestep
        ok &= np.all(np.isfinite(qpos[:, 1:]), -1) & np.all(np.isfinite(sens[:, 1:]), -1)
        ok = np.concatenate([np.ones((b, 1), bool), np.cumprod(ok, 1).astype(bool)], 1)
        return Episode(qpos.astype(np.float32).reshape(lead + (n1, m.nq)),
                       sens.astype(np.float32).reshape(lead + (n1, m.nsensordata)),
                       ok.reshape(lead + (n1,)))


def staged(native: Native, plan_fn: Callable, finish: Callable) -> Staged:
    """A :class:`jaxdmp.staged.Staged` function over ``native``'s episodes:
    ``plan_fn(*args) -> Plan`` (any leading axes) and ``finish(*args, plan, episode)``."""
    return Staged(plan=plan_fn, simulate=native, result_shape=native.episode_shape,
                  finish=finish)
