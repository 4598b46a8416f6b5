"""One generation of an evolution strategy over DMP parameters: sample, evaluate the
whole population in one vmapped call, update; a whole run as one ``lax.scan``.

Generation ``g`` draws its randomness from ``jax.random.fold_in(key, g)``, so a run
resumed from a checkpoint ends exactly where the uninterrupted run with the same key
ends. Non-finite costs (a diverged rollout) rank as worst and never enter the update.
A cost whose middle runs on the host (:attr:`jaxdmp.es.Evaluator.host`) splits a
generation in two programs around it: :func:`generation_ask`, the host's simulation,
:func:`generation_tell`.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from jax.sharding import Mesh

from jaxdmp.es.evaluation import (
    Episodes,
    Evaluator,
    _evaluate_local,
    _over_mesh,
    evaluate,
    stochastic,
)
from jaxdmp.es.optimizer import Optimizer, init


class Generation(NamedTuple):
    """Per-generation metrics; in a history every field has a leading (generations,) axis.

    Attributes
    ----------
    best_cost : best (lowest) finite cost of this generation's population
    mean_cost : mean of this generation's finite costs
    sigma : step size after the update (the mean of a per-coordinate one)
    best_so_far : best cost of the whole run so far
    n_failed : how many candidates had a NaN or inf cost
    median_cost : median of this generation's costs (a NaN or inf cost counts as inf)
    worst_cost : highest of this generation's costs (inf when one failed)
    n_tied_best : how many candidates' costs equal the best (the flat-fitness test,
        :mod:`jaxdmp.es.stopping`)
    """

    best_cost: jax.Array
    mean_cost: jax.Array
    sigma: jax.Array
    best_so_far: jax.Array
    n_failed: jax.Array
    median_cost: jax.Array
    worst_cost: jax.Array
    n_tied_best: jax.Array

def run(opt: Optimizer, cost_fn: Callable, x0, key, *, generations: int, sigma=None,
        state=None, start_generation: int = 0) -> tuple[Any, Generation]:
    """A whole run as one ``lax.scan``; pure, so it can be jitted and vmapped over
    ``x0``, ``key`` and ``sigma`` (many independent runs in one call).

    Returns the final state and the history (fields of shape (generations,)).
    """
    if sigma is not None:
        opt = Optimizer(opt.es, opt.params.replace(std_init=jnp.asarray(sigma, opt.params.c_std.dtype)))
    if state is None:
        state = init(opt, x0, key)

    def body(s, g):
        return generation(opt, cost_fn, s, jax.random.fold_in(key, g))

    return jax.lax.scan(body, state, jnp.arange(start_generation, start_generation + generations))

def generation(opt: Optimizer, cost_fn: Callable, state, key,
               mesh: Mesh | None = None) -> tuple[Any, Generation]:
    """One generation: sample, evaluate all candidates in one vmapped call, update.

    ``cost_fn(x) -> scalar`` takes one candidate (a pytree like ``x0``), or is an
    :class:`jaxdmp.es.Evaluator`. Non-finite costs (a diverged rollout) rank as worst; they
    never enter the state update. ``mesh``: split the population over devices
    (:func:`evaluate`).
    """
    k_ask, k_tell = jax.random.split(key)
    population, state = opt.es.ask(k_ask, state, opt.params)
    costs = evaluate(cost_fn, population, jax.random.fold_in(key, 0x5EED), mesh)
    return _update(opt, state, population, costs, k_tell)

def generation_checked(opt: Optimizer, episodes: Episodes, state, key, reported: Callable,
                       mesh: Mesh | None = None) -> tuple[Any, Generation, dict]:
    """:func:`generation` of the cost ``episodes.cost()``, and the task's metrics of
    ``reported(state)`` (the parameters the run reports after the previous generation:
    ``state`` is the one passed in) from their criterion episodes, which run in the
    same vmapped batch as the population's (split over ``mesh`` with them).

    The population's costs are those of :func:`generation` with the same key, and the
    metrics those of ``episodes.metrics``, up to float rounding: XLA may round a batch
    of another size differently. Returns (state, Generation, metrics).
    """
    k_ask, k_tell = jax.random.split(key)
    population, new_state = opt.es.ask(k_ask, state, opt.params)
    n = jax.tree.leaves(population)[0].shape[0]
    k = jax.tree.leaves(episodes.checked)[0].shape[0]
    x = reported(state)
    c = episodes.drawn(jax.random.fold_in(key, 0x5EED))
    xs = jax.tree.map(lambda p, a: jnp.concatenate([p, jnp.broadcast_to(a, (k,) + a.shape)]),
                      population, x)
    cs = jax.tree.map(lambda a, b: jnp.concatenate([jnp.broadcast_to(a, (n,) + a.shape), b]),
                      c, episodes.checked)
    # each (candidate, condition) pair is one episode, in the population's chunks
    one = episodes.episode()
    run = stochastic(lambda xc, _: one(*xc), episodes.batch_size)
    costs, metrics = _over_mesh(functools.partial(_evaluate_local, run), (xs, cs), (key,), mesh)
    task_metrics = episodes.summary(costs[n:], jax.tree.map(lambda a: a[n:], metrics))
    state, gen = _update(opt, new_state, population, costs[:n], k_tell)
    return state, gen, task_metrics

def _update(opt: Optimizer, state, population, costs, k_tell) -> tuple[Any, Generation]:
    finite = jnp.isfinite(costs)
    costs = jnp.where(finite, costs, jnp.nan)  # evosax ranks NaN last (and -inf is no win)
    state, _ = opt.es.tell(k_tell, population, costs, state, opt.params)
    ranked = jnp.sort(jnp.where(finite, costs, jnp.inf))
    n = ranked.shape[0]
    metrics = Generation(
        best_cost=ranked[0],
        mean_cost=jnp.sum(jnp.where(finite, costs, 0.0)) / jnp.maximum(jnp.sum(finite), 1),
        sigma=jnp.mean(state.std),  # a per-coordinate std (SNES, PGPE) by its mean
        best_so_far=state.best_fitness,
        n_failed=jnp.sum(~finite),
        median_cost=ranked[n // 2] if n % 2 else (ranked[n // 2 - 1] + ranked[n // 2]) / 2,
        worst_cost=ranked[-1],
        n_tied_best=jnp.sum(ranked == ranked[0]),
    )
    return state, metrics

def _stage(cost: Evaluator):
    if cost.host is None:
        raise TypeError("generation_ask/generation_tell need a cost with a host stage "
                        "(jaxdmp.es.staged(...)); this one is JAX throughout")
    return cost.host

def generation_ask(opt: Optimizer, cost_fn: Callable, state, key):
    """The JAX half before the host in a generation whose cost has a host stage
    (:attr:`jaxdmp.es.Evaluator.host`): ``(population, state, plans)``, the plans
    vmapped over the population. Run
    ``plans`` through the cost's ``simulate`` on the host, then :func:`generation_tell`;
    together they equal :func:`generation` with the same arguments."""
    stage, keyed = _stage(cost_fn), cost_fn.keyed
    k_ask, _ = jax.random.split(key)
    population, state = opt.es.ask(k_ask, state, opt.params)
    if keyed:
        plans = jax.vmap(stage.plan, in_axes=(0, None))(population,
                                                        jax.random.fold_in(key, 0x5EED))
    else:
        plans = jax.vmap(stage.plan)(population)
    return population, state, plans

def generation_tell(opt: Optimizer, cost_fn: Callable, state, key, population, plans,
                    results) -> tuple[Any, Generation]:
    """The JAX half after the host (:func:`generation_ask`): the costs from the
    simulation ``results`` and the CMA-ES update; returns ``(state, Generation)``."""
    stage, keyed = _stage(cost_fn), cost_fn.keyed
    _, k_tell = jax.random.split(key)
    if keyed:
        costs = jax.vmap(stage.finish, in_axes=(0, None, 0, 0))(
            population, jax.random.fold_in(key, 0x5EED), plans, results)
    else:
        costs = jax.vmap(stage.finish)(population, plans, results)
    return _update(opt, state, population, costs, k_tell)
