"""How a training run compiles its programs.

:class:`Jit` compiles with ``jax.jit``: what :func:`jaxdmp.train` uses by default. The
training command passes its program cache instead
(:class:`jaxdmp.cli.programs.ProgramCache`, the same methods), which keeps the traced
programs on disk so that a warm start skips tracing. Every compiled callable carries
``source``: where its program came from ("jit"; the cache's "loaded", "exported",
"traced"; "staged" for one with a host stage).
"""

from __future__ import annotations

from collections.abc import Callable

import jax

from jaxdmp.es import host
from jaxdmp.es.evaluation import Evaluator


def tagged(fn: Callable, source: str) -> Callable:
    """``fn`` with a ``source`` attribute saying where its program came from."""
    def call(*args):
        return fn(*args)

    call.source = source
    return call


class Jit:
    """Compile with ``jax.jit`` (nothing kept between processes)."""

    def program(self, fn: Callable, args: tuple, part: str, mesh=None) -> Callable:
        """``jax.jit(fn)`` for arguments shaped like ``args``; ``part`` names the
        program ("generation", "check", ...)."""
        return tagged(jax.jit(fn), "jit")

    def staged(self, stage: host.Staged, part: str) -> Callable:
        """A function with a host stage as two jitted programs around the host call
        (:func:`jaxdmp.es.host.split`)."""
        return tagged(host.split(stage), "staged")

    def function(self, evaluator: Evaluator, part: str) -> Callable:
        """An :class:`jaxdmp.es.Evaluator`'s function compiled: jitted, or split around
        its host stage."""
        if evaluator.host is not None:
            return self.staged(evaluator.host, part)
        return tagged(jax.jit(evaluator.fn), "jit")

    def value(self, fn: Callable, part: str, key=None):
        """``fn()``, a set-up value (a pytree of arrays; CMA-ES's constants)."""
        return fn()
