"""Where the CPU speed-ups' lowering rules apply: inside :func:`scope`, nowhere else.

A physics step opens the scope around what it traces (``with scope(): d =
mjx.step(m, d)``). The scope is JAX's ``set_xla_metadata`` with the key :data:`KEY`:
JAX carries the metadata into every equation traced inside, nested jitted functions
too, and keys its lowering caches on it, so the same operation outside the scope keeps
XLA's own lowering. Until :func:`jaxdmp.cpu.accelerate_cpu` has enabled a rule that
reads it, :func:`scope` attaches nothing, and the programs traced inside are the ones
traced without it.
"""

from __future__ import annotations

import contextlib
import contextvars

import jax

KEY = "jaxdmp_fused"  # the XLA metadata key that marks the scope
_ACTIVE = {"on": False}  # whether a rule that reads the scope is installed


def activate() -> None:
    """Make :func:`scope` mark what is traced inside (once a rule reads the mark)."""
    _ACTIVE["on"] = True


def active() -> bool:
    """Whether :func:`scope` marks what is traced inside it."""
    return _ACTIVE["on"]


def scope():
    """A context manager: the operations traced inside lower with the speed-ups that
    :func:`jaxdmp.cpu.accelerate_cpu` enabled; a no-op where it enabled none."""
    if not _ACTIVE["on"]:
        return contextlib.nullcontext()
    from jax.experimental.xla_metadata import set_xla_metadata

    return set_xla_metadata(**{KEY: "on"})


def in_scope(ctx) -> bool:
    """Whether the equation a lowering rule is given (its ``ctx``, JAX's
    ``LoweringRuleContext``) was traced inside :func:`scope`."""
    meta = getattr(getattr(ctx, "jaxpr_eqn_ctx", None), "xla_metadata", None) or {}
    return meta.get(KEY) == "on"


@contextlib.contextmanager
def lowering_choice(choice: contextvars.ContextVar, value):
    """Set ``choice``, a lowering rule's switch, to ``value`` for what is lowered (traced
    and compiled) inside this block. JAX keeps lowered functions in memory without the
    choice in their keys, so the block clears JAX's caches on entry and on exit
    (:func:`jax.clear_caches`): nothing lowered outside is reused inside, or the other
    way round. Programs already compiled keep their lowering."""
    jax.clear_caches()
    token = choice.set(value)
    try:
        yield
    finally:
        choice.reset(token)
        jax.clear_caches()
