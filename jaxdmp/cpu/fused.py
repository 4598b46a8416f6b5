"""How a physics step's small dots and sums lower on the CPU: as XLA's own loop code,
so that a solver's loops compile as single kernels (:func:`jaxdmp.cpu.accelerate_cpu`).

Why
---
XLA's CPU runtime runs a compiled program as a sequence of kernels, and a loop whose
body calls no library routine, and touches few bytes, as one kernel for the whole loop
(the small-loop option of :func:`jaxdmp.cpu.accelerate_cpu`). In a vmapped MJX step,
XLA hands two kinds of small operations to YNNPACK, a library: batched matrix products
with a dimension of 8 or more (the walker's Newton Hessian ``J^T D J``, 7 x 12 x 7 per
episode) and sums over arrays of 4096 elements or more (in a batch of 128 episodes,
the line search's costs at three step sizes, summed over the constraint rows). Each is
one library call per iteration of the Newton loop and of its line search, and each
splits its loop into kernels that run one after another, a few hundred nanoseconds of
dispatch apiece, which for arrays this small costs more than their arithmetic (the
benchmarks page measures both).

What
----
Inside :func:`jaxdmp.cpu.scope` (the environments open it around ``mjx.forward`` and
``mjx.step``), a float ``dot_general`` whose work per batch element is at most
:data:`SMALL_DOT_MACS` multiply-adds lowers to a broadcast multiply and a sum over the
contracted axes, and a float ``reduce_sum`` lowers to a ``reduce`` whose reducer is
written ``a - (-b)``. That reducer computes ``a + b`` exactly (negation is exact in
IEEE arithmetic, signed zeros and infinities included) but is not the plain ``add``
that XLA's YNNPACK rewrite looks for, so both stay in XLA's fused loop code. The
results agree with the library's to float rounding (the same products and sums, in
another order); the tests compare both. Outside the scope (the DMP, the metrics, the
optimizer) nothing changes. ``with library_ops():`` lowers as XLA does, to compare;
``with only("dots"):`` (or ``"sums"``) keeps one of the two rules, to measure each.
"""

from __future__ import annotations

import contextvars
import functools
import math

import jax.numpy as jnp
import numpy as np
from jax import lax

from jaxdmp.cpu.scoped import in_scope, lowering_choice

SMALL_DOT_MACS = 4096  # dots with at most this many multiply-adds per batch element
PARTS = ("dots", "sums")  # what the rules lower: the small dots, the sums
_ON = contextvars.ContextVar("jaxdmp_cpu_fused", default=PARTS)


def library_ops():
    """Lower (trace and compile) inside this block as XLA does, the scope ignored: for
    comparisons (:func:`jaxdmp.cpu.scope.lowering_choice`)."""
    return lowering_choice(_ON, ())


def only(part: str):
    """Lower inside this block with one of the rules, ``part`` in :data:`PARTS`, and the
    other as XLA does: to measure each one's share (``scripts/profile_step.py``)."""
    if part not in PARTS:
        raise ValueError(f"part must be one of {PARTS}, not {part!r}")
    return lowering_choice(_ON, (part,))


def _sum(x: jnp.ndarray, axes: tuple[int, ...]) -> jnp.ndarray:
    """``x.sum(axes)`` as a reduce that XLA does not hand to YNNPACK (see above)."""
    return lax.reduce(x, jnp.zeros((), x.dtype), lambda a, b: a - (-b), axes)


def dot_macs(lhs_shape: tuple[int, ...], rhs_shape: tuple[int, ...],
             dimension_numbers) -> int:
    """Multiply-adds of a ``dot_general`` per batch element: the product of the lhs's
    free and contracted sizes and the rhs's free sizes."""
    (lc, rc), (lb, rb) = dimension_numbers
    lhs = [s for d, s in enumerate(lhs_shape) if d not in lb]
    rhs = [s for d, s in enumerate(rhs_shape) if d not in rc and d not in rb]
    return math.prod(lhs) * math.prod(rhs)


def dot(lhs: jnp.ndarray, rhs: jnp.ndarray, dimension_numbers) -> jnp.ndarray:
    """``lax.dot_general(lhs, rhs, dimension_numbers)`` as a broadcast multiply and a
    :func:`_sum` over the contracted axes; same output layout (batch, lhs free, rhs
    free)."""
    (lc, rc), (lb, rb) = dimension_numbers
    lf = [d for d in range(lhs.ndim) if d not in lc and d not in lb]
    rf = [d for d in range(rhs.ndim) if d not in rc and d not in rb]
    nb, nl, nr, nc = len(lb), len(lf), len(rf), len(lc)
    a = jnp.transpose(lhs, list(lb) + lf + list(lc))
    b = jnp.transpose(rhs, list(rb) + rf + list(rc))
    a = a.reshape(a.shape[:nb + nl] + (1,) * nr + a.shape[nb + nl:])
    b = b.reshape(b.shape[:nb] + (1,) * nl + b.shape[nb:])
    prod = a * b
    return _sum(prod, tuple(range(prod.ndim - nc, prod.ndim))) if nc else prod


def _in_scope(ctx, part: str) -> bool:
    return part in _ON.get() and in_scope(ctx)


def _floats(*avals) -> bool:
    return all(np.dtype(a.dtype) in (np.float32, np.float64) for a in avals)


def _lower(f, ctx, *operands):
    from jax._src.interpreters import mlir  # JAX's internals: jaxdmp.cpu.speedups gates them

    return mlir.lower_fun(f, multiple_results=False)(ctx, *operands)


def _dot_lowering(xla_rule, ctx, lhs, rhs, *, dimension_numbers, **params):
    (la, ra), (out,) = ctx.avals_in, ctx.avals_out
    if (_in_scope(ctx, "dots") and _floats(la, ra, out) and la.dtype == ra.dtype == out.dtype
            and dot_macs(la.shape, ra.shape, dimension_numbers) <= SMALL_DOT_MACS):
        return _lower(functools.partial(dot, dimension_numbers=dimension_numbers), ctx, lhs, rhs)
    return xla_rule(ctx, lhs, rhs, dimension_numbers=dimension_numbers, **params)


def _sum_lowering(xla_rule, ctx, x, *, axes, **params):
    (aval,) = ctx.avals_in
    if _in_scope(ctx, "sums") and _floats(aval) and axes:
        return _lower(functools.partial(_sum, axes=tuple(axes)), ctx, x)
    return xla_rule(ctx, x, axes=axes, **params)


_RULES = {}  # primitive -> our rule around the one it replaces, filled by install()


def install() -> None:
    """Register this module's CPU lowerings for ``dot_general`` and ``reduce_sum``
    (idempotent); outside :func:`jaxdmp.cpu.scope` they call the rules they replace.
    Reads JAX's internal lowering tables: :func:`jaxdmp.cpu.accelerate_cpu` calls it
    only on the JAX versions it was tested on."""
    from jax._src.interpreters import mlir
    from jax._src.lax import lax as _lax

    for prim, ours in ((_lax.dot_general_p, _dot_lowering), (_lax.reduce_sum_p, _sum_lowering)):
        if prim not in _RULES:
            entry = (mlir._platform_specific_lowerings["cpu"].get(prim)
                     or mlir._lowerings[prim])
            _RULES[prim] = functools.partial(ours, entry.rule)
        mlir.register_lowering(prim, _RULES[prim], platform="cpu")
