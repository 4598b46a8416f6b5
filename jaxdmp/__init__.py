"""jaxdmp: Dynamic Movement Primitives in JAX.

Pure functions over small parameter pytrees, jitted and batched:

>>> import jaxdmp, jax.numpy as jnp
>>> dmp = jaxdmp.DiscreteDMP(n_basis=20, formulation="pastor2009")
>>> t = jnp.linspace(0.0, 1.0, 200)
>>> y = jnp.stack([jnp.sin(jnp.pi * t), t**2], axis=-1)        # (200, 2)
>>> params = jaxdmp.fit(dmp, t, y)                              # DiscreteParams
>>> traj = jaxdmp.rollout(dmp, params, n_steps=1000, dt=1e-3)   # traj.y: (1001, 2)

Cartesian poses (a position and a unit quaternion) have :class:`CartesianDMP` and
:mod:`jaxdmp.cartesian`'s ``fit``, ``rollout`` and ``step``. Any of them is trained with
CMA-ES on a task (:func:`jaxdmp.train`, imported on first use so that ``import jaxdmp``
does not load the optimizer).

Importing it changes nothing in the process. :func:`accelerate_cpu`, called before
JAX's first computation, enables the CPU speed-ups for vmapped physics
(:mod:`jaxdmp.cpu.speedups`); :func:`request_cpu_devices` asks for one CPU device per
core.
"""

from jaxdmp.cartesian import (
    CartesianDMP,
    CartesianParams,
    PoseState,
    PoseTrajectory,
    cartesian_params,
)
from jaxdmp.cpu import accelerate_cpu, request_cpu_devices, shard_batch
from jaxdmp.dmp import (
    DMP,
    DiscreteDMP,
    DiscreteParams,
    DMPState,
    RhythmicDMP,
    RhythmicParams,
    discrete_params,
    forcing,
    initial_state,
    rhythmic_params,
)
from jaxdmp.fit import finite_difference, fit, resample
from jaxdmp.integrate import Trajectory, rollout, step

__all__ = [
    "accelerate_cpu",
    "CartesianDMP",
    "CartesianParams",
    "DMP",
    "DMPState",
    "DiscreteDMP",
    "DiscreteParams",
    "RhythmicDMP",
    "RhythmicParams",
    "Trajectory",
    "discrete_params",
    "PoseState",
    "PoseTrajectory",
    "cartesian_params",
    "finite_difference",
    "fit",
    "forcing",
    "initial_state",
    "resample",
    "request_cpu_devices",
    "rhythmic_params",
    "rollout",
    "shard_batch",
    "step",
    "train",
]


def __getattr__(name: str):
    if name == "train":
        from jaxdmp.training import train

        return train
    raise AttributeError(f"module 'jaxdmp' has no attribute {name!r}")

__version__ = "0.1.0"
