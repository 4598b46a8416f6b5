"""Tasks for the training command: a parameter template, a cost and metrics.

A :class:`Task` is what ``jaxdmp-train --env NAME`` optimises: pure JAX functions of
one candidate parameter pytree, which the optimizer vmaps over a population. Tasks
are registered by name; environments that need MuJoCo register lazily, by module
path, so that the DMP library itself never imports MuJoCo.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import importlib.metadata
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp

import jaxdmp
from jaxdmp.toy import TAU, toy_signal

# What a run can report: its champion (the latest parameters that met the criterion),
# the final CMA-ES mean, or the best candidate (jaxdmp.training.TrainResult.reported).
REPORTS = ("champion", "mean", "best")


@dataclasses.dataclass(frozen=True)
class Task:
    """An optimisation problem over DMP parameters.

    Attributes
    ----------
    name : registry name
    x0 : pytree of arrays, the initial parameters (the mean CMA-ES starts from)
    cost : ``cost(x) -> scalar``, lower is better; pure JAX (vmapped, jitted); or an
        :class:`jaxdmp.optimize.StochasticCost` ``cost(x, key)``
    metrics : ``metrics(x) -> dict[str, scalar]``, reported for the best parameters
    sigma : default initial step size (exploration rate)
    describe : one line for logs and result.json
    save_outputs : optional ``save_outputs(x, out_dir) -> list[str]`` for extra files
        (trajectory plots, videos) written at the end of training
    criterion : optional ``criterion(metrics) -> bool``, the task's success test, checked
        on the parameters that ``final`` names; training records the first rollout
        count at which they pass it, and keeps the latest that did as the run's
        champion, which it reports
    final : which parameters the criterion checks, and the run reports when no
        champion exists: "best" (the best candidate evaluated) or "mean" (the CMA-ES
        mean, the robust choice for stochastic costs)
    episodes : optional :class:`jaxdmp.optimize.Episodes` that ``cost`` and
        ``metrics`` are made of; given one, training runs each criterion check's
        episodes in the next generation's batch (:func:`jaxdmp.train`)
    """

    name: str
    x0: Any
    cost: Callable
    metrics: Callable
    sigma: float
    describe: str = ""
    save_outputs: Callable | None = None
    criterion: Callable | None = None
    final: str = "best"
    episodes: Any = None


# --- the report's toy task (section IV.A.2) -----------------------------------------

TOY_DMP = jaxdmp.RhythmicDMP(n_basis=20, alpha_z=4.0, beta_z=1.0)


def toy_task(horizon: float = 2.0, dt: float = 5e-3, init: str = "imitation",
             key: jax.Array | None = None) -> Task:
    """Report IV.A.2: ``J = sum_n 1 (y* - y)^2 + 0.1 (dy* - dy)^2`` over the rollout.

    The rhythmic DMP (K = 20, alpha_z = 4, beta_z = 1, tau = 1/(2 pi)) starts at rest
    at y = 0 and runs ``horizon`` seconds with RK4 at ``dt``; the sum runs over its
    ``horizon / dt + 1`` samples. Parameters: the 20 weights, shape (1, 20). ``init``:
    "imitation" starts from the LWR fit of one period (report eqs. 6-7), "random"
    from normal weights with the fit's spread.
    """
    n_steps = round(horizon / dt)
    t_demo = jnp.arange(200) / 200.0
    y, yd, ydd = toy_signal(t_demo)
    fitted = jaxdmp.fit(TOY_DMP, t_demo, y[:, None], yd[:, None], ydd[:, None], method="lwr",
                        tau=float(TAU))
    if init == "random":
        key = jax.random.key(0) if key is None else key
        x0 = jnp.std(fitted.weights) * jax.random.normal(key, fitted.weights.shape)
    elif init == "imitation":
        x0 = fitted.weights
    else:
        raise ValueError(f"init must be 'imitation' or 'random'; got {init!r}")
    target_y, target_yd, _ = toy_signal(jnp.arange(n_steps + 1) * dt)

    def trajectory(w):
        p = fitted._replace(weights=w)
        state0 = jaxdmp.initial_state(TOY_DMP, p, y=jnp.zeros(1))
        return jaxdmp.rollout(TOY_DMP, p, n_steps=n_steps, dt=dt, method="rk4", state0=state0)

    def errors(w):
        traj = trajectory(w)
        return traj.y[:, 0] - target_y, traj.yd[:, 0] - target_yd

    def cost(w):
        ey, eyd = errors(w)
        return jnp.sum(ey**2) + 0.1 * jnp.sum(eyd**2)

    def metrics(w):
        ey, eyd = errors(w)
        return {"cost": cost(w), "rmse_y": jnp.sqrt(jnp.mean(ey**2)),
                "rmse_yd": jnp.sqrt(jnp.mean(eyd**2))}

    return Task(name="toy", x0=x0, cost=cost, metrics=metrics, sigma=0.5,
                describe=f"toy rhythmic fit by RL, {n_steps} RK4 steps of {dt} s, init={init}")


class TaskFilesError(OSError):
    """A task that cannot be built from its files (a model file that is missing or
    does not load); the message names the file and says why."""


ENTRY_POINTS = "jaxdmp.tasks"  # the entry-point group of installed task factories
_REGISTRY: dict[str, Callable[..., Task] | str] = {"toy": toy_task,
                                                   "viapoint": "jaxdmp.viapoint:make_task"}


def _installed() -> dict[str, str]:
    """``{name: "module:function"}`` of the installed packages' task entry points
    (read once per process: scanning the installed packages' metadata takes 15 ms)."""
    return dict(_entry_points())


@functools.cache
def _entry_points() -> tuple[tuple[str, str], ...]:
    return tuple((ep.name, ep.value)
                 for ep in importlib.metadata.entry_points(group=ENTRY_POINTS))


def register(name: str, factory: Callable[..., Task] | str) -> None:
    """Register a task factory, or a ``"module:function"`` path imported on first use,
    in this process (it takes precedence over an installed task of the same name)."""
    _REGISTRY[name] = factory


def names() -> list[str]:
    """Every task name: the installed entry points and the registered ones."""
    return sorted(set(_installed()) | set(_REGISTRY))


def _factory(name: str) -> Callable[..., Task] | str:
    if name in _REGISTRY:
        return _REGISTRY[name]
    installed = _installed()
    if name not in installed:
        raise ValueError(f"unknown env {name!r}; known: {', '.join(names())}")
    return installed[name]


def source_packages() -> tuple[str, ...]:
    """The top-level packages that define the known tasks (``jaxdmp`` first): the
    program cache's digest covers their source."""
    out = ["jaxdmp"]
    for name in names():
        f = _factory(name)
        module = f.split(":")[0] if isinstance(f, str) else getattr(
            getattr(f, "func", f), "__module__", "jaxdmp")
        top = module.split(".")[0]
        if top not in out:
            out.append(top)
    return tuple(out)


def make(name: str, **kwargs) -> Task:
    """Create a task by name; an unknown name raises a ValueError listing the known, a
    task whose files do not load a :class:`TaskFilesError`."""
    factory = _factory(name)
    if isinstance(factory, str):
        module, attr = factory.split(":")
        factory = getattr(importlib.import_module(module), attr)
    return factory(**kwargs)
