"""Evolution strategies over DMP parameters: the strategies (evosax's CMA-ES with
pycma's constants, the other evosax strategies, the reward-weighted updaters), one
generation as one jitted call, how a population is evaluated, and when to stop.

- :mod:`~jaxdmp.es.optimizer`: :func:`cma_es`, :class:`Optimizer`, :func:`init`;
- :mod:`~jaxdmp.es.strategies`: every strategy by name (:func:`build`);
- :mod:`~jaxdmp.es.evaluation`: :class:`Evaluator`, :class:`Episodes`, :func:`evaluate`
  over devices;
- :mod:`~jaxdmp.es.generations`: :func:`generation`, :func:`generation_checked`, a whole
  run as one scan (:func:`run`);
- :mod:`~jaxdmp.es.host`: functions whose middle stage runs on the host;
- :mod:`~jaxdmp.es.stopping`: pycma's stop conditions.

Importing this package imports no evosax module (which would start JAX's backends);
building a strategy does.
"""

from jaxdmp.es.evaluation import (
    Episodes,
    Evaluator,
    evaluate,
    local,
    population_mesh,
    replicate,
    staged,
    stochastic,
)
from jaxdmp.es.generations import (
    Generation,
    generation,
    generation_ask,
    generation_checked,
    generation_tell,
    run,
)
from jaxdmp.es.host import Staged
from jaxdmp.es.names import NAMES
from jaxdmp.es.optimizer import (
    CONSTANTS,
    DEFAULT_CONSTANTS,
    Constants,
    Optimizer,
    cma_es,
    default_popsize,
    init,
    n_params,
    unravel,
    validate_setup,
)
from jaxdmp.es.strategies import build

__all__ = ["CONSTANTS", "DEFAULT_CONSTANTS", "NAMES", "Constants", "Episodes", "Evaluator",
           "Generation", "Optimizer", "Staged", "build", "cma_es", "default_popsize",
           "evaluate", "generation", "generation_ask", "generation_checked", "generation_tell",
           "init", "local", "n_params", "population_mesh", "replicate", "run", "staged",
           "stochastic", "unravel", "validate_setup"]
