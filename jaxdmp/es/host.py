"""Functions whose middle stage runs on the host: JAX, then NumPy, then JAX.

A :class:`Staged` function is ``finish(*args, p, simulate(p))`` with ``p =
plan(*args)``: ``plan`` and ``finish`` are pure JAX (traced, vmapped, jitted) and
``simulate`` is a NumPy function run on the host, for example a physics engine that is
not written in JAX (C MuJoCo's ``mujoco.rollout``). Called as a function, it is an
ordinary JAX function (``jax.pure_callback`` in the middle), so it jits, vmaps and
nests in :func:`jaxdmp.es.generations.generation` like any cost: a vmapped call hands the
whole batch to ``simulate`` at once.

Programs with a host callback cannot be exported or kept in JAX's compilation cache.
:func:`split` gives the same function as two jitted JAX programs around a host call,
which the training command keeps in its program cache (:mod:`jaxdmp.cli.programs`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import numpy as np


@dataclasses.dataclass(frozen=True)
class Staged:
    """``f(*args) = finish(*args, p, simulate(p))`` with ``p = plan(*args)``.

    Attributes
    ----------
    plan : ``plan(*args) -> p``, a pytree of arrays (JAX)
    simulate : ``simulate(p) -> r`` on NumPy pytrees whose leaves carry any leading
        batch axes in front of one call's shapes, and keep them in ``r`` (host code)
    result_shape : ``result_shape(p_shapes) -> r_shapes``, ``jax.ShapeDtypeStruct``
        pytrees of one call (no batch axes)
    finish : ``finish(*args, p, r) -> result`` (JAX)
    """

    plan: Callable
    simulate: Callable
    result_shape: Callable
    finish: Callable

    def __call__(self, *args):
        p = self.plan(*args)
        return self.finish(*args, p, host(self, p))


def shapes(tree) -> Any:
    """The ``jax.ShapeDtypeStruct`` of every leaf of ``tree``."""
    return jax.tree.map(lambda a: jax.ShapeDtypeStruct(np.shape(a), a.dtype), tree)


def host(stage: Staged, p):
    """``stage.simulate(p)`` as a JAX operation (``jax.pure_callback``; under vmap the
    callback receives the whole batch)."""
    out = stage.result_shape(shapes(p))

    def call(q):
        return stage.simulate(jax.tree.map(np.asarray, q))

    return jax.pure_callback(call, out, p, vmap_method="broadcast_all")


def split(stage: Staged, jit: Callable | None = None) -> Callable:
    """A callable equal to ``jax.jit(stage)`` that runs ``plan`` and ``finish`` as two
    programs made by ``jit(fn, part)``, part "plan" or "finish" (default ``jax.jit(fn)``;
    the training command passes the program cache's), and ``simulate`` on the host
    between them, without a callback."""
    jit = jit or (lambda fn, part: jax.jit(fn))
    plan = jit(stage.plan, "plan")
    finish = jit(stage.finish, "finish")

    def call(*args):
        p = plan(*args)
        return finish(*args, p, stage.simulate(jax.device_get(p)))

    call.plan, call.finish = plan, finish
    return call
