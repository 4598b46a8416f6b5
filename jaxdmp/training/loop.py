"""The training loop: CMA-ES generations over a :class:`jaxdmp.training.Task`.

:func:`train` runs a task's generations (each one jitted: ask, the population's
rollouts in one vmapped call, tell), checks the task's criterion on the parameters the
task's rule names (the CMA-ES mean, or the best candidate) and returns a
:class:`TrainResult`. The latest parameters that passed the check are the run's
*champion* (:class:`Champion`), which the run hands back: CMA-ES moves on after a gait
first walks, and its final mean can fail the criterion that an earlier mean met.

For a task with :class:`jaxdmp.es.Episodes`, a check's episodes run in the next
generation's batch of episodes, and that generation is recorded once its check's
result is known. It writes no files: the training command (:mod:`jaxdmp.cli`) turns
its result into files, and checkpoints through the ``checkpoint`` callback. Generation
``g`` draws its randomness from ``jax.random.fold_in(key, g)``, so a run resumed from a
:class:`Progress` ends exactly where the uninterrupted run with the same key ends.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import numpy as np
from jax.sharding import Mesh

from jaxdmp.es import evaluation, generations, host, stopping, strategies
from jaxdmp.es import optimizer as es_optimizer
from jaxdmp.es.generations import Generation
from jaxdmp.es.optimizer import Optimizer
from jaxdmp.training.compile import Jit, tagged
from jaxdmp.training.task import REPORTS, Task


class History(NamedTuple):
    """Per-generation records of a run, every field with a leading (generations,) axis.

    Attributes
    ----------
    generation : :class:`jaxdmp.es.Generation` of NumPy arrays (float64, the
        costs and step sizes widened exactly from the optimizer's dtype; int64)
    criterion_met : bool, whether the checked parameters had met the task's criterion
        by the end of this generation (always False for a task without one)
    passed : int8, this generation's check: 1 passed, 0 failed, -1 not checked (no
        criterion, or parameters that did not change since the last check)
    wall_s : float64, seconds from the start of the run (resumed runs included) to the
        end of this generation and its criterion check (which may run with the next
        generation's episodes)
    """

    generation: Generation
    criterion_met: np.ndarray
    wall_s: np.ndarray
    passed: np.ndarray

    @staticmethod
    def empty() -> History:
        counts = ("n_failed", "n_tied_best")
        return History(Generation(*[np.zeros(0, np.int64 if f in counts else np.float64)
                                    for f in Generation._fields]),
                       np.zeros(0, bool), np.zeros(0), np.zeros(0, np.int8))

    def __len__(self) -> int:
        return len(self.wall_s)

    def met(self) -> bool:
        """Whether the criterion had been met by the last generation."""
        return bool(self.criterion_met[-1]) if len(self) else False

    def first(self, n: int) -> History:
        """The records of the first ``n`` generations."""
        return History(Generation(*[a[:n] for a in self.generation]), self.criterion_met[:n],
                       self.wall_s[:n], self.passed[:n])

    def append(self, g: Generation, passed: int, wall_s: float) -> History:
        """This history with one more generation, whose check ``passed`` (1 passed, 0
        failed, -1 not checked)."""
        gen = Generation(*[np.append(a, np.asarray(b, a.dtype)) for a, b in
                           zip(self.generation, g, strict=True)])
        return History(gen, np.append(self.criterion_met, passed == 1 or self.met()),
                       np.append(self.wall_s, float(wall_s)),
                       np.append(self.passed, np.int8(passed)))


class Passes(NamedTuple):
    """Every generation whose checked parameters passed the task's criterion, in order:
    the candidates for the run's :class:`Champion`.

    Attributes
    ----------
    generation : (k,) int64, the generations (1-based) at whose end they passed
    params : (k, n) the flat parameters (the optimizer's dtype)
    alone : (k,) bool, whether the check ran alone; False for a check whose episodes
        ran in a generation's batch (:func:`jaxdmp.es.generation_checked`), which
        :func:`champion` confirms alone before it counts
    metrics : ``{name: (k,) float64}``, the task's metrics from that check
    """

    generation: np.ndarray
    params: np.ndarray
    alone: np.ndarray
    metrics: dict

    @staticmethod
    def empty(n: int, dtype=np.float32) -> Passes:
        return Passes(np.zeros(0, np.int64), np.zeros((0, n), dtype), np.zeros(0, bool), {})

    @property
    def size(self) -> int:
        """How many passes (a NamedTuple's ``len`` is its number of fields)."""
        return len(self.generation)

    def append(self, generation: int, params, alone: bool, metrics: dict) -> Passes:
        """These passes and one more."""
        params = np.asarray(params)
        names = list(self.metrics) + [k for k in metrics if k not in self.metrics]
        nan = np.full(self.size, np.nan)  # a metric that earlier passes lack
        return Passes(np.append(self.generation, np.int64(generation)),
                      np.concatenate([self.params.astype(params.dtype), params[None]]),
                      np.append(self.alone, bool(alone)),
                      {k: np.append(self.metrics.get(k, nan), np.float64(metrics.get(k, np.nan)))
                       for k in names})

    def at(self, i: int) -> tuple[int, np.ndarray, dict]:
        """(generation, flat parameters, metrics) of pass ``i``."""
        return (int(self.generation[i]), self.params[i],
                {k: float(v[i]) for k, v in self.metrics.items()})


class Champion(NamedTuple):
    """The parameters a run hands back when it met its task's criterion: the latest
    ones that passed the criterion's check, confirmed by a check alone.

    Attributes
    ----------
    params : pytree like ``task.x0``
    generation : int, the generation (1-based) at whose end they passed
    metrics : ``{name: float}``, the task's metrics from the check alone (they meet the
        criterion)
    refuted : generations after ``generation`` whose parameters passed a check in a
        generation's batch of episodes but not the check alone (float rounding in a
        batch of another size decides a borderline gait)
    """

    params: Any
    generation: int
    metrics: dict
    refuted: tuple[int, ...] = ()


class Progress(NamedTuple):
    """Where a run stands after a generation: what a checkpoint holds and what
    :func:`train` resumes from.

    Attributes
    ----------
    generation : int, generations done
    state : the optimizer's state (an evosax ``State``)
    history : :class:`History` of the generations done
    passes : :class:`Passes` of the generations done, or None (none yet)
    """

    generation: int
    state: Any
    history: History
    passes: Passes | None = None


class Reported(NamedTuple):
    """Parameters a run reports (:meth:`TrainResult.reported`).

    Attributes
    ----------
    name : "champion", "mean" (the final CMA-ES mean) or "best" (the best candidate)
    params : pytree like ``task.x0``
    generation : int, the generation (1-based) they come from: the champion's, the
        last one for the mean, the one that found the best candidate
    """

    name: str
    params: Any
    generation: int


class TrainResult(NamedTuple):
    """What :func:`train` returns.

    Attributes
    ----------
    params : pytree like ``task.x0``, the parameters the run reports: the champion
        when there is one, else the task's rule (``task.final``: the best candidate
        evaluated or the CMA-ES mean); :meth:`reported` says which
    best_params : pytree, the best candidate evaluated
    best_cost : float, its cost
    mean : pytree, the final mean of the search distribution
    history : :class:`History`
    state : the optimizer's final state
    criterion_params : pytree, the first checked parameters that met the criterion, or
        None
    criterion_generation : int, the generation (1-based) at whose end they did, or None
    programs : where the programs of the generation, the check and the generation with
        the check (:class:`Programs`) came from ("jit", or the program cache's
        "loaded", "exported", "traced"; "staged" for a check with a host stage; None
        for none)
    stop : :class:`jaxdmp.es.stopping.Stop`, why and at which generation the run ended
    champion : :class:`Champion`, or None when no check passed (or none that a check
        alone confirmed)
    passes : :class:`Passes`, every generation whose checked parameters passed
    final : the task's rule when there is no champion, "best" or "mean"
    """

    params: Any
    best_params: Any
    best_cost: float
    mean: Any
    history: History
    state: Any
    criterion_params: Any
    criterion_generation: int | None
    programs: dict
    stop: stopping.Stop = stopping.Stop("generations", 0)
    champion: Champion | None = None
    passes: Passes | None = None
    final: str = "best"

    def criterion_rollouts(self, popsize: int) -> int | None:
        """Rollouts to the first generation that met the criterion (None: never)."""
        g = self.criterion_generation
        return None if g is None else g * popsize

    def reported(self, rule: str | None = None) -> Reported:
        """The parameters to report under ``rule``: "champion" (the champion; the
        task's rule when there is none), "mean" (the final CMA-ES mean), "best" (the
        best candidate evaluated); None, the default, is "champion"."""
        rule = rule or "champion"
        if rule not in REPORTS:
            raise ValueError(f"report must be one of {', '.join(REPORTS)}; got {rule!r}")
        if rule == "champion":
            if self.champion is not None:
                return Reported("champion", self.champion.params, self.champion.generation)
            rule = self.final
        if rule == "mean":
            return Reported("mean", self.mean, len(self.history))
        so_far = self.history.generation.best_so_far
        found = np.flatnonzero(so_far <= so_far[-1]) if len(so_far) else ()
        return Reported("best", self.best_params,
                        int(found[0]) + 1 if len(found) else len(self.history))


def reported_flat(task: Task, state) -> jax.Array:
    """The flat parameter vector the task's rule names, which the criterion checks: the
    best candidate or the CMA-ES mean."""
    return state.mean if task.final == "mean" else state.best_solution


def optimizer(task: Task, *, sigma: float | None = None, popsize: int | None = None,
              constants: es_optimizer.Constants = es_optimizer.DEFAULT_CONSTANTS,
              compiler=None, name: str = strategies.DEFAULT, **options) -> Optimizer:
    """The optimizer ``name`` for ``task`` (:mod:`jaxdmp.es.strategies`; default CMA-ES
    with ``constants``), with ``sigma`` (default: the task's) and ``options`` (the
    reward-weighted updaters' settings). CMA-ES's constants come from ``compiler``'s
    ``value`` (the training command's program cache keeps them: evosax computes them in
    a few hundred eager operations)."""
    sigma = task.sigma if sigma is None else sigma
    if name != "cma_es":
        return strategies.build(name, task.x0, sigma=sigma, popsize=popsize, **options)

    def make():
        return es_optimizer.cma_es(task.x0, sigma=sigma, popsize=popsize, constants=constants)

    if compiler is None:
        return make()
    size = (es_optimizer.default_popsize(es_optimizer.n_params(task.x0)) if popsize is None
            else popsize)
    params = compiler.value(lambda: make().params, "cma-es",
                            key=dict(popsize=size, sigma=sigma, constants=constants))
    es = es_optimizer.evosax_algorithms().CMA_ES(population_size=size, solution=task.x0)
    return Optimizer(es, params)


class Programs(NamedTuple):
    """A run's compiled programs (:func:`programs_for`).

    Attributes
    ----------
    step : ``step(state, g) -> (state, Generation)``, generation ``g`` (0-based);
        ``step.source`` says where its program came from ("loaded", "exported",
        "traced" or "jit")
    check : ``check(flat) -> (met, metrics)``, the task's criterion (a bool array) and
        metrics of flat parameters; None without a criterion
    checked : ``checked(state, g) -> (state, Generation, met, metrics)``, generation
        ``g`` with the criterion check of the parameters ``state`` reports in the same
        batch of episodes, for a task with
        :class:`jaxdmp.es.Episodes` whose physics runs in JAX; else None, as in a
        multi-process run
    """

    step: Callable
    check: Callable | None
    checked: Callable | None = None


def programs_for(task: Task, opt: Optimizer, key: jax.Array, state, *,
                 mesh: Mesh | None = None, compiler=None) -> Programs:
    """The run's compiled :class:`Programs`, through ``compiler``
    (:class:`jaxdmp.training.Jit` by default; the command's program cache, where a
    warm start skips tracing)."""
    compiler = compiler or Jit()
    key_data = jax.random.key_data(key)
    if jax.process_count() > 1:  # an argument beside global arrays must be global too
        key_data = evaluation.replicate(key_data, mesh)

    if task.cost.host is not None and jax.process_count() == 1:
        step = _staged_step(task, opt, state, key_data, compiler)
    else:
        def generation(state, key_data, g):
            k = jax.random.fold_in(jax.random.wrap_key_data(key_data), g)
            return generations.generation(opt, task.cost, state, k, mesh)

        if jax.process_count() > 1:  # compiled here, then the processes meet
            gen = tagged(jax.jit(generation).lower(state, key_data, 0).compile(), "traced")
            meet("generation-compiled")
        else:
            gen = compiler.program(generation, (state, key_data, 0), "generation", mesh)

        def step(state, g):
            return gen(state, key_data, g)

        step.source = gen.source
    # the generation with a check in its batch before the check alone: a run's second
    # generation needs it, the check alone only its last (each starts compiling, in the
    # background, as soon as it is traced)
    checked = None
    if (task.criterion is not None and task.episodes is not None
            and jax.process_count() == 1):
        to_tree = es_optimizer.unravel(opt)

        def generation_checked(state, key_data, g):
            k = jax.random.fold_in(jax.random.wrap_key_data(key_data), g)
            state, m, metrics = generations.generation_checked(
                opt, task.episodes, state, k, lambda s: to_tree(reported_flat(task, s)), mesh)
            return state, m, task.criterion(metrics), metrics

        with_check = compiler.program(generation_checked, (state, key_data, 0),
                                      "generation-checked", mesh)

        def checked(state, g):
            return with_check(state, key_data, g)

        checked.source = with_check.source
    return Programs(step, _check(task, opt, state, compiler), checked)


MEET_TIMEOUT_S = 3600.0


def meet(name: str, timeout_s: float = MEET_TIMEOUT_S) -> None:
    """Wait until every process of a multi-process run has called ``meet(name)`` (a
    barrier of JAX's coordination service, not a collective; nothing in one process).

    The processes compile their generation first and meet after: a compile can take
    minutes longer in one process than in another (a loaded machine), and the first
    collective gives a late peer only 30 s (Gloo's context set-up). A peer that dies
    meanwhile is still noticed within the run's heartbeat timeout."""
    from jax._src import distributed

    client = distributed.global_state.client
    if client is not None and jax.process_count() > 1:
        client.wait_at_barrier(f"jaxdmp-{name}", timeout_in_ms=int(timeout_s * 1000))


def _check(task: Task, opt: Optimizer, state, compiler) -> Callable | None:
    """``check(flat) -> (met, metrics)``, compiled, or None without a criterion."""
    if task.criterion is None:
        return None
    to_tree = es_optimizer.unravel(opt)
    stage = task.metrics.host
    if stage is not None and jax.process_count() == 1:
        # the criterion without a host callback: plan, host physics, finish
        crit = host.Staged(lambda flat: stage.plan(to_tree(flat)), stage.simulate,
                           stage.result_shape,
                           lambda flat, p, r: _judged(task, stage.finish(to_tree(flat), p, r)))
        return compiler.staged(crit, "check")

    def criterion(flat):
        return _judged(task, task.metrics(to_tree(flat)))

    return compiler.program(criterion, (reported_flat(task, state),), "check")


def _judged(task: Task, metrics: dict) -> tuple[jax.Array, dict]:
    """(the task's criterion on ``metrics``, ``metrics``): what a check returns."""
    return task.criterion(metrics), metrics


def _staged_step(task: Task, opt: Optimizer, state, key_data, compiler) -> Callable:
    """``step(state, g)`` for a cost whose physics runs on the host
    (:attr:`jaxdmp.es.Evaluator.host`): the program for the population's plans, the host
    simulation, the program for the costs and the update."""
    stage = task.cost.host

    def gkey(key_data, g):
        return jax.random.fold_in(jax.random.wrap_key_data(key_data), g)

    def ask(state, key_data, g):
        return generations.generation_ask(opt, task.cost, state, gkey(key_data, g))

    def tell(state, key_data, g, population, plans, results):
        return generations.generation_tell(opt, task.cost, state, gkey(key_data, g), population,
                                           plans, results)

    def zeros(tree):
        return jax.tree.map(lambda s: jax.numpy.zeros(s.shape, s.dtype), tree)

    ask_p = compiler.program(ask, (state, key_data, 0), "generation")
    # the shapes from the program when it has them (a loaded one: no tracing here)
    shapes = getattr(ask_p, "output_shapes", None)
    population, _, plans = shapes() if shapes else jax.eval_shape(ask, state, key_data, 0)
    n = jax.tree.leaves(population)[0].shape[0]
    one = jax.tree.map(lambda s: jax.ShapeDtypeStruct(s.shape[1:], s.dtype), plans)
    # the results of one episode, with the population's axis in front
    results = jax.tree.map(lambda s: jax.ShapeDtypeStruct((n,) + s.shape, s.dtype),
                           stage.result_shape(host.shapes(one)))
    tell_p = compiler.program(tell, (state, key_data, 0, zeros(population), zeros(plans),
                                     zeros(results)), "generation-tell")

    def step(state, g):
        population, state, plans = ask_p(state, key_data, g)
        results = stage.simulate(jax.device_get(plans))
        return tell_p(state, key_data, g, population, plans, results)

    step.source = ask_p.source
    return step


def train(task: Task, *, generations: int, key: jax.Array, popsize: int | None = None,
          sigma: float | None = None,
          constants: es_optimizer.Constants = es_optimizer.DEFAULT_CONSTANTS,
          mesh: Mesh | None = None, progress_fn: Callable[[int, Generation], None] | None = None,
          checkpoint: Callable[[Progress], None] | None = None, resume: Progress | None = None,
          opt: Optimizer | None = None, compiler=None,
          stop_on=(), tolerances: stopping.Tolerances = stopping.PYCMA,
          optimizer_name: str = strategies.DEFAULT) -> TrainResult:
    """Train ``task`` with CMA-ES (or ``optimizer_name``) for ``generations``
    generations in all, or until one of the ``stop_on`` conditions holds.

    Parameters
    ----------
    task : the :class:`jaxdmp.training.Task` (its cost is vmapped over each population)
    generations : total generations, counted from the start of the run (a resumed
        run goes on from ``resume.generation``)
    key : ``jax.random`` key; same key, same result
    popsize : population size lambda (default pycma's ``4 + floor(3 ln n)``)
    sigma : initial step size (default the task's)
    constants : CMA-ES constants ("pycma", "purecma" or "evosax";
        :mod:`jaxdmp.es`)
    mesh : split each population over the mesh's devices
        (:func:`jaxdmp.es.population_mesh`)
    progress_fn : ``progress_fn(g, metrics)`` once each generation ``g`` (0-based) is
        recorded (with its criterion check)
    checkpoint : ``checkpoint(progress)`` once each generation is recorded, with the
        :class:`Progress` to resume from; the caller decides what to keep and when to
        write it. An exception (KeyboardInterrupt included) propagates, after the
        generations recorded were handed to ``checkpoint``.
    resume : continue from this :class:`Progress` (a checkpoint's)
    opt : the optimizer to use instead of ``jaxdmp.es.cma_es(task.x0, ...)``
    compiler : how the programs are compiled (:class:`jaxdmp.training.Jit`, the
        default; the training command passes its program cache)
    stop_on : stop at the end of the first generation at which one of these conditions
        holds (:mod:`jaxdmp.es.stopping`: "criterion", "tolx", "tolfun", "tolstagnation",
        "conditioncov", "flatfitness"; "pycma" for the numerical five; a
        comma-separated string or names). Default: none, run every generation. A
        resumed run checks them first, so it stops where the uninterrupted run stopped.
    tolerances : the numerical conditions' tolerances (pycma's defaults)
    optimizer_name : the optimizer (:data:`jaxdmp.es.NAMES`: "cma_es",
        "sep_cma_es", "snes", "pgpe", "openai_es", "pibb", "cem", "rank"), with its
        defaults; ``opt`` sets one with other settings

    Returns
    -------
    TrainResult
    """
    if not (isinstance(generations, int) and generations >= 1):
        raise ValueError(f"generations must be an int >= 1; got {generations!r}")
    stop_on = stopping.parse(stop_on)
    opt = opt or optimizer(task, sigma=sigma, popsize=popsize, constants=constants,
                           name=optimizer_name)
    popsize = opt.es.population_size
    state = es_optimizer.init(opt, task.x0, key)
    progress = Progress(0, state, History.empty())
    if resume is not None:
        progress = resume
        state = resume.state
    if jax.process_count() > 1:  # the state lives on every device of every process
        state = evaluation.replicate(state, mesh)
    step, check, checked = programs_for(task, opt, key, state, mesh=mesh, compiler=compiler)
    history, passes = progress.history, progress.passes
    wall_before = float(history.wall_s[-1]) if len(history) else 0.0
    t0 = time.perf_counter()

    def stops(state):
        if not stop_on:
            return ()
        return stopping.holding(history, evaluation.local(state), conditions=stop_on,
                                lam=popsize, tol=tolerances)

    def wanted(before: History, m) -> bool:  # whether the state after m needs a check
        improved = not len(before) or float(m.best_so_far) < before.generation.best_so_far[-1]
        return check is not None and (improved or task.final == "mean")

    def record(g, state, m, verdict):  # generation g is done, with its check's verdict
        nonlocal history, passes, held
        passed = -1
        if verdict is not None:  # (met, metrics, alone)
            met, metrics, alone = evaluation.local(verdict)
            passed = int(bool(met))
            if passed:
                flat = np.asarray(evaluation.local(reported_flat(task, state)))
                passes = (passes or Passes.empty(flat.size, flat.dtype)).append(
                    g + 1, flat, alone, metrics)
        history = history.append(m, passed, wall_before + time.perf_counter() - t0)
        if progress_fn is not None:
            progress_fn(g, m)
        held = stops(state)
        if checkpoint is not None:
            checkpoint(Progress(g + 1, state, history, passes))

    def alone(state):  # the check of the parameters ``state`` reports, run alone
        return (*check(evaluation.local(reported_flat(task, state))), True)

    # With ``checked``, a generation whose state needs a check is recorded after the
    # next one: the next generation's program runs the check's episodes beside the
    # population's. Which program runs generation g depends only on the records
    # before it, so a resumed run runs the same programs as the uninterrupted one.
    held = stops(state)
    pending = None  # (g, state, m): generation g, done, its check to run with g + 1
    # whether the last recorded generation's state wanted a check (a resumed run)
    wants_check = bool(len(history)) and wanted(history.first(len(history) - 1),
                                         Generation(*[a[-1] for a in history.generation]))
    for g in range(progress.generation, generations):
        if held:
            break
        if checked is not None and (pending is not None or wants_check):
            state_g, m, met, metrics = checked(state, g)
            if pending is not None:
                record(*pending, (met, metrics, False))
                pending = None
                if held:  # stopped at the generation before: as if g never ran
                    break
            state = state_g
        else:
            state, m = step(state, g)
        m = evaluation.local(m)
        wants_check = wanted(history, m)
        if checked is not None and wants_check:
            pending = (g, state, m)
        else:
            record(g, state, m, alone(state) if wants_check else None)
    if pending is not None:  # the last generation's check
        g, state, m = pending
        record(g, state, m, alone(state))
    state = evaluation.local(state)
    stop = stopping.Stop(held[0] if held else "generations", len(history), held)
    to_tree = es_optimizer.unravel(opt)
    hits = np.flatnonzero(history.criterion_met)
    champ = champion(passes, check, to_tree) if passes is not None else None
    result = TrainResult(
        params=None,
        best_params=to_tree(state.best_solution),
        best_cost=float(state.best_fitness),
        mean=opt.es.get_mean(state),
        history=history,
        state=state,
        criterion_params=None if passes is None else to_tree(passes.params[0]),
        criterion_generation=int(hits[0]) + 1 if len(hits) else None,
        programs=dict(generation=step.source, check=getattr(check, "source", None),
                      checked=getattr(checked, "source", None)),
        stop=stop,
        champion=champ,
        passes=passes,
        final=task.final,
    )
    return result._replace(params=result.reported().params)


def champion(passes: Passes, check: Callable, to_tree: Callable) -> Champion | None:
    """The latest of ``passes`` that a check alone confirms: a pass from a check in a
    generation's batch is checked again alone (``check(flat) -> (met, metrics)``), and
    the check alone's metrics are the champion's. None when no pass is confirmed."""
    refuted = []
    for i in reversed(range(passes.size)):
        generation, flat, metrics = passes.at(i)
        if not passes.alone[i]:
            met, alone_metrics = evaluation.local(check(flat))
            if not bool(met):
                refuted.append(generation)
                continue
            metrics = {k: float(v) for k, v in alone_metrics.items()}
        return Champion(to_tree(flat), generation, metrics, tuple(sorted(refuted)))
    return None
