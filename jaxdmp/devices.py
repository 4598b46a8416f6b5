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

Small loops as one kernel
-------------------------
XLA's CPU runtime runs a compiled program as a sequence of kernels ("thunks"), a few
hundred nanoseconds of dispatch each, and a ``while_loop`` or ``scan`` as its body's
kernels once per iteration. For the small arrays of a vmapped physics step that
dispatch costs more than the arithmetic: MJX's line search (8 iterations of about
twenty small kernels, in every Newton iteration of every physics step) is the
largest case. XLA compiles a loop that touches fewer bytes per iteration than
``xla_cpu_small_while_loop_byte_threshold`` (a backend option, 1024 bytes by default)
into a single kernel that runs the whole loop. :func:`request_small_loop_kernels`
raises that threshold to :data:`SMALL_LOOP_BYTES` through ``XLA_FLAGS``; importing
``jaxdmp`` or ``jaxdmp_envs`` calls it. It changes how loops are executed, not what they
compute. Element-wise operations and reductions give the same bits; a dot inside a
loop that becomes one kernel is computed by XLA's own loop code instead of a library
call and can round differently in the last bits. Loops that call a library routine
(a LAPACK factorization, a YNNPACK dot or sum) stay as they were; inside the robots'
physics step, :mod:`jaxdmp_envs.fused` keeps the small dots and sums out of YNNPACK, so
that the walker's Newton iterations run as one kernel too (the quadruped's call LAPACK
for its 18 x 18 factorizations). Like the device count, it
has an effect only before JAX starts its backends, and none when ``XLA_FLAGS`` already
sets the option (the user's choice wins; set it to 1024 for XLA's default).
"""

from __future__ import annotations

import os
import re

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


SMALL_LOOP_BYTES = 1_000_000  # loops touching fewer bytes per iteration: one kernel
_LOOP_OPTION = "xla_cpu_small_while_loop_byte_threshold"
_EXTRA = re.compile(r"--xla_backend_extra_options=(\S*)")


def _backends_started() -> bool:
    try:
        from jax._src import xla_bridge
    except ImportError:  # pragma: no cover - a JAX without it
        return False
    return bool(xla_bridge.backends_are_initialized())


def request_small_loop_kernels(max_bytes: int = SMALL_LOOP_BYTES) -> bool:
    """Ask XLA's CPU compiler to compile each loop that touches fewer than ``max_bytes``
    bytes per iteration as one kernel (``XLA_FLAGS``, see the module docstring).

    Adds ``xla_cpu_small_while_loop_byte_threshold=max_bytes`` to the backend options
    already in ``XLA_FLAGS``, if any. Returns whether it set it: not when JAX's backends
    have started (it could no longer take effect) or ``XLA_FLAGS`` already names the
    option.
    """
    flags = os.environ.get("XLA_FLAGS", "")
    if _LOOP_OPTION in flags or _backends_started():
        return False
    option = f"{_LOOP_OPTION}={int(max_bytes)}"
    extra = _EXTRA.search(flags)
    if extra:
        joined = f"{extra.group(1)},{option}" if extra.group(1) else option
        flags = f"{flags[:extra.start()]}--xla_backend_extra_options={joined}{flags[extra.end():]}"
    else:
        flags = f"{flags} --xla_backend_extra_options={option}".strip()
    os.environ["XLA_FLAGS"] = flags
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
