"""The native physics backend: a population's episodes in C MuJoCo's ``mujoco.rollout``.

The DMP targets of every candidate come from JAX (batched, jitted); the physics runs
in C MuJoCo (float64) on a thread pool that lives as long as the :class:`Native`
object (one per training run, one thread per core); the metrics and costs are the same
JAX functions the MJX path uses, fed the same :class:`jaxdmp_envs.common.Episode`
(qpos and the MJCF sensors at every control instant). :func:`staged` puts the three
together as a :class:`jaxdmp.es.host.Staged` function.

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

from jaxdmp.es.host import Staged

PHYSICS = ("mjx", "native")
SEGMENT = 50  # control instants (0.5 s at 100 Hz) per rollout call with Native(segment=SEGMENT)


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

    ``segment=None`` (the default) runs every episode to its end in one call: the
    physics of one continuous C MuJoCo simulation, bit for bit that of a loop of
    ``mj_step`` calls from the same state. ``segment=k`` runs the episodes ``k``
    control instants at a time (:data:`SEGMENT`: 0.5 s) and goes on only with those
    still standing (``env.fallen`` and ``ok``); a fallen one's record holds, from the end
    of the segment in which it fell, the state there (the metrics end at the first
    fall). That saves the physics of the fallen episodes, but each restart begins the
    constraint solver without its warm start (``mujoco.rollout`` does not return
    it), so a standing episode's states move at the solver's tolerance
    from the continuous simulation's, and in chaotic contacts that grows: in training,
    CMA-ES then takes other paths than with whole episodes. Training runs whole
    episodes.
    """

    def __init__(self, env: GaitEnv, nthread: int | None = None,
                 segment: int | None = None):
        self.model = env.mj_model
        self.fallen = env.fallen
        self.segment = segment
        self.n_frames = env.n_frames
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
        """The rollout's output arrays (b, nstep, ...), views of arrays kept from call to
        call (a population's fresh pages cost more than the copy out of them)."""
        if self._out is None or self._out[0].shape[0] < b or self._out[0].shape[1] != nstep:
            self._out = (np.empty((b, nstep, self._nstate)),
                         np.empty((b, nstep, self.model.nsensordata)))
        return self._out[0][:b], self._out[1][:b]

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

    def full(self, p: Plan) -> Episode:
        """:meth:`__call__` with every episode run to its end (``segment=None``)."""
        return self(p, segment=None)

    def __call__(self, p: Plan, segment: int | None | str = "default") -> Episode:
        segment = self.segment if segment == "default" else segment
        m = self.model
        targets = np.asarray(p.targets, np.float64)
        lead, (n1, nu) = targets.shape[:-2], targets.shape[-2:]
        targets = targets.reshape(-1, n1, nu)
        b = targets.shape[0]
        state = np.tile(self._state0, (b, 1))
        state[:, self._qpos] = np.asarray(p.qpos0, np.float64).reshape(b, m.nq)
        state[:, self._qvel] = np.asarray(p.qvel0, np.float64).reshape(b, m.nv)
        qpos = np.empty((b, n1, m.nq))
        sens = np.empty((b, n1, m.nsensordata))
        ok = np.ones((b, n1), bool)
        qpos[:, 0] = state[:, self._qpos]
        running = np.arange(b)  # the episodes still standing
        seg = n1 - 1 if segment is None else segment
        for k0 in range(0, n1 - 1, seg):
            k1 = min(k0 + seg, n1 - 1)  # this segment ends at instant k1
            q, s_, o = self._rollout(state[running], targets[running, k0 + 1:k1 + 1])
            if k0 == 0:
                sens[running, 0] = s_[:, 0]
            qpos[running, k0 + 1:k1 + 1] = q[:, 1:]
            sens[running, k0 + 1:k1 + 1] = s_[:, 1:]
            ok[running, k0 + 1:k1 + 1] = o & ok[running, k0:k0 + 1]
            state[running] = self._last_state
            if segment is None:
                break
            down = ~ok[running, k1] | (self.fallen(qpos[running, k1], sens[running, k1]) > 0)
            for i in running[down]:  # hold the record at the fall instant: metrics end there
                qpos[i, k1 + 1:], sens[i, k1 + 1:], ok[i, k1 + 1:] = qpos[i, k1], sens[i, k1], ok[i, k1]
            running = running[~down]
            if running.size == 0:
                break
        return Episode(qpos.astype(np.float32).reshape(lead + (n1, m.nq)),
                       sens.astype(np.float32).reshape(lead + (n1, m.nsensordata)),
                       ok.reshape(lead + (n1,)))

    def _rollout(self, state0: np.ndarray, targets: np.ndarray):
        """``targets`` (b, k, nu) from ``state0`` (b, nstate), each held ``n_frames``
        steps: (qpos (b, k + 1, nq), sensors (b, k + 1, ns), ok (b, k)) at the k + 1
        instants from the start; the final states go to ``self._last_state``."""
        m = self.model
        b = state0.shape[0]
        ctrl = np.repeat(targets, self.n_frames, axis=1)  # (b, k * n_frames, nu)
        nstep = ctrl.shape[1]
        with self._lock:
            state, sensordata = self._buffers(b, nstep)
            self._pool.rollout(m, self._datas, state0, ctrl, state=state,
                               sensordata=sensordata)
        # instant j >= 1 ends physics step j * n_frames; instant 0 is the initial state,
        # whose sensors the first step computed
        last = np.arange(self.n_frames - 1, nstep, self.n_frames)
        qpos = np.concatenate([state0[:, None, self._qpos], state[:, last, self._qpos]], 1)
        sens = np.concatenate([sensordata[:, :1], sensordata[:, last]], 1)
        # a reset restarts the clock: the time must be the steps taken, to rounding
        expected = state0[:, :1] + (1 + last) * m.opt.timestep
        ok = np.abs(state[:, last, 0] - expected) < 0.5 * m.opt.timestep
        ok &= np.all(np.isfinite(qpos[:, 1:]), -1) & np.all(np.isfinite(sens[:, 1:]), -1)
        self._last_state = state[:, -1].copy()
        return qpos, sens, np.cumprod(ok, 1).astype(bool)


def staged(native: Native, plan_fn: Callable, finish: Callable) -> Staged:
    """A :class:`jaxdmp.es.host.Staged` function over ``native``'s episodes:
    ``plan_fn(*args) -> Plan`` (any leading axes) and ``finish(*args, plan, episode)``."""
    return Staged(plan=plan_fn, simulate=native, result_shape=native.episode_shape,
                  finish=finish)


def staged_full(native: Native, plan_fn: Callable, finish: Callable) -> Staged:
    """:func:`staged` with every episode run to its end (:meth:`Native.full`)."""
    return Staged(plan=plan_fn, simulate=native.full, result_shape=native.episode_shape,
                  finish=finish)
