"""CMA-ES, evosax's ``CMA_ES`` with pycma's constants, and what every strategy shares:
the configured :class:`Optimizer`, its initial state, the population size.

Strategy constants: evosax's defaults are the tutorial's (Hansen 2016). At large
populations its step-size adaptation (``c_std = (mu_eff + 2) / (n + mu_eff + 5)``,
``d_std = 1 + 2 max(0, sqrt((mu_eff - 1) / (n + 1)) - 1) + c_std``) needs more
evaluations than pycma. ``constants="pycma"`` (the default, :data:`DEFAULT_CONSTANTS`,
everywhere: :func:`cma_es`, :func:`jaxdmp.minimize`, :func:`jaxdmp.train` and the
training command) sets evosax's Params to pycma 4.x's values, computed here from its
formulas (no pycma import):

* ``c_std = min(1/2, (mu_eff + 2) / (n + mu_eff + 3))``
* ``d_std = 1 + 2 max(0, a sqrt((mu_eff - 1) / (n + 1)) - 1) + c_std``,
  ``a = max(1, 3 (1 - 2^(-n / 9)))``
* ``c_mu = min(1 - c_1, 2 (1/4 + mu_eff + 1/mu_eff - 2) / ((n + 2)^2 + mu_eff))``,
  and the negative recombination weights rescaled for that ``c_mu``.

``constants="purecma"`` uses Hansen's purecma damping ``d_std = 2 mu_eff / lambda + 0.3 +
c_std`` on evosax's other constants; ``constants="evosax"`` keeps evosax's.

evosax is imported where a strategy is built, not with this module: importing
``evosax.algorithms`` starts JAX's backends (its module-level arrays), after which
XLA's flags, the CPU device count among them, no longer take effect.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable
from typing import Any, Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from jaxdmp.dmp import validate

Constants = Literal["pycma", "purecma", "evosax"]
CONSTANTS = ("pycma", "purecma", "evosax")
DEFAULT_CONSTANTS: Constants = "pycma"

def n_params(x0) -> int:
    """How many numbers a parameter pytree holds."""
    return sum(int(np.size(leaf)) for leaf in jax.tree.leaves(x0))

def default_popsize(n_params: int) -> int:
    """pycma's default population size ``4 + floor(3 ln n)``."""
    return 4 + int(math.floor(3 * math.log(max(n_params, 1))))

class Optimizer(NamedTuple):
    """A configured evolution strategy: the evosax strategy (static; CMA-ES here, the
    others in :mod:`jaxdmp.es.strategies`) and its traced Params."""

    es: Any
    params: Any

def validate_setup(x0, sigma: float, popsize: int | None) -> int:
    """Check a run's parameter template, step size and population size; returns the
    population size (default :func:`default_popsize`)."""
    n = n_params(x0)
    if n == 0:
        raise ValueError("x0 has no parameters (every leaf is empty)")
    for leaf in jax.tree.leaves(x0):
        if not jnp.issubdtype(jnp.asarray(leaf).dtype, jnp.floating):
            raise TypeError(f"x0 must hold floating-point arrays; got {jnp.asarray(leaf).dtype} "
                            "(use float32 or float64)")
        validate.finite("x0", leaf)
    popsize = default_popsize(n) if popsize is None else popsize
    if not (isinstance(popsize, int) and popsize >= 2):
        raise ValueError(f"popsize must be an int >= 2; got {popsize!r}")
    if not sigma > 0:
        raise ValueError(f"sigma must be > 0; got {sigma}")
    return popsize

def evosax_algorithms():
    """``evosax.algorithms``, imported on first use (see the module docstring)."""
    return importlib.import_module("evosax.algorithms")

def cma_es(x0, *, sigma: float, popsize: int | None = None,
           constants: Constants = DEFAULT_CONSTANTS) -> Optimizer:
    """Build evosax's CMA-ES for a parameter template ``x0`` (any pytree of arrays)."""
    popsize = validate_setup(x0, sigma, popsize)
    if constants not in CONSTANTS:
        raise ValueError(f"constants must be one of {CONSTANTS}; got {constants!r}")
    es = evosax_algorithms().CMA_ES(population_size=popsize, solution=x0)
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
