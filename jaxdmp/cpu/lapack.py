"""How a physics step's batched Cholesky factorizations and triangular solves lower on
the CPU (:func:`jaxdmp.cpu.accelerate_cpu`), inside :func:`jaxdmp.cpu.scope` only.

Small matrices: unrolled XLA ops, not one LAPACK call per matrix
----------------------------------------------------------------
MJX factors an nv x nv matrix several times per physics step (the mass matrix, then
the Newton solver's Hessian at every iteration) and solves with the factor, all
vmapped over the population. On the CPU, jaxlib lowers a batched ``cholesky`` or
``triangular_solve`` to a LAPACK custom call that loops over the batch, one LAPACK
call per matrix; for the walker (nv = 7) that call costs more than the arithmetic.
Matrices of order up to :data:`SMALL_ORDER` lower instead to the same algorithm
written as XLA element-wise ops over the whole batch (:func:`cholesky`: right-looking,
one column at a time; :func:`triangular_solve`: forward or backward substitution, one
row at a time), which XLA fuses and vectorizes across the batch. Each result agrees
with LAPACK's to float rounding (the operations are the same, in another order; the
tests compare both); a matrix that is not positive definite gives NaN, as LAPACK's
lowering does. Larger matrices (the quadruped's nv = 18) keep the LAPACK call, which
is faster there. ``with small_kernels(False):`` lowers as jaxlib does, to compare.

Large batches: sub-batches that run inline
------------------------------------------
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
the limit (every training chunk) is one LAPACK call as before.

Both rules apply inside :func:`jaxdmp.cpu.scope`, which the environments open around
the physics step; everywhere else (``jaxdmp.fit``'s ridge regression, research code)
``cholesky`` and ``triangular_solve`` lower as jaxlib lowers them.
"""

from __future__ import annotations

import contextvars
import functools
import math

import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.lax import linalg as _linalg

from jaxdmp.cpu.scoped import in_scope, lowering_choice

SPLIT_WORK = 200_000  # jaxlib 0.10's kernels split a batch from this much work
SMALL_ORDER = 12  # matrices up to this order lower to unrolled XLA ops (see above)
_SMALL = contextvars.ContextVar("jaxdmp_cpu_small_kernels", default=True)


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


def cholesky(a: jnp.ndarray) -> jnp.ndarray:
    """Lower Cholesky factor ``L`` (``L L^T = a``) of ``a`` (..., n, n), reading its lower
    triangle; zeros above the diagonal, and NaN throughout where ``a`` is not positive
    definite. Right-looking, unrolled over the n columns: each step is element-wise
    over the batch."""
    n, batch, cols = a.shape[-1], a.shape[:-2], []
    for j in range(n):
        d = jnp.sqrt(a[..., j, j])
        col = (a[..., j:, j] / d[..., None]).at[..., 0].set(d)  # column j from the diagonal
        cols.append(jnp.concatenate([jnp.zeros(batch + (j,), a.dtype), col], -1))
        if j + 1 < n:  # the trailing block less the outer product (its lower part is read)
            c = col[..., 1:]
            a = a.at[..., j + 1:, j + 1:].add(-c[..., :, None] * c[..., None, :])
    out = jnp.stack(cols, -1)
    ok = jnp.all(jnp.isfinite(out), axis=(-2, -1), keepdims=True)
    return jnp.where(ok, out, jnp.nan)


def left_sided(a: jnp.ndarray, b: jnp.ndarray, *, left_side: bool, lower: bool,
               transpose_a: bool, conjugate_a: bool) -> tuple[jnp.ndarray, jnp.ndarray, bool]:
    """``(a', b', lower')`` with ``a' x = b'`` the same system as ``triangular_solve``'s
    (``x`` transposed when not ``left_side``): the (conjugate) transpose applied and the
    right-sided form turned into a left-sided one."""
    if conjugate_a:
        a = jnp.conj(a)
    if transpose_a:
        a, lower = jnp.swapaxes(a, -1, -2), not lower
    if not left_side:  # x a = b  <=>  a^T x^T = b^T
        a, b, lower = jnp.swapaxes(a, -1, -2), jnp.swapaxes(b, -1, -2), not lower
    return a, b, lower


def triangular_solve(a: jnp.ndarray, b: jnp.ndarray, *, left_side: bool, lower: bool,
                     transpose_a: bool, conjugate_a: bool,
                     unit_diagonal: bool) -> jnp.ndarray:
    """``lax.linalg.triangular_solve`` by substitution, unrolled over the m rows of the
    triangular ``a`` (..., m, m): solves ``op(a) x = b`` for ``b`` (..., m, k) when
    ``left_side``, ``x op(a) = b`` for ``b`` (..., k, m) otherwise, where ``op`` is the
    (conjugate) transpose if ``transpose_a``. Reads only ``a``'s triangle."""
    a, b, lower = left_sided(a, b, left_side=left_side, lower=lower,
                             transpose_a=transpose_a, conjugate_a=conjugate_a)
    m = a.shape[-1]
    rows: list = [None] * m
    order = range(m) if lower else range(m - 1, -1, -1)
    for step, i in enumerate(order):
        r = b[..., i, :]
        for k in list(order)[:step]:  # the rows solved before row i
            r = r - a[..., i, k][..., None] * rows[k]
        rows[i] = r if unit_diagonal else r / a[..., i, i][..., None]
    x = jnp.stack(rows, -2)
    return x if left_side else jnp.swapaxes(x, -1, -2)


_SMALL_IMPL = {_linalg.cholesky_p: cholesky, _linalg.triangular_solve_p: triangular_solve}


def small_kernels(enabled: bool):
    """Lower inside this block with the small-matrix kernels on or off: ``False`` gives
    jaxlib's LAPACK calls, for comparisons (:func:`jaxdmp.cpu.scope.lowering_choice`)."""
    return lowering_choice(_SMALL, enabled)


def is_small(prim, *shapes: tuple[int, ...], dtype=np.float32, **_) -> bool:
    """Whether a ``cholesky`` or ``triangular_solve`` of these operand shapes and dtype
    lowers to the unrolled kernels (order up to :data:`SMALL_ORDER`, real floats)."""
    return (_SMALL.get() and prim in _SMALL_IMPL and shapes[0][-1] <= SMALL_ORDER
            and np.dtype(dtype) in (np.float32, np.float64))


def _lowering(prim, lapack_rule, ctx, *operands, **params):
    from jax._src.interpreters import mlir  # JAX's internals: jaxdmp.cpu.speedups gates them

    if not in_scope(ctx):
        return lapack_rule(ctx, *operands, **params)
    shapes = [aval.shape for aval in ctx.avals_in]
    if is_small(prim, *shapes, dtype=ctx.avals_in[0].dtype):
        kernel = functools.partial(_SMALL_IMPL[prim], **params)
        return mlir.lower_fun(kernel, multiple_results=False)(ctx, *operands)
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


_RULES = {}  # primitive -> our rule around jaxlib's, filled by install()


def install() -> None:
    """Lower ``cholesky`` and ``triangular_solve`` on the CPU as this module says inside
    :func:`jaxdmp.cpu.scope`: small matrices as unrolled XLA ops, large batches in
    sub-batches that jaxlib runs inline; outside it, as jaxlib does (idempotent). Reads
    JAX's internal lowering tables: :func:`jaxdmp.cpu.accelerate_cpu` calls it only on
    the JAX versions it was tested on."""
    from jax._src.interpreters import mlir

    for prim in _SMALL_IMPL:
        if prim not in _RULES:
            entry = mlir._platform_specific_lowerings["cpu"][prim]
            _RULES[prim] = functools.partial(_lowering, prim, entry.rule)
        mlir.register_lowering(prim, _RULES[prim], platform="cpu")
