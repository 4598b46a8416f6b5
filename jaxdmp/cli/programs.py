"""The training command's program cache: traced programs kept on disk (``jax.export``),
so a warm start skips tracing.

JAX's persistent compilation cache (:mod:`jaxdmp.cli.cache`) keeps compiled executables,
but every process still traces its functions in Python to find the cache entry, and
tracing an MJX episode takes seconds: most of a warm start. :func:`export`
serializes the traced program (StableHLO) the first time, :func:`load` deserializes
it after (without the function, so loading can start before its closure is built),
and :func:`load_or_export` does whichever applies; later starts go straight to the
(cached) compile, which runs in a background thread.

An entry is keyed on the caller's ``key`` (everything its closure bakes in: the task's
declared :attr:`jaxdmp.training.Task.cache_key`, population size, step size...), the
devices, the installed versions of the packages that shape the program, the CPU
speed-ups enabled (:func:`jaxdmp.accelerate_cpu`), and a digest of this project's own
source files: editing the code, upgrading JAX or MuJoCo, or changing the device count
misses the cache, never reuses a stale program. Entries live in
``<cache_dir>/programs``; set ``JAXDMP_PROGRAM_CACHE=off`` to trace every time.
A multi-process run traces the programs that span its processes (the generation, the
criterion check); a program that :func:`cached_jit` first calls with process-local
arrays only (the outputs' metrics and episode, which process 0 runs alone) is kept and
loaded as in a one-process run, under entries of its own (the key holds the process
count).

:class:`ProgramCache` is a run's view of it, with the methods of the training loop's
compiler (:class:`jaxdmp.training.Jit`).
"""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import importlib.util
import os
import pickle
import sys
import tempfile
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import NamedSharding, PartitionSpec

from jaxdmp.cli.cache import cache_dir
from jaxdmp.cpu import speedups
from jaxdmp.es import host
from jaxdmp.es.evaluation import Evaluator
from jaxdmp.tasks import source_packages
from jaxdmp.training.compile import tagged

PACKAGES = ("jax", "jaxlib", "mujoco", "mujoco-mjx", "brax", "evosax", "numpy")
_POOL = ThreadPoolExecutor(max_workers=2, thread_name_prefix="jaxdmp-compile")


def program_dir() -> Path | None:
    """Where exported programs live, or None when the cache is off."""
    if os.environ.get("JAXDMP_PROGRAM_CACHE") == "off":
        return None
    base = cache_dir()
    return None if base is None else Path(base) / "programs"


def source_digest() -> str | None:
    """SHA-256 over the source and model files (.py, .xml) of jaxdmp and of every
    package that defines a known task (:func:`jaxdmp.tasks.source_packages`); None
    where one of them has no files to read (a task defined in ``python -c`` code), so
    that nothing is cached that an edit could make stale."""
    parts = [package_digest(name) for name in source_packages()]
    if None in parts:
        return None
    return hashlib.sha256("".join(parts).encode()).hexdigest()


@functools.cache
def package_digest(name: str) -> str | None:
    """SHA-256 over one installed package's .py and .xml files, or a single module's
    file (that of nothing if not found); None for a ``__main__`` without a file, as
    under ``python -c``."""
    h = hashlib.sha256()
    try:
        spec = importlib.util.find_spec(name)
    except ValueError:  # a module without a spec: a script's __main__, or python -c's
        spec, file = None, getattr(sys.modules.get(name), "__file__", None)
        if file is None:
            return None
    else:  # a single module (not a package): its file
        file = spec.origin if spec is not None and not spec.submodule_search_locations else None
    if file is not None:
        if os.path.isfile(file):
            h.update(Path(file).read_bytes())
        return h.hexdigest()
    for root in (spec.submodule_search_locations or []) if spec else []:
        for path in sorted(Path(root).rglob("*")):
            if path.suffix in (".py", ".xml") and "__pycache__" not in path.parts:
                h.update(str(path.relative_to(root)).encode())
                h.update(path.read_bytes())
    return h.hexdigest()


@functools.cache
def _versions() -> tuple:
    """The installed versions of :data:`PACKAGES` (read once per process)."""
    out = []
    for name in PACKAGES:
        try:
            out.append((name, importlib.metadata.version(name)))
        except importlib.metadata.PackageNotFoundError:
            out.append((name, None))
    return tuple(out)


def entry_digest(name: str, key) -> str | None:
    """The entry's digest (24 hex digits); None where the sources can't be read
    (:func:`source_digest`): then nothing is cached."""
    sources = source_digest()
    if sources is None:
        return None
    devices = tuple((d.platform, d.device_kind) for d in jax.devices())
    parts = (name, repr(key), devices, jax.process_count(), bool(jax.config.jax_enable_x64),
             _versions(), sources, speedups.enabled())
    return hashlib.sha256(repr(parts).encode()).hexdigest()[:24]


class Program:
    """A cached program: ``program(*args)`` runs it; ``program.source`` is
    ``"loaded"`` (from the cache), ``"exported"`` (traced now and saved) or
    ``"traced"`` (plain ``jax.jit``: cache off, multi-process, or unserializable).

    Its compile (a load from the persistent compilation cache, when warm) starts in
    the background as soon as the program exists, so the caller goes on (makes its
    task, loads its next program) while it loads; with ``eager=False``, at its first
    call (:meth:`start` starts it earlier, :meth:`start_after` once another program has
    compiled).
    """

    def __init__(self, name, exported, in_tree, out_tree, mesh, source, eager=True):
        self.name, self.source = name, source
        self._in_tree, self._out_tree = in_tree, out_tree
        multi = mesh is not None and mesh.size > 1
        self._rep = NamedSharding(mesh, PartitionSpec()) if multi else None
        run = jax.jit(exported.call, in_shardings=self._rep, out_shardings=self._rep)
        avals = [jax.ShapeDtypeStruct(a.shape, a.dtype, weak_type=a.weak_type)
                 for a in exported.in_avals]
        self._compile = lambda: run.lower(*avals).compile()
        self._out_avals = exported.out_avals
        self._compiled = None
        self._lock = threading.Lock()
        if eager:
            self.start()

    def output_shapes(self):
        """The outputs' shapes and dtypes (a pytree of ``jax.ShapeDtypeStruct``), read
        from the program: no tracing, no compile."""
        return jax.tree.unflatten(self._out_tree, [
            jax.ShapeDtypeStruct(a.shape, a.dtype, weak_type=a.weak_type)
            for a in self._out_avals])

    def start(self) -> None:
        """Start the compile in the background (if it has not started)."""
        with self._lock:
            if self._compiled is None:
                self._compiled = _POOL.submit(self._compile)

    def start_after(self, other: Program) -> None:
        """Start the compile once ``other``'s has ended (or at the first call, if that
        comes first): so that it takes no core from a compile the run needs sooner."""
        other.start()
        other._compiled.add_done_callback(lambda _: self.start())

    def __call__(self, *args):
        if jax.tree.structure(args) != self._in_tree:
            raise ValueError(f"{self.name}: called with another argument structure than "
                             "it was exported with")
        flat = jax.tree.leaves(args)
        self.start()
        if self._rep is not None:
            flat = jax.device_put(flat, self._rep)
        return jax.tree.unflatten(self._out_tree, self._compiled.result()(*flat))


def _path(name: str, key, local: bool = False) -> Path | None:
    """The entry's files' stem; None where nothing is kept: no cache folder, or a
    multi-process run's program that is not ``local`` (called with arrays of this
    process alone)."""
    folder = program_dir()
    if folder is None or (jax.process_count() > 1 and not local):
        return None
    digest = entry_digest(name, key)
    return None if digest is None else folder / f"{name}-{digest}"


def load(name: str, key, mesh=None, eager: bool = True, local: bool = False) -> Program | None:
    """The cached program for (``name``, ``key``), or None when there is none; its
    compile starts now (or, with ``eager=False``, at its first call).

    Needs neither the function nor example arguments, so a caller can start loading
    before it has built what the function closes over. ``local``: see :func:`_path`.
    """
    path = _path(name, key, local)
    if path is None:
        return None
    try:
        exported = jax.export.deserialize(bytearray(path.with_suffix(".stablehlo").read_bytes()))
        in_tree, out_tree = pickle.loads(path.with_suffix(".tree").read_bytes())
    except Exception:  # none yet, or a corrupt or foreign entry
        return None
    return Program(name, exported, in_tree, out_tree, mesh, "loaded", eager)


def export(fn: Callable, args: tuple, *, name: str, key, mesh=None, local: bool = False,
           eager: bool = True):
    """Trace ``fn`` at ``args``, save it under (``name``, ``key``) and return it as a
    :class:`Program` (its compile started now, or with ``eager=False`` at its first
    call); where it can't be saved, ``jax.jit(fn)`` (source "traced")."""
    path = _path(name, key, local)
    if path is None:
        return tagged(jax.jit(fn), "traced")
    in_tree = jax.tree.structure(args)
    trees = []

    def flat(*leaves):
        out = fn(*jax.tree.unflatten(in_tree, leaves))
        trees.append(jax.tree.structure(out))
        return jax.tree.leaves(out)

    try:
        exported = jax.export.export(jax.jit(flat))(*jax.tree.leaves(args))
        _write(path.with_suffix(".tree"), pickle.dumps((in_tree, trees[0])))
        _write(path.with_suffix(".stablehlo"), exported.serialize())
    except Exception:  # no flatbuffers, an unserializable program, a read-only disk
        return tagged(jax.jit(fn), "traced")
    return Program(name, exported, in_tree, trees[0], mesh, "exported", eager)


def load_or_export(fn: Callable, args: tuple, *, name: str, key, mesh=None,
                   local: bool = False, eager: bool = True):
    """A callable equal to ``jax.jit(fn)`` for arguments shaped like ``args``: the
    cached program when there is one (:func:`load`), else :func:`export`.

    Parameters
    ----------
    fn : a pure function of ``args`` (pytrees of arrays)
    args : example arguments; calls must have the same tree structure, shapes, dtypes
    name : a readable name for the file
    key : a description of everything ``fn`` closes over (its repr is hashed)
    mesh : the mesh ``fn`` runs on (``shard_map`` inside); arguments and results are
        replicated over it
    local : in a multi-process run, ``fn`` runs in this process alone (see :func:`_path`)
    eager : start the compile now (else at the first call: :class:`Program`)
    """
    return (load(name, key, mesh, eager, local=local)
            or export(fn, args, name=name, key=key, mesh=mesh, local=local, eager=eager))


def cached_value(fn: Callable, *, name: str, key):
    """``fn()`` (a pytree of arrays), computed once per cache entry and then read back:
    for set-up values that take many eager ops (evosax's CMA-ES constants). Bitwise
    the value ``fn()`` returned the first time."""
    folder = program_dir()
    digest = None if folder is None or jax.process_count() > 1 else entry_digest(name, key)
    if digest is None:
        return fn()
    path = folder / f"{name}-{digest}.value"
    try:
        leaves, tree = pickle.loads(path.read_bytes())
        return jax.tree.unflatten(tree, [jnp.asarray(x) for x in leaves])
    except Exception:  # none yet, or unreadable: compute it
        value = fn()
        leaves, tree = jax.tree.flatten(value)
        try:
            _write(path, pickle.dumps(([np.asarray(x) for x in leaves], tree)))
        except Exception:  # an unpicklable tree, a read-only disk: just don't keep it
            pass
        return value


def cached_jit(fn: Callable, *, name: str, key, mesh=None) -> Callable:
    """``jax.jit(fn)`` through the program cache, exported or loaded at the first call
    (whose arguments fix the structure, shapes and dtypes of every later call). With
    ``key=None`` it is plain ``jax.jit(fn)``. Without a mesh, and called with arrays of
    this process alone, it is kept in a multi-process run too (``local``)."""
    if key is None:
        return jax.jit(fn)
    loaded = []

    def call(*args):
        if not loaded:
            local = mesh is None and all(getattr(a, "is_fully_addressable", True)
                                         for a in jax.tree.leaves(args))
            loaded.append(load_or_export(fn, args, name=name, key=key, mesh=mesh, local=local))
        return loaded[0](*args)

    return call


PROGRAMS = ("generation", "generation-checked", "check")  # what a warm start loads, in order
# the check alone waits for the generation with the check: a run's second generation
# needs that one, the check alone only its last generation
WAITS_FOR = {"check": "generation-checked"}
OUTPUTS = ("metrics", "episode")  # what a run's end runs: result.json's metrics, the outputs' episode


class ProgramCache:
    """A run's programs through the cache, with the training loop's compiler methods
    (:class:`jaxdmp.training.Jit`): ``program``, ``staged``, ``function`` and ``value``.

    Parameters
    ----------
    name : the programs' file names' suffix (the task's name)
    keys : ``{"generation": key, "check": key}``, descriptions of everything the
        generation and the criterion check close over (their reprs are hashed); the
        other parts (the metrics, the episode of the outputs) take the check's
    mesh : the population's mesh, for the generation's programs
    """

    def __init__(self, name: str, keys: dict, mesh=None):
        self.name, self.keys, self.mesh = name, keys, mesh
        self.loaded = {}

    def key(self, part: str):
        """The key of program ``part``: the generation's for "generation...", else the
        check's."""
        return self.keys["generation" if part.startswith("generation") else "check"]

    def load(self) -> ProgramCache:
        """Start loading the cached :data:`PROGRAMS` (they compile in the background).
        Where the generation with the check is cached, the check alone compiles only
        if the run calls it (for its last generation): its compile would otherwise take
        cores from the first generations. Returns this cache."""
        for part in PROGRAMS:
            eager = self._before(part) is None
            self.loaded[part] = load(f"{part}-{self.name}", self.key(part),
                                     self.mesh if part.startswith("generation") else None,
                                     eager)
        return self

    def prefetch(self, parts: tuple[str, ...] = OUTPUTS) -> list[str]:
        """Start loading the cached programs ``parts`` (default :data:`OUTPUTS`; with
        their halves around a host stage, ``part-plan`` and ``part-finish``), so that
        they compile in the background while the run goes on and its end finds them
        ready. Parts without a cache entry are traced at their first call. Returns the
        programs found."""
        found = []
        for part in parts:
            for half in (None, "plan", "finish"):
                sub = part if half is None else f"{part}-{half}"
                if sub not in self.loaded:
                    self.loaded[sub] = load(self._file(part, half), self.key(part))
                if self.loaded[sub] is not None:
                    found.append(sub)
        return found

    def _file(self, part: str, half: str | None = None) -> str:
        """Program ``part``'s file name, ``part-name``; a host stage's halves
        ``part-name-plan`` and ``part-name-finish``."""
        return f"{part}-{self.name}" + ("" if half is None else f"-{half}")

    def _jit(self, fn: Callable, part: str, half: str | None = None) -> Callable:
        """``jax.jit(fn)`` as program ``part`` (or its ``half``): the one :meth:`prefetch`
        loaded, else through the cache at its first call (:func:`cached_jit`)."""
        loaded = self.loaded.get(part if half is None else f"{part}-{half}")
        return loaded or cached_jit(fn, name=self._file(part, half), key=self.key(part))

    def program(self, fn: Callable, args: tuple, part: str, mesh=None) -> Callable:
        """``jax.jit(fn)`` through the cache (:func:`load_or_export`), or the program
        :meth:`load` started loading. A check alone traced after the generation with
        the check (a cold start) compiles once that one has: the run's second
        generation needs the generation with the check, the check alone only its last
        generation."""
        if self.loaded.get(part) is not None:
            return self.loaded[part]
        before = self._before(part)
        made = load_or_export(fn, args, name=f"{part}-{self.name}", key=self.key(part),
                              mesh=mesh, eager=before is None)
        if before is not None and isinstance(made, Program):
            made.start_after(before)
        self.loaded[part] = made
        return made

    def _before(self, part: str) -> Program | None:
        """The program of this run that ``part`` waits for (:data:`WAITS_FOR`), if
        there is one."""
        before = self.loaded.get(WAITS_FOR.get(part))
        return before if isinstance(before, Program) else None

    def staged(self, stage, part: str) -> Callable:
        """A function with a host stage, its two programs through the cache."""
        return tagged(host.split(stage, lambda fn, half: self._jit(fn, part, half)), "staged")

    def function(self, evaluator: Evaluator, part: str) -> Callable:
        """An Evaluator's function through the cache (split around a host stage)."""
        if evaluator.host is not None:
            return self.staged(evaluator.host, part)
        return tagged(self._jit(evaluator.fn, part), "cached")

    def value(self, fn: Callable, part: str, key=None):
        """``fn()`` through :func:`cached_value`, under the check's key and ``key``."""
        return cached_value(fn, name=f"{part}-{self.name}",
                            key=dict(self.key("check"), **(key or {})))


def _write(path: Path, data: bytes) -> None:
    """Write atomically (a concurrent reader sees the old file or the whole new one)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.replace(tmp, path)
