"""CMA-ES over DMP parameters, with evosax's ``CMA_ES``.

One generation = ask -> evaluate the whole population in one vmapped call -> tell,
as one jitted function; a whole run can also be one ``lax.scan``. Generation ``g``
draws its randomness from ``jax.random.fold_in(key, g)``, so a run resumed from a
checkpoint ends exactly where the uninterrupted run with the same key ends.

Strategy constants: evosax's defaults are the tutorial's (Hansen 2016). At large
populations its step-size adaptation (``c_std = (mu_eff + 2) / (n + mu_eff + 5)``,
``d_std = 1 + 2 max(0, sqrt((mu_eff - 1) / (n + 1)) - 1) + c_std``) needs more
evaluations than pycma. ``constants="pycma"`` (the default, :data:`DEFAULT_CONSTANTS`,
everywhere: :func:`cma_es`, :func:`minimize`, :func:`jaxdmp.train` and the training
command) sets evosax's Params to pycma 4.x's values, computed here from its formulas
(no pycma import):

* ``c_std = min(1/2, (mu_eff + 2) / (n + mu_eff + 3))``
* ``d_std = 1 + 2 max(0, a sqrt((mu_eff - 1) / (n + 1)) - 1) + c_std``,
  ``a = max(1, 3 (1 - 2^(-n / 9)))``
* ``c_mu = min(1 - c_1, 2 (1/4 + mu_eff + 1/mu_eff - 2) / ((n + 2)^2 + mu_eff))``,
  and the negative recombination weights rescaled for that ``c_mu``.

``constants="purecma"`` uses Hansen's purecma damping ``d_std = 2 mu_eff / lambda + 0.3 +
c_std`` on evosax's other constants; ``constants="evosax"`` keeps evosax's.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Any, Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from evosax.algorithms import CMA_ES
from jax.flatten_util import ravel_pytree
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

Constants = Literal["pycma", "purecma", "evosax"]
CONSTANTS = ("pycma", "purecma", "evosax")
DEFAULT_CONSTANTS: Constants = "pycma"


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
        :mod:`jaxdmp.stopping`)
    """

    best_cost: jax.Array
    mean_cost: jax.Array
    sigma: jax.Array
    best_so_far: jax.Array
    n_failed: jax.Array
    median_cost: jax.Array
    worst_cost: jax.Array
    n_tied_best: jax.Array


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


def n_params(x0) -> int:
    """How many numbers a parameter pytree holds."""
    return sum(int(np.size(leaf)) for leaf in jax.tree.leaves(x0))


def default_popsize(n_params: int) -> int:
    """pycma's default population size ``4 + floor(3 ln n)``."""
    return 4 + int(math.floor(3 * math.log(max(n_params, 1))))


class Optimizer(NamedTuple):
    """A configured evolution strategy: the evosax strategy (static; CMA-ES here, the
    others in :mod:`jaxdmp.strategies`) and its traced Params."""

    es: Any
    params: Any


def check_setup(x0, sigma: float, popsize: int | None) -> int:
    """Check a run's parameter template, step size and population size; returns the
    population size (default :func:`default_popsize`)."""
    from jaxdmp import checks

    n = n_params(x0)
    if n == 0:
        raise ValueError("x0 has no parameters (every leaf is empty)")
    for leaf in jax.tree.leaves(x0):
        if not jnp.issubdtype(jnp.asarray(leaf).dtype, jnp.floating):
            raise TypeError(f"x0 must hold floating-point arrays; got {jnp.asarray(leaf).dtype} "
                            "(use float32 or float64)")
        checks.check_finite("x0", leaf)
    popsize = default_popsize(n) if popsize is None else popsize
    if not (isinstance(popsize, int) and popsize >= 2):
        raise ValueError(f"popsize must be an int >= 2; got {popsize!r}")
    if not sigma > 0:
        raise ValueError(f"sigma must be > 0; got {sigma}")
    return popsize


def cma_es(x0, *, sigma: float, popsize: int | None = None,
           constants: Constants = DEFAULT_CONSTANTS) -> Optimizer:
    """Build evosax's CMA-ES for a parameter template ``x0`` (any pytree of arrays)."""
    popsize = check_setup(x0, sigma, popsize)
    if constants not in CONSTANTS:
        raise ValueError(f"constants must be one of {CONSTANTS}; got {constants!r}")
    es = CMA_ES(population_size=popsize, solution=x0)
    params = es.default_params
    if constants == "purecma":
        params = params.replace(d_std=2.0 * params.mu_eff / popsize + 0.3 + params.c_std)
    elif constants == "pycma":
        params = _pycma_constants(params, es.num_dims)
    return Optimizer(es, params.replace(std_init=jnp.asarray(sigma, params.c_std.dtype)))


def unravel(opt: Optimizer) -> Callable:
    """``unravel(flat) -> pytree``: a flat parameter vector (a state's mean or best
    solution) shaped like the optimizer's parameter template."""
    return ravel_pytree(opt.es.solution)[1]


def _pycma_constants(params, n: int):
    mu_eff, c_1 = params.mu_eff, params.c_1
    c_std = jnp.minimum(0.5, (mu_eff + 2) / (n + mu_eff + 3))
    a = max(1.0, 3.0 * (1 - 0.5 ** (n / 9)))
    d_std = 1 + 2 * jnp.maximum(0.0, a * jnp.sqrt((mu_eff - 1) / (n + 1)) - 1) + c_std
    c_mu = jnp.minimum(1 - c_1, 2 * (0.25 + mu_eff + 1 / mu_eff - 2) / ((n + 2) ** 2 + mu_eff))
    w = params.weights
    neg = w < 0
    w_neg = jnp.where(neg, w, 0.0)
    mu_eff_minus = jnp.sum(w_neg) ** 2 / jnp.maximum(jnp.sum(w_neg**2), 1e-30)
    alpha = jnp.minimum(jnp.minimum(1 + c_1 / c_mu, 1 + 2 * mu_eff_minus / (mu_eff + 2)),
                        (1 - c_1 - c_mu) / (n * c_mu))
    w = jnp.where(neg, alpha * w_neg / jnp.maximum(-jnp.sum(w_neg), 1e-30), w)
    return params.replace(c_std=c_std, d_std=d_std, c_mu=c_mu, weights=w)


def init(opt: Optimizer, x0, key) -> Any:
    """Initial CMA-ES state with mean ``x0`` and step size ``sigma``.

    Its arrays have the types a generation returns (evosax starts a few weak-typed: the
    best fitness and solution), so that a jitted generation compiles once, not again
    for the state the first generation returns."""
    state = opt.es.init(jax.random.fold_in(key, 2**31 - 1), x0, opt.params)  # not a generation
    return jax.tree.map(lambda a: jax.lax.convert_element_type(a, a.dtype)
                        if getattr(a, "weak_type", False) else a, state)


def make_step(opt: Optimizer, cost_fn: Callable, key, mesh: Mesh | None = None) -> Callable:
    """Jitted ``step(state, g) -> (state, Generation)`` for generation index ``g``;
    ``mesh`` splits each population over devices (:func:`evaluate`)."""
    return jax.jit(lambda state, g: generation(opt, cost_fn, state, jax.random.fold_in(key, g),
                                               mesh))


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


class StochasticCost:
    """A cost ``fn(x, key) -> scalar`` whose episodes are randomised (perturbed starts).

    Each generation draws one key and evaluates every candidate with it (common random
    numbers), so candidates are ranked on the same perturbation and a new one is drawn
    for the next generation. Wrap a function with :func:`stochastic`.

    ``batch_size``: evaluate the population in vmapped chunks of this many candidates
    (``lax.map``). Physics episodes run faster in chunks that fit the CPU's caches
    than as one vmap of a whole large population (the benchmarks page has the
    walker's figures).
    """

    def __init__(self, fn: Callable, batch_size: int | None = None):
        self.fn = fn
        self.batch_size = batch_size

    def __call__(self, x, key):
        return self.fn(x, key)


def stochastic(fn: Callable, batch_size: int | None = None) -> StochasticCost:
    """Mark ``fn(x, key)`` as a stochastic cost for :func:`generation`."""
    return StochasticCost(fn, batch_size)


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
        (common random numbers, as a :class:`StochasticCost`)
    checked : the conditions of the criterion's episodes, a pytree with a leading
        (k,) axis
    summary : ``summary(costs (k,), metrics) -> dict``, the task's metrics from the
        criterion's episodes (``metrics``: each entry with the leading (k,) axis)
    batch_size : evaluate in vmapped chunks of this many episodes (as
        :class:`StochasticCost`)
    """

    run: Callable
    drawn: Callable
    checked: Any
    summary: Callable
    batch_size: int | None = None

    def cost(self) -> StochasticCost:
        """The generation's cost: ``run(x, drawn(key))``'s cost."""
        return stochastic(lambda x, key: self.run(x, self.drawn(key))[0], self.batch_size)

    def metrics(self, x) -> dict:
        """The task's metrics of ``x``: its episodes under every checked condition."""
        return self.summary(*jax.vmap(self.run, in_axes=(None, 0))(x, self.checked))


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


def _evaluate_local(cost_fn: Callable, population, key) -> jax.Array:
    if isinstance(cost_fn, StochasticCost):
        if cost_fn.batch_size is not None:
            return jax.lax.map(lambda x: cost_fn(x, key), population,
                               batch_size=cost_fn.batch_size)
        return jax.vmap(cost_fn, in_axes=(0, None))(population, key)
    return jax.vmap(cost_fn)(population)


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


def evaluate(cost_fn: Callable, population, key, mesh: Mesh | None = None) -> jax.Array:
    """Costs of a population (leading axis) in one vmapped call; ``key`` is used only by
    a :class:`StochasticCost`, shared by the whole population.

    ``mesh`` (:func:`population_mesh`): split the population over the mesh's devices
    with ``shard_map``, each device evaluating its share (in chunks of the cost's
    ``batch_size``); a population that does not divide evenly is padded with copies of
    its first candidates, whose costs are dropped. The costs are the same as without a
    mesh, up to float rounding.
    """
    return _over_mesh(functools.partial(_evaluate_local, cost_fn), population, (key,), mesh)


def generation(opt: Optimizer, cost_fn: Callable, state, key,
               mesh: Mesh | None = None) -> tuple[Any, Generation]:
    """One generation: sample, evaluate all candidates in one vmapped call, update.

    ``cost_fn(x) -> scalar`` takes one candidate (a pytree like ``x0``), or is a
    :class:`StochasticCost`. Non-finite costs (a diverged rollout) rank as worst; they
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
    run = stochastic(lambda xc, _: episodes.run(*xc), episodes.batch_size)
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


def host_stage(cost_fn: Callable):
    """The :class:`jaxdmp.staged.Staged` function behind a cost (alone or in a
    :class:`StochasticCost`), or None when the cost is plain JAX."""
    from jaxdmp.staged import Staged

    fn = cost_fn.fn if isinstance(cost_fn, StochasticCost) else cost_fn
    return fn if isinstance(fn, Staged) else None


def _staged_cost(cost_fn: Callable):
    """(the :class:`jaxdmp.staged.Staged` function, whether it takes a key)."""
    fn = host_stage(cost_fn)
    if fn is None:
        fn = cost_fn.fn if isinstance(cost_fn, StochasticCost) else cost_fn
        raise TypeError("generation_ask/generation_tell need a Staged cost "
                        f"(jaxdmp.staged.Staged); got {type(fn).__name__}")
    return fn, isinstance(cost_fn, StochasticCost)


def generation_ask(opt: Optimizer, cost_fn: Callable, state, key):
    """The JAX half before the host in a generation whose cost is a
    :class:`jaxdmp.staged.Staged` function (alone or in a :class:`StochasticCost`):
    ``(population, state, plans)``, the plans vmapped over the population. Run
    ``plans`` through the cost's ``simulate`` on the host, then :func:`generation_tell`;
    together they equal :func:`generation` with the same arguments."""
    stage, keyed = _staged_cost(cost_fn)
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
    stage, keyed = _staged_cost(cost_fn)
    _, k_tell = jax.random.split(key)
    if keyed:
        costs = jax.vmap(stage.finish, in_axes=(0, None, 0, 0))(
            population, jax.random.fold_in(key, 0x5EED), plans, results)
    else:
        costs = jax.vmap(stage.finish)(population, plans, results)
    return _update(opt, state, population, costs, k_tell)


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
    from jaxdmp.tasks import Task
    from jaxdmp.training import History, Progress, train

    task = Task(name="minimize", x0=x0, cost=cost_fn, metrics=dict, sigma=sigma)
    resume = None if state is None else Progress(start_generation, state, History.empty())
    r = train(task, generations=start_generation + generations, key=key, opt=opt,
              progress_fn=progress_fn, resume=resume)
    return CMAESResult(best_params=r.best_params, best_cost=r.best_cost, mean=r.mean,
                       history=r.history.generation, state=r.state)
