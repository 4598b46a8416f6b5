"""The training command's output files, from a :class:`jaxdmp.training.TrainResult`.

``result.json`` (the configuration, which parameters are reported and their metrics,
the final mean's metrics, the rollouts and seconds to the criterion),
``history.csv`` (one row per generation), ``best_params.npz`` (the reported
parameters, by pytree path), ``learning_curve.png``, and the task's own outputs
(``Task.save_outputs``) of the reported parameters. A run that met its task's
criterion reports its champion (:class:`jaxdmp.training.Champion`) unless told
otherwise.
"""

from __future__ import annotations

import csv
import json
import os
import sys
import threading

import jax
import numpy as np

from jaxdmp.es.names import LABELS
from jaxdmp.training import History, Jit, Task, TrainResult

HISTORY_HEADER = ("generation", "rollouts", "best_cost", "mean_cost", "sigma", "best_so_far",
                  "n_failed", "median_cost", "worst_cost", "n_tied_best", "criterion_met",
                  "criterion_passed", "wall_s")
# what result.json and the command's last line call each kind of reported parameters
REPORTED_LABELS = dict(champion="the champion", mean="the final mean", best="the best candidate")


def task_metrics(task: Task, params, compiler=None) -> dict[str, float]:
    """``task.metrics(params)`` as floats, compiled by ``compiler`` (default
    :class:`jaxdmp.training.Jit`; the command's program cache)."""
    fn = (compiler or Jit()).function(task.metrics, "metrics")
    return {k: float(v) for k, v in jax.device_get(fn(params)).items()}


def meets(task: Task, metrics: dict) -> bool | None:
    """Whether ``metrics`` meet the task's criterion (None for a task without one)."""
    if task.criterion is None:
        return None
    return bool(np.asarray(task.criterion({k: np.float64(v) for k, v in metrics.items()})))


def result_record(task: Task, result: TrainResult, config: dict, *, devices: int = 1,
                  processes: int = 1, startup: dict | None = None,
                  report: str | None = None, compiler=None) -> dict:
    """What ``result.json`` holds, for the parameters ``result.reported(report)``.

    ``metrics`` are the reported parameters' (the champion's: those of the check alone
    that it passed), ``reported_params`` says which they are ("champion", "mean",
    "best"), ``reported_generation`` where they come from and
    ``reported_meets_criterion`` whether they meet the task's criterion;
    ``final_mean_metrics`` and ``final_mean_meets_criterion`` describe the final
    CMA-ES mean; ``champion`` gives the champion's generation, how many generations
    passed the check, and the passes that a check alone refuted."""
    h = result.history
    popsize = config["popsize"]
    rep = result.reported(report)
    champ = result.champion
    if rep.name == "champion":
        metrics = dict(champ.metrics)
    else:
        metrics = task_metrics(task, rep.params, compiler)
    if rep.name == "mean":
        mean_metrics = metrics
    elif champ is not None and _same(champ.params, result.mean):
        mean_metrics = dict(champ.metrics)
    else:
        mean_metrics = task_metrics(task, result.mean, compiler)
    record = dict(config, generations=len(h), rollouts=len(h) * popsize,
                  best_cost=result.best_cost, wall_s=float(h.wall_s[-1]),
                  metrics=metrics, describe=task.describe,
                  reported_params=rep.name, reported_generation=rep.generation,
                  reported_meets_criterion=meets(task, metrics),
                  final_mean_metrics=mean_metrics,
                  final_mean_meets_criterion=meets(task, mean_metrics),
                  devices=devices, processes=processes,
                  startup=startup, stopped=dict(reason=result.stop.reason,
                                                generation=result.stop.generation,
                                                conditions=list(result.stop.conditions)))
    if task.criterion is not None:
        g = result.criterion_generation
        record["criterion_rollouts"] = result.criterion_rollouts(popsize)
        record["criterion_wall_s"] = None if g is None else float(h.wall_s[g - 1])
        passes = result.passes
        record["champion"] = None if champ is None else dict(
            generation=champ.generation, passes=0 if passes is None else passes.size,
            refuted=list(champ.refuted))
    return record


def _same(a, b) -> bool:
    """Whether two parameter pytrees hold the same numbers."""
    return all(np.array_equal(np.asarray(x), np.asarray(y))
               for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True))


def summary_line(record: dict) -> str:
    """What the command's last line says of the reported parameters: which they are,
    whether they meet the task's criterion, and where the champion is when it is not
    what was reported."""
    name, g = record["reported_params"], record["reported_generation"]
    text = f"reported {REPORTED_LABELS[name]} (generation {g})"
    meets_ = record["reported_meets_criterion"]
    if meets_ is None:  # a task without a criterion
        return text
    text += ", which meets the criterion" if meets_ else ", which does not meet the criterion"
    champ = record.get("champion")
    if champ is not None and name != "champion":
        text += f" (the champion is generation {champ['generation']})"
    elif champ is None and record.get("criterion_rollouts") is None:
        text += " (no generation met it)"
    elif champ is None:
        text += " (no check alone confirmed the generations that passed in a batch)"
    return text


def write_history(history: History, popsize: int, path: str) -> None:
    """``history.csv``: one row per generation (:data:`HISTORY_HEADER`);
    ``criterion_passed`` is 1 or 0 for a generation whose parameters were checked, empty
    for one that was not."""
    gen = history.generation
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(HISTORY_HEADER)
        for i in range(len(history)):
            passed = int(history.passed[i])
            w.writerow([i + 1, (i + 1) * popsize]
                       + [float(a[i]) for a in gen]
                       + [float(history.criterion_met[i]), "" if passed < 0 else passed,
                          float(history.wall_s[i])])


def write_params(params, path: str) -> None:
    """``best_params.npz``: each leaf under its pytree path ("params" for a bare array)."""
    leaves = jax.tree_util.tree_flatten_with_path(params)[0]
    np.savez(path, **{jax.tree_util.keystr(p).strip("[]'.") or "params": np.asarray(x)
                      for p, x in leaves})


def read_params(path: str, template):
    """The parameters in a ``best_params.npz`` (:func:`write_params`), as a pytree like
    ``template`` (a task's ``x0``) with its dtypes."""
    leaves, tree = jax.tree_util.tree_flatten_with_path(template)
    with np.load(path) as saved:
        return jax.tree.unflatten(tree, [
            np.asarray(saved[jax.tree_util.keystr(p).strip("[]'.") or "params"],
                       np.asarray(x).dtype) for p, x in leaves])


def write_outputs(out: str, task: Task, result: TrainResult, config: dict, **record) -> dict:
    """Write every output file to ``out``, of the parameters ``result.reported(report)``;
    returns the ``result.json`` record. ``record``: :func:`result_record`'s keywords
    (devices, processes, startup, report, compiler: the program cache, which also
    compiles the task's own outputs' programs) and ``video``, the task's video format
    ("mp4", "gif" or "none")."""
    video = record.pop("video", "mp4")
    params = result.reported(record.get("report")).params
    # the task's own outputs (its episode, plot and video: mostly rendering, which
    # releases the GIL) in a thread, beside the record, the history and the curve
    task_outputs = _Background(task.save_outputs, params, out,
                               record.get("compiler") or Jit(), video=video) \
        if task.save_outputs is not None else None
    r = result_record(task, result, config, **record)
    with open(os.path.join(out, "result.json"), "w") as f:
        json.dump(r, f, indent=2)
    write_history(result.history, config["popsize"], os.path.join(out, "history.csv"))
    write_params(params, os.path.join(out, "best_params.npz"))
    plot_learning_curve(result.history, config["popsize"],
                        os.path.join(out, "learning_curve.png"),
                        title=f"{config['env']}: "
                              f"{LABELS[config.get('optimizer', 'cma_es')]}, "
                              f"lambda = {config['popsize']}")
    if task_outputs is not None:
        task_outputs.result()
    return r


class _Background:
    """``fn(*args, **kwargs)`` started in a daemon thread; :meth:`result` waits for it
    and returns its value or raises its exception."""

    def __init__(self, fn, *args, **kwargs):
        self._out = {}

        def run():
            try:
                self._out["value"] = fn(*args, **kwargs)
            except BaseException as exc:  # handed to the caller by result()
                self._out["error"] = exc

        self._thread = threading.Thread(target=run, name="jaxdmp-outputs", daemon=True)
        self._thread.start()

    def result(self):
        self._thread.join()
        if "error" in self._out:
            raise self._out["error"]
        return self._out["value"]


def plot_learning_curve(history: History, popsize: int, path: str, title: str = "") -> None:
    """The best cost so far and each generation's best, against rollouts (skipped,
    with a line on stderr, without matplotlib: the plot extra)."""
    try:
        from matplotlib.figure import Figure  # no pyplot: matplotlib's backend stays as it is
    except ImportError:
        print(f"no matplotlib: {path} skipped (pip install 'jaxdmp[plot]')", file=sys.stderr)
        return

    best, so_far = history.generation.best_cost, history.generation.best_so_far
    x = popsize * np.arange(1, len(history) + 1)
    fig = Figure(figsize=(6, 3.6))
    ax = fig.subplots()
    ax.plot(x, so_far, label="best so far")
    ax.plot(x, best, ".", ms=3, alpha=0.6, label="generation best")
    ax.set_xlabel("rollouts")
    ax.set_ylabel("cost")
    if np.all(best > 0) and np.all(so_far > 0):
        ax.set_yscale("log")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
