"""Batched LAPACK calls on the CPU kept small enough to run inline, so that batched MJX
programs cannot hang.

jaxlib 0.10's CPU LAPACK kernels (Cholesky, triangular solve and the rest) split a
batch of matrices into chunks when the batch's work, ``batch x cost``, reaches
:data:`SPLIT_WORK` (``cost`` = n^3 / 3 for a Cholesky of n x n, m^2 k for a triangular
solve of an m x m matrix against m x k). The chunks go to XLA's intra-op thread pool
(one thread per core), and the calling thread blocks until they are done without
running any itself. When XLA runs two such calls at once, one on each thread of a
2-core machine's pool, both wait for chunks that no free thread is left to run: the
program stops with every thread asleep. An MJX step of the quadruped meets this: its
``implicitfast`` integrator factors ``M - dt D`` independently of the constraint
solver's Newton Cholesky in the same step. A vmapped batch of 145 of its episodes (the
robustness suite's 5 gaits x 29 conditions: 145 x 18^3 / 3 = 282,000) hung in every
run; the training's chunks of 32 (62,000) never split.

:func:`install` lowers a batched ``cholesky`` or ``triangular_solve`` on the CPU whose
work reaches :data:`SPLIT_WORK` as a ``lax.map`` over sub-batches that stay below it,
each one call of the same LAPACK routine, which runs in the calling thread. Each matrix
goes through the same routine as before, so results are bit-identical; a batch below
the limit (every training chunk) lowers exactly as before. :mod:`jaxdmp_envs` installs
it on import.
"""

from __future__ import annotations

import functools
import math

from jax import lax

SPLIT_WORK = 200_000  # jaxlib 0.10's kernels split a batch from this much work

try:  # JAX's internal lowering rules; without them nothing is changed
    from jax._src.interpreters import mlir
    from jax._src.lax import linalg as _linalg

    _RULES = {_linalg.cholesky_p: _linalg._cholesky_cpu_lowering,
              _linalg.triangular_solve_p: _linalg._triangular_solve_cpu_lower}
except (ImportError, AttributeError):  # pragma: no cover - a JAX without them
    mlir = None
    _RULES = {}


def matrix_cost(prim, *shapes: tuple[int, ...], left_side: bool = True, **_) -> int:
    """The work jaxlib counts for one matrix of a ``cholesky`` (n^3 / 3) or a
    ``triangular_solve`` (m^2 k, m the triangular matrix's order, k the right-hand
    sides)."""
    if prim is _linalg.cholesky_p:
        n = shapes[0][-1]
        return n * n * n // 3
    rows, cols = shapes[1][-2:]
    return rows * cols * (rows if left_side else cols)


def sub_batch(prim, *shapes: tuple[int, ...], **params) -> int:
    """The most matrices per LAPACK call that jaxlib runs inline (at least 1)."""
    return max(1, (SPLIT_WORK - 1) // max(1, matrix_cost(prim, *shapes, **params)))


def _lowering(prim, lapack_rule, ctx, *operands, **params):
    shapes = [aval.shape for aval in ctx.avals_in]
    batch = shapes[0][:-2]
    size = math.prod(batch)
    chunk = sub_batch(prim, *shapes, **params)
    if size <= chunk:
        return lapack_rule(ctx, *operands, **params)

    def mapped(*xs):
        flat = [x.reshape((size,) + x.shape[-2:]) for x in xs]
        out = lax.map(lambda ms: prim.bind(*ms, **params), flat, batch_size=chunk)
        return out.reshape(batch + out.shape[-2:])

    return mlir.lower_fun(mapped, multiple_results=False)(ctx, *operands)


def install() -> bool:
    """Lower batched ``cholesky`` and ``triangular_solve`` on the CPU in sub-batches
    that jaxlib runs inline (idempotent). Returns whether the rules were installed
    (False on a JAX whose internal lowering rules are not where this module looks)."""
    if mlir is None:
        return False
    for prim, rule in _RULES.items():
        mlir.register_lowering(prim, functools.partial(_lowering, prim, rule), platform="cpu")
    return True
