"""The DMP literature's reward-weighted updaters (PI^BB, CEM, rank weighting) as one
evosax strategy, :class:`RewardWeighted` (:mod:`jaxdmp.es.strategies` builds it by
name: ``pibb``, ``cem``, ``rank``).

They follow dmpbbo's ``bbo/updaters.py``: the mean is the weighted average of the
samples, and the covariance is adapted from the weighted samples
(``covariance="adapt"``, with a low-pass ``learning_rate``), decayed by
``covar_decay**2`` per generation (``"decay"``) or kept (``"fixed"``); it can be full,
diagonal or one block per DoF (``structure``), with bounds on its diagonal.

This module subclasses evosax's classes, so importing it imports
``evosax.algorithms``, which starts JAX's backends (see :mod:`jaxdmp.es.optimizer`).
"""

from __future__ import annotations

from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np
from evosax.algorithms.distribution_based.base import DistributionBasedAlgorithm
from evosax.algorithms.distribution_based.base import Params as BaseParams
from evosax.algorithms.distribution_based.base import State as BaseState
from flax import struct

Weighting = Literal["pibb", "cem", "rank"]
Covariance = Literal["adapt", "decay", "fixed"]
Structure = Literal["full", "diagonal", "block"]


@struct.dataclass
class State(BaseState):
    """A :class:`RewardWeighted` search distribution: N(mean, covariance).

    mean : (n,); covariance : (n, n), absolute (sigma included); std : the RMS of the
    coordinates' standard deviations, ``sqrt(mean(diag covariance))`` (reported as sigma)
    """

    mean: jax.Array
    covariance: jax.Array
    std: jax.Array


@struct.dataclass
class Params(BaseParams):
    """:class:`RewardWeighted`'s traced settings.

    std_init : initial standard deviation of every coordinate (sigma)
    eliteness : PI^BB's h, or the number mu of samples that CEM and rank weighting keep
    covar_decay : ``covariance="decay"`` multiplies the covariance by its square
    learning_rate : ``covariance="adapt"``: ``C = (1 - lr) C + lr C_samples``
    std_min, std_max : bounds on each coordinate's standard deviation after an update
        (0 and inf: none)
    """

    std_init: jax.Array
    eliteness: jax.Array
    covar_decay: jax.Array
    learning_rate: jax.Array
    std_min: jax.Array
    std_max: jax.Array


def reward_weights(costs: jax.Array, weighting: Weighting, eliteness) -> jax.Array:
    """Sample weights (lambda,) summing to 1 from costs (lambda,); lower cost, more weight.

    pibb : ``exp(-h (J - min J) / (max J - min J))`` (all equal when the costs are)
    cem : ``1 / mu`` on the mu lowest costs, 0 elsewhere
    rank : ``ln(mu + 1/2) - ln i`` for the i-th lowest cost (i = 1..mu), 0 elsewhere
    A NaN or infinite cost gets weight 0 (and ranks last).
    """
    finite = jnp.isfinite(costs)
    if weighting == "pibb":
        lo = jnp.min(jnp.where(finite, costs, jnp.inf))
        hi = jnp.max(jnp.where(finite, costs, -jnp.inf))
        span = hi - lo
        norm = jnp.where(span > 0, (costs - lo) / jnp.where(span > 0, span, 1.0), 0.0)
        w = jnp.exp(-eliteness * norm)
    else:
        order = jnp.argsort(jnp.where(finite, costs, jnp.inf))
        rank = jnp.zeros(costs.shape, jnp.int32).at[order].set(jnp.arange(costs.shape[0]))
        kept = rank < eliteness
        if weighting == "cem":
            w = jnp.where(kept, 1.0, 0.0)
        elif weighting == "rank":
            w = jnp.where(kept, jnp.log(eliteness + 0.5) - jnp.log(rank + 1.0), 0.0)
        else:
            raise ValueError(f"weighting must be 'pibb', 'cem' or 'rank'; got {weighting!r}")
    w = jnp.where(finite, w, 0.0).astype(costs.dtype)
    return w / jnp.maximum(jnp.sum(w), jnp.finfo(costs.dtype).tiny)


def default_blocks(solution) -> tuple[int, ...]:
    """One covariance block per DoF: the rows of a 2-D parameter array (n_dofs, K),
    otherwise one block per leaf of the parameter pytree."""
    leaves = jax.tree.leaves(solution)
    if len(leaves) == 1 and np.ndim(leaves[0]) == 2:
        rows, k = np.shape(leaves[0])
        return (k,) * rows
    return tuple(int(np.size(x)) for x in leaves)


class RewardWeighted(DistributionBasedAlgorithm):
    """Reward-weighted averaging (PI^BB, CEM, rank weighting) with covariance decay or
    adaptation, as an evosax strategy.

    Its defaults (:attr:`default_params`): h = 10 for PI^BB (dmpbbo's and Stulp & Sigaud's),
    mu = lambda / 2 for CEM and rank weighting (CMA-ES's), and dmpbbo's
    ``covar_decay = 0.8`` and ``learning_rate = 1``.

    Parameters
    ----------
    population_size : lambda
    solution : a parameter pytree (its shape; e.g. DMP weights (n_dofs, K))
    weighting : "pibb", "cem" or "rank" (:func:`reward_weights`)
    covariance : "adapt" (from the weighted samples), "decay" or "fixed"
    structure : "full", "diagonal" or "block" (one block per DoF,
        :func:`default_blocks`, or ``blocks``); off-structure entries are zero
    blocks : block sizes, summing to the number of parameters (``structure="block"``)
    """

    def __init__(self, population_size: int, solution, weighting: Weighting = "pibb",
                 covariance: Covariance = "adapt", structure: Structure = "diagonal",
                 blocks: tuple[int, ...] | None = None):
        super().__init__(population_size, solution)
        if weighting not in ("pibb", "cem", "rank"):
            raise ValueError(f"weighting must be 'pibb', 'cem' or 'rank'; got {weighting!r}")
        if covariance not in ("adapt", "decay", "fixed"):
            raise ValueError("covariance must be 'adapt', 'decay' or 'fixed'; got "
                             f"{covariance!r}")
        if structure not in ("full", "diagonal", "block"):
            raise ValueError("structure must be 'full', 'diagonal' or 'block'; got "
                             f"{structure!r}")
        n = self.num_dims
        if structure == "block":
            blocks = default_blocks(solution) if blocks is None else tuple(blocks)
            if sum(blocks) != n or min(blocks) < 1:
                raise ValueError(f"blocks {blocks} must be positive and sum to {n}")
            ids = np.repeat(np.arange(len(blocks)), blocks)
            mask = ids[:, None] == ids[None, :]
        elif structure == "diagonal":
            mask = np.eye(n, dtype=bool)
        else:
            mask = np.ones((n, n), bool)
        self.weighting, self.covariance, self.structure = weighting, covariance, structure
        self.mask = mask

    @property
    def _default_params(self) -> Params:
        mu = self.population_size // 2
        return Params(std_init=jnp.asarray(1.0),
                      eliteness=jnp.asarray(10.0 if self.weighting == "pibb" else float(max(mu, 1))),
                      covar_decay=jnp.asarray(0.8), learning_rate=jnp.asarray(1.0),
                      std_min=jnp.asarray(0.0), std_max=jnp.asarray(jnp.inf))

    def _init(self, key: jax.Array, params: Params) -> State:
        n = self.num_dims
        dtype = jnp.result_type(float)
        return State(mean=jnp.full((n,), jnp.nan, dtype),
                     covariance=jnp.eye(n, dtype=dtype) * params.std_init**2,
                     std=jnp.asarray(params.std_init, dtype),
                     best_solution=jnp.full((n,), jnp.nan, dtype),
                     best_fitness=jnp.asarray(jnp.inf, dtype), generation_counter=0)

    def _ask(self, key: jax.Array, state: State, params: Params):
        z = jax.random.normal(key, (self.population_size, self.num_dims), state.mean.dtype)
        if self.structure == "diagonal":
            return state.mean + z * jnp.sqrt(jnp.diag(state.covariance)), state
        lam, vec = jnp.linalg.eigh(state.covariance)  # a square root that tolerates rank loss
        root = vec * jnp.sqrt(jnp.maximum(lam, 0.0))
        return state.mean + z @ root.T, state

    def _tell(self, key: jax.Array, population, fitness, state: State, params: Params) -> State:
        w = reward_weights(fitness, self.weighting, params.eliteness)
        mean = w @ population
        c = state.covariance
        if self.covariance == "adapt":
            eps = population - state.mean
            sample = jnp.where(self.mask, (w[:, None] * eps).T @ eps, 0.0)
            c = (1.0 - params.learning_rate) * c + params.learning_rate * sample
        elif self.covariance == "decay":
            c = params.covar_decay**2 * c
        # bound each coordinate's std by scaling its row and column (D C D keeps C PSD)
        var = jnp.diag(c)
        bounded = jnp.clip(var, params.std_min**2, params.std_max**2)
        scale = jnp.sqrt(bounded / jnp.where(var > 0, var, 1.0))
        scale = jnp.where(var > 0, scale, 1.0)
        # a zero variance has a zero row and column (C is PSD): std_min sets it alone
        c = c * scale[:, None] * scale[None, :] + jnp.diag(jnp.where(var > 0, 0.0, bounded))
        std = jnp.sqrt(jnp.mean(jnp.diag(c)))
        return state.replace(mean=mean, covariance=c, std=std)
