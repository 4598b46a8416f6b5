"""The training command's output files, from a :class:`jaxdmp.training.TrainResult`.

``result.json`` (the configuration, the reported parameters' metrics, the rollouts
and seconds to the criterion), ``history.csv`` (one row per generation),
``best_params.npz`` (the reported parameters, by pytree path),
``learning_curve.png``, and the task's own outputs (``Task.save_outputs``).
"""

from __future__ import annotations

import csv
import json
import os
import sys

import jax
import numpy as np

from jaxdmp import programs, staged, strategies
from jaxdmp.tasks import Task
from jaxdmp.training import History, TrainResult

HISTORY_HEADER = ("generation", "rollouts", "best_cost", "mean_cost", "sigma", "best_so_far",
                  "n_failed", "median_cost", "worst_cost", "n_tied_best", "criterion_met",
                  "wall_s")


def task_metrics(task: Task, params, config: dict) -> dict[str, float]:
    """``task.metrics(params)`` as floats, its programs through the program cache."""
    key = dict(env=config["env"], init=config["init"], physics=config.get("physics"),
               feedback=config.get("feedback", "none"))
    name = f"metrics-{config['env']}"
    if isinstance(task.metrics, staged.Staged):
        fn = programs.cached_staged(task.metrics, name=name, key=key)
    else:
        fn = programs.cached_jit(task.metrics, name=name, key=key)
    return {k: float(v) for k, v in jax.device_get(fn(params)).items()}


def result_record(task: Task, result: TrainResult, config: dict, *, devices: int = 1,
                  processes: int = 1, startup: dict | None = None) -> dict:
    """What ``result.json`` holds."""
    h = result.history
    popsize = config["popsize"]
    record = dict(config, generations=len(h), rollouts=len(h) * popsize,
                  best_cost=result.best_cost, wall_s=float(h.wall_s[-1]),
                  metrics=task_metrics(task, result.params, config), describe=task.describe,
                  reported_params=task.final, devices=devices, processes=processes,
                  startup=startup, stopped=dict(reason=result.stop.reason,
                                                generation=result.stop.generation,
                                                conditions=list(result.stop.conditions)))
    if task.criterion is not None:
        g = result.criterion_generation
        record["criterion_rollouts"] = result.criterion_rollouts(popsize)
        record["criterion_wall_s"] = None if g is None else float(h.wall_s[g - 1])
    return record


def write_history(history: History, popsize: int, path: str) -> None:
    """``history.csv``: one row per generation (:data:`HISTORY_HEADER`)."""
    gen = history.generation
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(HISTORY_HEADER)
        for i in range(len(history)):
            w.writerow([i + 1, (i + 1) * popsize]
                       + [float(a[i]) for a in gen]
                       + [float(history.criterion_met[i]), float(history.wall_s[i])])


def write_params(params, path: str) -> None:
    """``best_params.npz``: each leaf under its pytree path ("params" for a bare array)."""
    leaves = jax.tree_util.tree_flatten_with_path(params)[0]
    np.savez(path, **{jax.tree_util.keystr(p).strip("[]'.") or "params": np.asarray(x)
                      for p, x in leaves})


def write_outputs(out: str, task: Task, result: TrainResult, config: dict, **record) -> dict:
    """Write every output file to ``out``; returns the ``result.json`` record.
    ``record``: :func:`result_record`'s keywords (devices, processes, startup)."""
    r = result_record(task, result, config, **record)
    with open(os.path.join(out, "result.json"), "w") as f:
        json.dump(r, f, indent=2)
    write_history(result.history, config["popsize"], os.path.join(out, "history.csv"))
    write_params(result.params, os.path.join(out, "best_params.npz"))
    plot_learning_curve(result.history, config["popsize"],
                        os.path.join(out, "learning_curve.png"),
                        title=f"{config['env']}: "
                              f"{strategies.LABELS[config.get('optimizer', 'cma_es')]}, "
                              f"lambda = {config['popsize']}")
    if task.save_outputs is not None:
        task.save_outputs(result.params, out)
    return r


def plot_learning_curve(history: History, popsize: int, path: str, title: str = "") -> None:
    """The best cost so far and each generation's best, against rollouts (skipped,
    with a line on stderr, without matplotlib: the plot extra)."""
    try:
        import matplotlib
    except ImportError:
        print(f"no matplotlib: {path} skipped (pip install 'jaxdmp[plot]')", file=sys.stderr)
        return

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    best, so_far = history.generation.best_cost, history.generation.best_so_far
    x = popsize * np.arange(1, len(history) + 1)
    fig, ax = plt.subplots(figsize=(6, 3.6))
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
    plt.close(fig)
