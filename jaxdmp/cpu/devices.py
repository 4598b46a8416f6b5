"""Using every core: one XLA CPU device per core, and batches split over devices.

XLA runs a jitted rollout's scan on one thread per device, so on a multi-core CPU a
large batch is fastest split into one shard per core. Ask XLA for the devices before
JAX starts its backends (before the first computation), then place the batch::

    import jaxdmp
    jaxdmp.request_cpu_devices()          # one CPU device per core
    params = jaxdmp.shard_batch(params)   # leading batch axis over all devices
    traj = jaxdmp.rollout(dmp, params, n_steps=1000, dt=1e-3)  # runs on every core

``jax.jit`` propagates the placement: the rollout's outputs come back split the same
way, and nothing else in the call changes.
"""

from __future__ import annotations

import os

import jax
import numpy as np
from jax.sharding import NamedSharding, PartitionSpec


def cpu_cores() -> int:
    """The cores this process may run on."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def request_cpu_devices(n: int | None = None) -> bool:
    """Ask XLA for ``n`` CPU devices (default: one per core) through ``XLA_FLAGS``.

    Has an effect only before JAX starts its backends, and none when ``XLA_FLAGS``
    already sets a device count (the user's choice wins). Returns whether it set one.
    """
    flags = os.environ.get("XLA_FLAGS", "")
    n = cpu_cores() if n is None else int(n)
    if "xla_force_host_platform_device_count" in flags or n <= 1:
        return False
    os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={n}".strip()
    return True


def shard_batch(tree, devices=None):
    """Place a pytree's leading batch axis split over ``devices`` (default: all).

    Leaves whose leading axis is the batch (the largest leading size among the
    leaves with at least one axis) and divides evenly are split; the others (a shared
    tau, a batch that does not divide) are replicated on every device.
    """
    devices = list(jax.devices() if devices is None else devices)
    mesh = jax.sharding.Mesh(np.array(devices), ("batch",))
    leaves = jax.tree.leaves(tree)
    batch = max((np.shape(x)[0] for x in leaves if np.ndim(x) >= 1), default=0)

    def place(x):
        split = np.ndim(x) >= 1 and np.shape(x)[0] == batch and batch % len(devices) == 0
        spec = PartitionSpec("batch") if split else PartitionSpec()
        return jax.device_put(x, NamedSharding(mesh, spec))

    return jax.tree.map(place, tree)
