"""When a run stops: pycma's numerical stop conditions, and the task's criterion.

Each condition is computed on the host after a generation, from the run's
:class:`jaxdmp.training.History` and the CMA-ES state, with pycma 4.x's definitions
and default tolerances (``cma.CMAOptions``; ``n`` parameters, population ``lam``):

* ``tolx``: every coordinate's standard deviation ``sigma sqrt(C_ii)`` and every
  entry of ``sigma |p_c|`` below ``tolx`` (1e-11);
* ``tolfun``: this generation's cost range (worst minus best) and the range of the
  generations' best costs over the last ``floor(10 + 30 n / lam)`` generations below
  ``tolfun`` (1e-11);
* ``tolstagnation``: no improvement for ``tolstagnation`` generations (default
  ``int(100 + 100 n^1.5 / lam)``), read as pycma does: past ``n (5 + 100 / lam)``
  generations and at least 500, with the best cost last improved more than
  ``tolstagnation / 2`` generations ago, the medians of the recent best and median
  costs (sampled every fifth generation) no lower than those of the period before;
* ``conditioncov``: the covariance matrix's condition number above 1e14;

  for the other optimizers (:mod:`jaxdmp.es.strategies`), ``tolx`` reads each
  coordinate's standard deviation from their state (and skips ``p_c`` where there is
  none), and ``conditioncov`` their covariance (diagonal for SNES, PGPE, OpenAI-ES);
* ``flatfitness``: more than ``tolflatfitness`` (1) generations in a row whose best
  cost equals the cost ranked ``int(0.75 lam)`` (three quarters of the population tie
  with the best: the cost cannot rank them);
* ``criterion``: the task's criterion is met (:class:`jaxdmp.training.Task`).

:func:`holding` says which hold; :func:`jaxdmp.train` stops at the end of the first
generation at which one of those it was asked to stop on holds.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from jaxdmp.es import strategies

NUMERICAL = ("tolx", "tolfun", "tolstagnation", "conditioncov", "flatfitness")
CONDITIONS = ("criterion",) + NUMERICAL


class Tolerances(NamedTuple):
    """pycma's default tolerances (``tolstagnation`` None: its formula)."""

    tolx: float = 1e-11
    tolfun: float = 1e-11
    tolstagnation: int | None = None
    conditioncov: float = 1e14
    tolflatfitness: int = 1


PYCMA = Tolerances()


class Stop(NamedTuple):
    """Why a run ended.

    Attributes
    ----------
    reason : the first of ``conditions`` in :data:`CONDITIONS`' order, or
        "generations" when the run used all its generations
    generation : generations run (1-based: the generation at whose end it stopped)
    conditions : every condition asked for that held then
    """

    reason: str
    generation: int
    conditions: tuple[str, ...] = ()


def parse(stop_on) -> tuple[str, ...]:
    """``stop_on`` (a name, a comma-separated string, or names; "none": none; "pycma":
    every numerical condition) -> the conditions, in :data:`CONDITIONS`' order.

    Raises
    ------
    ValueError : an unknown name
    """
    if stop_on is None:
        return ()
    names = stop_on.split(",") if isinstance(stop_on, str) else list(stop_on)
    out = set()
    for name in (n.strip() for n in names):
        if name == "none":
            continue
        if name == "pycma":
            out.update(NUMERICAL)
        elif name in CONDITIONS:
            out.add(name)
        else:
            raise ValueError(f"stop_on: unknown condition {name!r}; known: "
                             f"{', '.join(CONDITIONS)}, pycma (all but criterion), none")
    return tuple(c for c in CONDITIONS if c in out)


def tolstagnation(n: int, lam: int) -> int:
    """pycma's default ``tolstagnation``: ``int(100 + 100 n^1.5 / lam)``."""
    return int(100 + 100 * n**1.5 / lam)


def holding(history, state, *, conditions: tuple[str, ...], lam: int,
            tol: Tolerances = PYCMA) -> tuple[str, ...]:
    """Which of ``conditions`` hold after the last generation of ``history``.

    Parameters
    ----------
    history : :class:`jaxdmp.training.History` of the run so far (at least one row)
    state : the optimizer's state after that generation (NumPy or JAX arrays; CMA-ES's
        ``std``, ``C`` (n, n) and ``p_c`` (n,), or another strategy's
        (:func:`jaxdmp.es.strategies.coordinate_std`))
    conditions : names from :data:`CONDITIONS`
    lam : the population size
    """
    if not len(history):
        return ()
    out = []
    for name in conditions:
        if name == "criterion":
            held = bool(history.criterion_met[-1])
        else:
            held = _NUMERICAL[name](history, state, lam, tol)
        if held:
            out.append(name)
    return tuple(out)


def _n_params(state) -> int:
    return len(strategies.coordinate_std(state))


def _tolx(history, state, lam, tol) -> bool:
    if not np.all(strategies.coordinate_std(state) < tol.tolx):
        return False
    if not hasattr(state, "p_c"):  # the CMA-ES family also checks its evolution path
        return True
    sigma = float(np.asarray(state.std))
    return bool(np.all(sigma * np.abs(np.asarray(state.p_c, np.float64)) < tol.tolx))


def _tolfun(history, state, lam, tol) -> bool:
    g = history.generation
    n = _n_params(state)
    window = int(10 + 30 * n / lam)
    best = np.asarray(g.best_cost[-window:], np.float64)
    current = float(g.worst_cost[-1]) - float(g.best_cost[-1])
    return bool(current < tol.tolfun and np.ptp(best) < tol.tolfun)


def _tolstagnation(history, state, lam, tol) -> bool:
    n = _n_params(state)
    t = tol.tolstagnation or tolstagnation(n, lam)
    g = history.generation
    count = len(history)
    best_so_far = np.asarray(g.best_so_far, np.float64)
    last_better = int(np.flatnonzero(np.diff(best_so_far, prepend=np.inf) < 0)[-1]) + 1 \
        if np.any(np.isfinite(best_so_far)) else 0
    # pycma keeps the best and median of every fifth generation, the newest first
    hist_best = np.asarray(g.best_cost, np.float64)[4::5][::-1]
    hist_median = np.asarray(g.median_cost, np.float64)[4::5][::-1]
    k = int(max(t / 10, len(hist_best) / 10))
    if k > count or not (count > n * (5 + 100 / lam) and count - last_better > t / 2
                         and len(hist_best) > 100 and 2 * k < len(hist_best)):
        return False
    return bool(np.median(hist_median[:k]) >= np.median(hist_median[k:2 * k])
                and np.median(hist_best[:k]) >= np.median(hist_best[k:2 * k]))


def _conditioncov(history, state, lam, tol) -> bool:
    eig = np.linalg.eigvalsh(strategies.covariance(state))
    if not np.all(np.isfinite(eig)):
        return True
    return bool(eig[0] <= 0 or eig[-1] / eig[0] > tol.conditioncov)


def _flatfitness(history, state, lam, tol) -> bool:
    flat = np.asarray(history.generation.n_tied_best) > int(0.75 * lam)
    run = 0
    for f in flat[::-1]:
        if not f:
            break
        run += 1
    return run > tol.tolflatfitness


_NUMERICAL = dict(tolx=_tolx, tolfun=_tolfun, tolstagnation=_tolstagnation,
                  conditioncov=_conditioncov, flatfitness=_flatfitness)
