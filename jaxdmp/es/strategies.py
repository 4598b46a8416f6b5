"""The optimizers behind ``--optimizer``: evosax's evolution strategies and the DMP
literature's reward-weighted updaters, all as evosax strategies (``init``, ``ask``,
``tell``), so that every one runs inside the same jitted generation, sharding and
checkpoints as CMA-ES.

========== ============================================================================
name       strategy and its settings
========== ============================================================================
cma_es     evosax ``CMA_ES`` with pycma's constants (:mod:`jaxdmp.es.optimizer`), the default
sep_cma_es evosax ``Sep_CMA_ES`` (Ros & Hansen 2008), evosax's defaults
snes       evosax ``SNES`` (Schaul et al. 2011): utilities, ``eta_mu = 1``,
           ``eta_sigma = (3 + ln n) / (5 sqrt n)`` (the paper's)
pgpe       evosax ``PGPE`` (Sehnke et al. 2010) with ClipUp (Toklu et al. 2020):
           centred ranks, symmetric sampling, ``std_lr = 0.1``, ``std_max_change = 0.2``,
           ClipUp's ``max_speed = sigma`` and ``lr = max_speed / 2`` (its rule)
openai_es  evosax ``Open_ES`` (Salimans et al. 2017): centred ranks, antithetic
           sampling, a fixed ``sigma`` and Adam with the paper's ratio
           ``lr = sigma / 2`` (0.01 at 0.02)
pibb       :class:`~jaxdmp.es.reward_weighted.RewardWeighted`, PI^BB weights
           ``exp(-h (J - min J) / (max J - min J))``, h = 10 (Stulp & Sigaud 2013)
cem        ``RewardWeighted``, weight 1/mu on the mu best (mu = lambda / 2)
rank       ``RewardWeighted``, CMA-ES-style weights ``ln(mu + 1/2) - ln i`` on the
           mu best (mu = lambda / 2)
========== ============================================================================

The reward-weighted updaters are :mod:`jaxdmp.es.reward_weighted`'s. evosax is
imported when a strategy is built (see :mod:`jaxdmp.es.optimizer`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxdmp.es.names import DEFAULT, EVEN_POPSIZE, LABELS, NAMES  # noqa: F401
from jaxdmp.es.optimizer import Optimizer, cma_es, validate_setup


def build(name: str, x0, *, sigma: float, popsize: int | None = None, **options) -> Optimizer:
    """The optimizer ``name`` (:data:`NAMES`) for a parameter template ``x0``, initial
    step size ``sigma`` and population size ``popsize`` (default pycma's); ``options`` go to
    :class:`~jaxdmp.es.reward_weighted.RewardWeighted` (``covariance``, ``structure``,
    ``blocks``) or replace its ``Params`` fields (``eliteness``, ``covar_decay``, ``learning_rate``,
    ``std_min``, ``std_max``). CMA-ES is :func:`jaxdmp.es.optimizer.cma_es`."""
    if name not in NAMES:
        raise ValueError(f"optimizer must be one of {', '.join(NAMES)}; got {name!r}")
    if name == "cma_es":
        return cma_es(x0, sigma=sigma, popsize=popsize, **options)
    popsize = validate_setup(x0, sigma, popsize)
    if name in EVEN_POPSIZE and popsize % 2:
        raise ValueError(f"{name} samples in antithetic pairs: popsize must be even; "
                         f"got {popsize}")
    sigma = jnp.asarray(sigma, jnp.result_type(float))
    if name in ("pibb", "cem", "rank"):
        from jaxdmp.es.reward_weighted import BaseParams, Params, RewardWeighted  # evosax

        fields = set(Params.__dataclass_fields__) - set(BaseParams.__dataclass_fields__)
        settings = {k: options.pop(k) for k in list(options) if k in fields}
        es = RewardWeighted(popsize, x0, weighting=name, **options)
        params = es.default_params.replace(std_init=sigma, **settings)
        params = jax.tree.map(lambda a: jnp.asarray(a, sigma.dtype), params)
        return Optimizer(es, params)
    if options:
        raise TypeError(f"{name} takes no options; got {sorted(options)}")
    from evosax.algorithms import PGPE, SNES, Open_ES, Sep_CMA_ES  # on first use: see above
    from evosax.core.optimizer import clipup
    if name == "sep_cma_es":
        es = Sep_CMA_ES(popsize, x0)
        return Optimizer(es, es.default_params.replace(std_init=sigma))
    if name == "snes":
        es = SNES(popsize, x0)
        return Optimizer(es, es.default_params.replace(std_init=sigma))
    if name == "pgpe":
        es = PGPE(popsize, x0, optimizer=clipup(learning_rate=float(sigma) / 2,
                                                max_velocity=float(sigma)))
        return Optimizer(es, es.default_params.replace(std_init=sigma))
    es = Open_ES(popsize, x0, optimizer=optax.adam(float(sigma) / 2),
                 std_schedule=optax.constant_schedule(float(sigma)))
    return Optimizer(es, es.default_params)


def coordinate_std(state) -> np.ndarray:
    """Each coordinate's standard deviation (n,) in a strategy's state: CMA-ES's
    ``sigma sqrt(C_ii)``, Sep-CMA-ES's ``sigma sqrt(C_i)``, a reward-weighted
    updater's ``sqrt(covariance_ii)``, or SNES's, PGPE's and OpenAI-ES's ``std``."""
    if hasattr(state, "covariance"):
        return np.sqrt(np.abs(np.diag(np.asarray(state.covariance, np.float64))))
    std = np.asarray(state.std, np.float64)
    if hasattr(state, "C"):
        c = np.asarray(state.C, np.float64)
        c = np.diag(c) if c.ndim == 2 else c
        return std * np.sqrt(np.abs(c))
    return np.broadcast_to(std, np.shape(state.mean)[-1:])


def covariance(state) -> np.ndarray:
    """The search distribution's covariance (n, n), up to CMA-ES's sigma^2: ``C``
    (diagonal for Sep-CMA-ES), a reward-weighted updater's covariance, or ``diag(std^2)``."""
    if hasattr(state, "covariance"):
        return np.asarray(state.covariance, np.float64)
    if hasattr(state, "C"):
        c = np.asarray(state.C, np.float64)
        return c if c.ndim == 2 else np.diag(c)
    return np.diag(coordinate_std(state) ** 2)
