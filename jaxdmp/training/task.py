"""The task protocol: what a training run optimises and how it is evaluated.

A :class:`Task` is a parameter template, a cost and metrics (each an
:class:`jaxdmp.es.Evaluator`, which says how it runs over a population: keyed, in
chunks, with a host stage), a criterion, which parameters are checked and reported
without a champion, and the key under which the training command may keep its
compiled programs. The training loop reads these declarations and nothing else about
a task.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

from jaxdmp.es.evaluation import Episodes, Evaluator

# What a run can report: its champion (the latest parameters that met the criterion),
# the final CMA-ES mean, or the best candidate (jaxdmp.training.TrainResult.reported).
REPORTS = ("champion", "mean", "best")
FINALS = ("best", "mean")


@dataclasses.dataclass(frozen=True)
class Task:
    """An optimisation problem over DMP parameters.

    Attributes
    ----------
    name : registry name
    x0 : pytree of arrays, the initial parameters (the mean CMA-ES starts from)
    cost : ``cost(x) -> scalar``, lower is better, as an :class:`jaxdmp.es.Evaluator`
        (a plain function becomes ``Evaluator(cost)``; :func:`jaxdmp.es.stochastic` for
        ``cost(x, key)``, :func:`jaxdmp.es.staged` for one with a host stage)
    metrics : ``metrics(x) -> dict[str, scalar]``, as an Evaluator (a plain function
        too), the task's description of a candidate
    sigma : default initial step size (exploration rate)
    describe : one line for logs and result.json
    save_outputs : optional ``save_outputs(x, out_dir, compiler, video="mp4") ->
        list[str]`` for extra files (trajectory plots, videos) written at the end of
        training; ``compiler`` (:class:`jaxdmp.training.Jit`, or the command's program
        cache) compiles what it runs: ``compiler.function(evaluator, part)``; ``video``:
        "mp4", "gif" or "none" (no video)
    criterion : optional ``criterion(metrics) -> bool``, the task's success test,
        checked on the parameters that ``final`` names; training records the first
        rollout count at which they pass it, and keeps the latest that did as the
        run's champion, which it reports
    final : which parameters the criterion checks, and the run reports when no
        champion exists: "best" (the best candidate evaluated) or "mean" (the CMA-ES
        mean, the robust choice for stochastic costs)
    episodes : optional :class:`jaxdmp.es.Episodes` that ``cost`` and ``metrics`` are
        made of; given one, training runs each criterion check's episodes in the next
        generation's batch (:func:`jaxdmp.train`)
    cache_key : what the task's functions close over beyond its options (its model,
        gait, episode settings), as a value whose ``repr`` identifies it, under which
        the training command keeps its compiled programs; None: it keeps none (a task
        whose code the command's digest does not cover, a user's own, say)
    """

    name: str
    x0: Any
    cost: Evaluator | Callable
    metrics: Evaluator | Callable
    sigma: float
    describe: str = ""
    save_outputs: Callable | None = None
    criterion: Callable | None = None
    final: str = "best"
    episodes: Episodes | None = None
    cache_key: Any = None

    def __post_init__(self):
        object.__setattr__(self, "cost", Evaluator.of(self.cost))
        object.__setattr__(self, "metrics", Evaluator.of(self.metrics))
        if self.final not in FINALS:
            raise ValueError(f"Task.final must be one of {FINALS}; got {self.final!r}")
