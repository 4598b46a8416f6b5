"""The learned gait as a controller: :class:`GaitController` steps a run's DMP at the
robot's control rate and returns named joint targets, what a real robot's servos take.

    ctrl = GaitController.load("runs/dog-seed0")
    state = ctrl.reset()
    for _ in range(1000):
        state, targets = ctrl.step(state)           # {joint name: rad}, every ctrl.dt s

``step(state, phase=phi)`` runs from a measured phase instead of its own: the gait's
canonical phase is set to ``phi`` (rad) before the step, as a phase reset on a
touchdown does. A run also writes ``gait.csv``, the episode's targets at the control
rate (:func:`jaxdmp_envs.task.write_csv`), which C MuJoCo replays to the run's
metrics.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxdmp_envs import legged
from jaxdmp_envs.robot import Robot
from jaxdmp_envs.task import DOG_XML, read_csv, write_csv  # noqa: F401  (the files)

import jaxdmp
from jaxdmp.dmp.systems import DMPState


class GaitController(NamedTuple):
    """A learned gait, stepped one control period at a time.

    Attributes
    ----------
    robot : the robot's description
    gait : how the weights become the servo targets
    weights : (*gait.weight_shape) the run's reported DMP weights
    dt : s, the control period (the training's)
    """

    robot: Robot
    gait: legged.LegGait
    weights: np.ndarray
    dt: float

    @property
    def joints(self) -> tuple[str, ...]:
        """The actuated joints' names, in the order of the targets."""
        return self.robot.joints

    @classmethod
    def load(cls, run_dir: str | Path) -> GaitController:
        """The controller of a ``jaxdmp-train`` run on a legged robot from its file
        (``--robot PATH`` or ``--env dog``): its ``result.json`` and
        ``best_params.npz``."""
        run_dir = Path(run_dir)
        r = json.loads((run_dir / "result.json").read_text())
        if r.get("robot"):
            robot = Robot.from_record(r)
        elif r["env"] == "dog":
            robot = Robot.from_mjcf(DOG_XML)
        else:
            raise ValueError(f"{run_dir} is a run of --env {r['env']}; a controller loads "
                             "the runs of robots from their files (--robot, --env dog)")
        env = legged.LeggedEnv(robot)
        g = legged.leg_gait(env)
        with np.load(run_dir / "best_params.npz") as saved:  # one array: "params"
            w = np.asarray(saved["params"], np.float32)
        return cls(robot, g, w.reshape(g.weight_shape), env.dt)

    def reset(self) -> DMPState:
        """The DMP's state at the start of an episode (one cycle run from g, onto the
        limit cycle, as in training)."""
        return _reset(self.gait, jnp.asarray(self.weights), self.dt)

    def targets(self, state: DMPState) -> dict[str, float]:
        """The joint targets (rad) of ``state``, by joint name."""
        q = np.asarray(self.gait.joint_targets(state.y))
        return dict(zip(self.joints, q.tolist(), strict=True))

    def step(self, state: DMPState, phase: float | None = None
             ) -> tuple[DMPState, dict[str, float]]:
        """One control period: the next state and its joint targets by name. ``phase``
        (rad), when given, replaces the state's canonical phase first."""
        if phase is not None:
            state = state._replace(phase=jnp.asarray(phase, state.phase.dtype))
        state = _step(self.gait, jnp.asarray(self.weights), state, self.dt)
        return state, self.targets(state)

    def run(self, n_steps: int) -> np.ndarray:
        """The open-loop targets (n_steps + 1, nu), rad: the training episode's, bit for
        bit (the same rollout). :meth:`step` integrates one step at a time, which rounds
        differently: within 2e-5 rad of these over 10 s in float32."""
        return np.asarray(_run(self.gait, jnp.asarray(self.weights), self.dt, n_steps))


@functools.partial(jax.jit, static_argnames=("g", "dt"))
def _reset(g: legged.LegGait, w, dt: float) -> DMPState:
    params = g.params(w)
    s0 = jaxdmp.initial_state(legged.DMP, params)
    return jax.lax.fori_loop(0, g.warm_steps(dt), lambda _, s: jaxdmp.step(
        legged.DMP, params, s, dt, method="rk4"), s0)


@functools.partial(jax.jit, static_argnames=("g", "dt"))
def _step(g: legged.LegGait, w, state: DMPState, dt: float) -> DMPState:
    return jaxdmp.step(legged.DMP, g.params(w), state, dt, method="rk4")


@functools.partial(jax.jit, static_argnames=("g", "dt", "n_steps"))
def _run(g: legged.LegGait, w, dt: float, n_steps: int) -> jax.Array:
    return g.targets(w, n_steps, dt)
