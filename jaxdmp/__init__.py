"""jaxdmp: Dynamic Movement Primitives in JAX.

Pure functions over small parameter pytrees, jitted and batched:

>>> import jaxdmp, jax.numpy as jnp
>>> dmp = jaxdmp.DiscreteDMP(n_basis=20, formulation="pastor2009")
>>> t = jnp.linspace(0.0, 1.0, 200)
>>> y = jnp.stack([jnp.sin(jnp.pi * t), t**2], axis=-1)        # (200, 2)
>>> params = jaxdmp.fit(dmp, t, y)                              # DiscreteParams
>>> traj = jaxdmp.rollout(dmp, params, n_steps=1000, dt=1e-3)   # traj.y: (1001, 2)

The packages, from the bottom up (each imports only those above it in this list):

- :mod:`jaxdmp.dmp`: the DMP core (formulations, fitting, integration, couplings,
  Cartesian poses, final velocities);
- :mod:`jaxdmp.cpu`: one device per core, and the opt-in CPU speed-ups;
- :mod:`jaxdmp.es`: evolution strategies, one generation, how a population is evaluated;
- :mod:`jaxdmp.training`: the task protocol, the training loop, checkpoints;
- :mod:`jaxdmp.tasks`: the task registry and the library's own tasks;
- :mod:`jaxdmp.cli`: the training command ``jaxdmp-train``.

Importing it changes nothing in the process. :func:`accelerate_cpu`, called before
JAX's first computation, enables the CPU speed-ups for vmapped physics
(:mod:`jaxdmp.cpu.speedups`); :func:`request_cpu_devices` asks for one CPU device per
core.
"""

from jaxdmp.cpu import accelerate_cpu, request_cpu_devices, shard_batch
from jaxdmp.dmp import (
    DMP,
    CartesianDMP,
    CartesianParams,
    DiscreteDMP,
    DiscreteParams,
    DMPState,
    PoseState,
    PoseTrajectory,
    RhythmicDMP,
    RhythmicParams,
    Trajectory,
    cartesian,
    cartesian_params,
    coupling,
    discrete_params,
    final_velocity,
    finite_difference,
    fit,
    forcing,
    initial_state,
    resample,
    rhythmic_params,
    rollout,
    step,
)
from jaxdmp.training import Task, TrainResult, minimize, train

__all__ = [
    "CartesianDMP",
    "CartesianParams",
    "DMP",
    "DMPState",
    "DiscreteDMP",
    "DiscreteParams",
    "PoseState",
    "PoseTrajectory",
    "RhythmicDMP",
    "RhythmicParams",
    "Task",
    "TrainResult",
    "Trajectory",
    "accelerate_cpu",
    "cartesian",
    "cartesian_params",
    "coupling",
    "discrete_params",
    "final_velocity",
    "finite_difference",
    "fit",
    "forcing",
    "initial_state",
    "minimize",
    "request_cpu_devices",
    "resample",
    "rhythmic_params",
    "rollout",
    "shard_batch",
    "step",
    "train",
]

__version__ = "0.1.0"
