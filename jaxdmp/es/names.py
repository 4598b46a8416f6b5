"""The strategies' names and labels (:mod:`jaxdmp.es.strategies` builds them)."""

NAMES = ("cma_es", "sep_cma_es", "snes", "pgpe", "openai_es", "pibb", "cem", "rank")
DEFAULT = "cma_es"
EVEN_POPSIZE = ("pgpe", "openai_es")  # symmetric (antithetic) sampling
LABELS = dict(cma_es="CMA-ES", sep_cma_es="Sep-CMA-ES", snes="SNES", pgpe="PGPE",
              openai_es="OpenAI-ES", pibb="PI^BB", cem="CEM", rank="rank-weighted")
