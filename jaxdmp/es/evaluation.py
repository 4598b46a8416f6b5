"""How a population is evaluated: a task's functions of one candidate, vmapped over the
population in one call, in chunks, split over devices, or with a middle stage on the
host (C MuJoCo's rollout).

An :class:`Evaluator` says how one function of a candidate runs: whether it takes the
generation's key (common random numbers: every candidate of a generation sees the same
draw), in vmapped chunks of how many candidates, and, where its middle runs on the
host, its :class:`jaxdmp.es.host.Staged` form. :func:`evaluate` and the training loop
read those declarations; they never inspect a function's type.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from jaxdmp.es.host import Staged


@dataclasses.dataclass(frozen=True)
class Evaluator:
    """A function of one candidate and how it is evaluated over a population.

    Attributes
    ----------
    fn : ``fn(x)``, or ``fn(x, key)`` when ``keyed``: pure JAX (vmapped, jitted); for a
        function with a host stage, that stage called as a function (a callback in the
        middle)
    keyed : whether ``fn`` takes a key: every candidate of a generation is evaluated
        with the same one (common random numbers), a new one each generation
    batch_size : evaluate the population in vmapped chunks of this many candidates
        (``lax.map``); physics episodes run faster in chunks that fit the CPU's caches
        than as one vmap of a large population (the benchmarks page has the walker's
        figures). None: one vmap
    host : the :class:`jaxdmp.es.host.Staged` form of ``fn``, whose middle stage runs
        on the host (plan, simulate, finish), or None for a function that is JAX
        throughout
    """

    fn: Callable
    keyed: bool = False
    batch_size: int | None = None
    host: Staged | None = None

    def __call__(self, *args):
        return self.fn(*args)

    @staticmethod
    def of(fn) -> Evaluator:
        """``fn`` as an Evaluator: itself if it is one, else a plain function of ``x``."""
        return fn if isinstance(fn, Evaluator) else Evaluator(fn)


def stochastic(fn: Callable, batch_size: int | None = None) -> Evaluator:
    """``fn(x, key)`` as a keyed :class:`Evaluator`, in chunks of ``batch_size``."""
    return Evaluator(fn, keyed=True, batch_size=batch_size)


def staged(stage: Staged, keyed: bool = False, batch_size: int | None = None) -> Evaluator:
    """A :class:`jaxdmp.es.host.Staged` function as an :class:`Evaluator` whose middle
    stage runs on the host (``stage.plan`` takes the key too when ``keyed``)."""
    return Evaluator(stage, keyed=keyed, batch_size=batch_size, host=stage)

class Episodes(NamedTuple):
    """A task's cost and criterion metrics as one episode function under conditions, so
    that a criterion check's episodes can run in the same vmapped batch as a
    generation's (:func:`generation_checked`).

    Attributes
    ----------
    run : ``run(x, c) -> (cost, metrics)``: one episode of candidate ``x`` (a pytree
        like ``x0``) under condition ``c`` (a pytree of arrays, a start velocity say);
        a scalar cost and a dict of scalar metrics
    drawn : ``drawn(key) -> c``, the condition every episode of a generation shares
        (common random numbers, as a keyed :class:`Evaluator`)
    checked : the conditions of the criterion's episodes, a pytree with a leading
        (k,) axis
    summary : ``summary(costs (k,), metrics) -> dict``, the task's metrics from the
        criterion's episodes (``metrics``: each entry with the leading (k,) axis)
    batch_size : evaluate in vmapped chunks of this many episodes (as
        :class:`Evaluator`)
    """

    run: Callable
    drawn: Callable
    checked: Any
    summary: Callable
    batch_size: int | None = None

    def episode(self) -> Callable:
        """``run`` as one jitted function, which the programs that batch it call: JAX
        traces it once for one episode's shapes (in each sharding context) and every
        program reuses that trace, however it batches the episodes. Tracing an MJX
        episode takes seconds, so the generation, the criterion check and the
        generation with the check in its batch share one trace instead of making one
        each; the compiled programs compute the same numbers as with ``run`` traced in
        each."""
        return jax.jit(self.run)

    def cost(self) -> Evaluator:
        """The generation's cost: ``run(x, drawn(key))``'s cost."""
        run = self.episode()
        return stochastic(lambda x, key: run(x, self.drawn(key))[0], self.batch_size)

    def metrics(self, x) -> dict:
        """The task's metrics of ``x``: its episodes under every checked condition."""
        return self.summary(*jax.vmap(self.episode(), in_axes=(None, 0))(x, self.checked))

POP_AXIS = "pop"

def population_mesh(devices=None) -> Mesh:
    """A 1-D mesh (axis ``"pop"``) over ``devices`` (default: every device of every
    process) along which :func:`evaluate` splits a population."""
    devices = jax.devices() if devices is None else list(devices)
    return Mesh(np.asarray(devices), (POP_AXIS,))

def replicate(tree, mesh: Mesh):
    """Host-local arrays (the same values in every process) -> global arrays replicated
    over ``mesh``: what a jitted generation takes when the mesh spans several
    processes (``jax.distributed``)."""
    sharding = NamedSharding(mesh, P())

    def put(x):
        x = np.asarray(x)
        return jax.make_array_from_callback(x.shape, sharding, lambda idx: x[idx])

    return jax.tree.map(put, tree)

def local(tree):
    """Arrays (replicated global ones too) -> numpy, from this process's first shard."""
    return jax.tree.map(lambda x: np.asarray(x.addressable_data(0))
                        if isinstance(x, jax.Array) else x, tree)

def _evaluate_local(cost: Evaluator, population, key) -> jax.Array:
    def one(x):
        return cost.fn(x, key) if cost.keyed else cost.fn(x)

    if cost.batch_size is not None:
        return jax.lax.map(one, population, batch_size=cost.batch_size)
    return jax.vmap(one)(population)

def _over_mesh(local: Callable, batch, rest: tuple, mesh: Mesh | None):
    """``local(batch, *rest)`` with ``batch``'s leading axis split over ``mesh`` (padded
    with copies of its first entries, whose results are dropped); ``rest`` replicated."""
    if mesh is None or mesh.size == 1:
        return local(batch, *rest)
    n = jax.tree.leaves(batch)[0].shape[0]
    pad = (-n) % mesh.size
    if pad:
        batch = jax.tree.map(lambda a: jnp.concatenate([a, a[:pad]]), batch)
    sharded = jax.shard_map(local, mesh=mesh, in_specs=(P(POP_AXIS),) + (P(),) * len(rest),
                            out_specs=P(POP_AXIS), check_vma=False)
    return jax.tree.map(lambda a: a[:n], sharded(batch, *rest))

def evaluate(cost: Evaluator | Callable, population, key, mesh: Mesh | None = None
             ) -> jax.Array:
    """Costs of a population (leading axis) in one vmapped call; ``key`` is used only by
    a keyed :class:`Evaluator`, shared by the whole population (a plain function is
    ``Evaluator(fn)``).

    ``mesh`` (:func:`population_mesh`): split the population over the mesh's devices
    with ``shard_map``, each device evaluating its share (in chunks of the cost's
    ``batch_size``); a population that does not divide evenly is padded with copies of
    its first candidates, whose costs are dropped. The costs are the same as without a
    mesh, up to float rounding.
    """
    return _over_mesh(functools.partial(_evaluate_local, Evaluator.of(cost)), population,
                      (key,), mesh)
