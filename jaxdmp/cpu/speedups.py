"""The CPU speed-ups for vmapped physics: one explicit call, gated on tested versions.

Nothing in jaxdmp changes how JAX compiles until a program asks::

    import jaxdmp
    report = jaxdmp.accelerate_cpu()   # before JAX's first computation
    report.enabled                     # ("small_loops", "fused", "lapack")

Three speed-ups, each measured on the benchmarks page:

``small_loops``
    XLA's CPU runtime runs a compiled program as a sequence of kernels ("thunks"), a
    few hundred nanoseconds of dispatch each, and a ``while_loop`` or ``scan`` as its
    body's kernels once per iteration. For the small arrays of a vmapped physics step
    that dispatch costs more than the arithmetic: MJX's line search (8 iterations of
    about twenty small kernels, in every Newton iteration of every physics step) is the
    largest case. XLA compiles a loop that touches fewer bytes per iteration than
    ``xla_cpu_small_while_loop_byte_threshold`` (a backend option, 1024 bytes by
    default) into one kernel for the whole loop; this raises the threshold to
    :data:`SMALL_LOOP_BYTES` through ``XLA_FLAGS``. It is process-wide and works only
    before JAX starts its backends. Element-wise operations and reductions give the
    same bits; a dot inside a loop that becomes one kernel is computed by XLA's own
    loop code instead of a library call and can round differently in the last bits,
    in every program of the process.
``fused``
    Inside :func:`jaxdmp.cpu.scope`, the physics step's small dots and sums lower as
    XLA loop code rather than YNNPACK calls (:mod:`jaxdmp.cpu.fused`), so that its
    solver loops compile as single kernels.
``lapack``
    Inside :func:`jaxdmp.cpu.scope`, small batched Cholesky factorizations and
    triangular solves lower to unrolled XLA ops, and large batches to sub-batches that
    jaxlib runs in the calling thread, which keeps a vmapped quadruped suite from
    hanging on a 2-core machine (:mod:`jaxdmp.cpu.lapack`).

``fused`` and ``lapack`` replace lowering rules through JAX's private tables, so they
are enabled only on the jax and jaxlib versions in :data:`TESTED`; on others
:func:`accelerate_cpu` warns once (:class:`UntestedJaxWarning`) and changes nothing.
``JAXDMP_CPU_SPEEDUPS=off`` in the environment makes it change nothing too (how the
tests run the library unpatched).
"""

from __future__ import annotations

import importlib.metadata
import os
import re
import warnings
from typing import NamedTuple

import jax

from jaxdmp.cpu import fused as fused_rules
from jaxdmp.cpu import lapack as lapack_rules
from jaxdmp.cpu import scoped

NAMES = ("small_loops", "fused", "lapack")
TESTED = {"jax": ("0.10.2",), "jaxlib": ("0.10.2",)}  # the versions the rules were tested on
ENV = "JAXDMP_CPU_SPEEDUPS"  # "off": accelerate_cpu enables nothing
SMALL_LOOP_BYTES = 1_000_000  # loops touching fewer bytes per iteration: one kernel
_LOOP_OPTION = "xla_cpu_small_while_loop_byte_threshold"
_EXTRA = re.compile(r"--xla_backend_extra_options=(\S*)")
_STATE: dict[str, bool] = {}  # what this process enabled
_WARNED: list[str] = []


class UntestedJaxWarning(UserWarning):
    """jax or jaxlib is not a version the speed-ups were tested on: none is enabled."""


class Speedups(NamedTuple):
    """What :func:`accelerate_cpu` did.

    Attributes
    ----------
    enabled : the speed-ups now on, from :data:`NAMES`
    skipped : ``{name: why}`` for each one that is not
    """

    enabled: tuple[str, ...]
    skipped: dict


def versions() -> dict[str, str | None]:
    """The installed jax and jaxlib versions."""
    out = {}
    for name in TESTED:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    return out


def untested(found: dict[str, str | None] | None = None) -> str | None:
    """Why these versions (default: the installed ones) are outside :data:`TESTED`, or
    None when they are inside."""
    found = versions() if found is None else found
    off = [f"{name} {v}" for name, v in found.items() if v not in TESTED[name]]
    if not off:
        return None
    tested = ", ".join(f"{n} {' or '.join(v)}" for n, v in TESTED.items())
    return f"{' and '.join(off)} is not a tested version ({tested})"


def _backends_started() -> bool:
    """Whether JAX has started its backends (read only, from JAX's internals; False on
    a JAX without them)."""
    try:
        from jax._src import xla_bridge
    except ImportError:
        return False
    return bool(xla_bridge.backends_are_initialized())


def _small_loops(max_bytes: int) -> str | None:
    """Add the small-loop option to ``XLA_FLAGS``; None when set, else why not."""
    flags = os.environ.get("XLA_FLAGS", "")
    if _LOOP_OPTION in flags:
        return f"XLA_FLAGS already sets {_LOOP_OPTION} (the user's value is kept)"
    if _backends_started():
        return ("JAX's backends have started: XLA reads XLA_FLAGS before the first "
                "computation only")
    option = f"{_LOOP_OPTION}={int(max_bytes)}"
    extra = _EXTRA.search(flags)
    if extra:
        joined = f"{extra.group(1)},{option}" if extra.group(1) else option
        flags = f"{flags[:extra.start()]}--xla_backend_extra_options={joined}{flags[extra.end():]}"
    else:
        flags = f"{flags} --xla_backend_extra_options={option}".strip()
    os.environ["XLA_FLAGS"] = flags
    return None


def accelerate_cpu(*, small_loops: bool = True, fused: bool = True, lapack: bool = True,
                   max_loop_bytes: int = SMALL_LOOP_BYTES) -> Speedups:
    """Enable the CPU speed-ups (the module docstring), best before JAX's first
    computation; returns what it enabled and why anything was not.

    Each keyword turns one off. Calling it again enables what is asked and was not
    yet on. Outside the tested versions it warns once and enables nothing; with
    ``JAXDMP_CPU_SPEEDUPS=off`` it enables nothing. The lowering rules take effect for
    what is traced from now on (JAX's in-memory caches are cleared).
    """
    asked = dict(small_loops=small_loops, fused=fused, lapack=lapack)
    skipped = {n: "not asked for" for n, on in asked.items() if not on}
    asked = [n for n, on in asked.items() if on]
    why = None
    if os.environ.get(ENV, "").strip().lower() == "off":
        why = f"{ENV}=off"
    elif (reason := untested()) is not None:
        why = reason
        if not _WARNED:
            _WARNED.append(reason)
            warnings.warn(f"jaxdmp.accelerate_cpu: {reason}; the CPU speed-ups stay off",
                          UntestedJaxWarning, stacklevel=2)
    for name in asked:
        if _STATE.get(name):
            continue
        if why is not None:
            skipped[name] = why
            continue
        if name == "small_loops":
            reason = _small_loops(max_loop_bytes)
            if reason is not None:
                skipped[name] = reason
                continue
        else:
            (fused_rules if name == "fused" else lapack_rules).install()
            scoped.activate()
            jax.clear_caches()  # what was lowered before is lowered again
        _STATE[name] = True
    return Speedups(tuple(n for n in NAMES if _STATE.get(n)), skipped)


def enabled() -> tuple[str, ...]:
    """The speed-ups this process enabled (part of the program cache's keys)."""
    return tuple(n for n in NAMES if _STATE.get(n))
