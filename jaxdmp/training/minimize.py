"""CMA-ES on a cost function: :func:`minimize`, a brax-style entry point for research
code, on the same loop as :func:`jaxdmp.train` (or, with ``scan=True``, as one
``lax.scan``)."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, NamedTuple

import jax

from jaxdmp.es.generations import Generation, run
from jaxdmp.es.optimizer import DEFAULT_CONSTANTS, Constants, cma_es, unravel
from jaxdmp.training.loop import History, Progress, train
from jaxdmp.training.task import Task


class CMAESResult(NamedTuple):
    """What :func:`minimize` returns.

    Attributes
    ----------
    best_params : pytree like ``x0``, the best candidate evaluated
    best_cost : scalar
    mean : pytree like ``x0``, the final mean of the search distribution
    history : Generation, fields of shape (generations,)
    state : the evosax CMA-ES state (to continue or checkpoint)
    """

    best_params: Any
    best_cost: jax.Array
    mean: Any
    history: Generation
    state: Any


def minimize(
    cost_fn: Callable,
    x0,
    *,
    sigma: float,
    generations: int,
    key: jax.Array,
    popsize: int | None = None,
    constants: Constants = DEFAULT_CONSTANTS,
    progress_fn: Callable[[int, Generation], None] | None = None,
    scan: bool = False,
    state=None,
    start_generation: int = 0,
) -> CMAESResult:
    """Minimise ``cost_fn`` over DMP parameters with CMA-ES (brax-style entry point).

    Parameters
    ----------
    cost_fn : callable, ``cost_fn(x) -> scalar`` for one candidate ``x`` shaped like x0
        Traced under ``vmap`` and ``jit``: pure JAX.
    x0 : pytree of arrays, the initial mean (e.g. a weight array (n_dofs, n_basis))
    sigma : initial step size (the report's "exploration rate")
    generations : number of generations to run (from ``start_generation``)
    key : ``jax.random`` key; same key, same result
    popsize : population size lambda; default pycma's ``4 + floor(3 ln n)``
    constants : "pycma" (default), "purecma" or "evosax", see the module docstring
    progress_fn : called as ``progress_fn(generation, metrics)`` after each generation
        (with ``scan=True``: once per generation after the scan ends)
    scan : run all generations as one ``lax.scan`` (one jitted call)
    state, start_generation : continue a run from its CMA-ES state

    Returns
    -------
    CMAESResult
    """
    if not (isinstance(generations, int) and generations >= 1):
        raise ValueError(f"generations must be an int >= 1; got {generations!r}")
    opt = cma_es(x0, sigma=sigma, popsize=popsize, constants=constants)
    if scan:
        state, history = jax.jit(functools.partial(
            run, opt, cost_fn, generations=generations, start_generation=start_generation))(
            x0, key, state=state)
        if progress_fn is not None:
            for i in range(generations):
                progress_fn(start_generation + i, jax.tree.map(lambda a, i=i: a[i], history))
        return CMAESResult(best_params=unravel(opt)(state.best_solution),
                           best_cost=state.best_fitness, mean=opt.es.get_mean(state),
                           history=history, state=state)
    task = Task(name="minimize", x0=x0, cost=cost_fn, metrics=dict, sigma=sigma)
    resume = None if state is None else Progress(start_generation, state, History.empty())
    r = train(task, generations=start_generation + generations, key=key, opt=opt,
              progress_fn=progress_fn, resume=resume)
    return CMAESResult(best_params=r.best_params, best_cost=r.best_cost, mean=r.mean,
                       history=r.history.generation, state=r.state)
