"""The task registry: tasks by name, for ``jaxdmp-train --env NAME`` and
:func:`make`.

The library registers its own tasks (the report's toy, dmpbbo's via-point task);
installed packages declare theirs as entry points in the group :data:`ENTRY_POINTS`
(this project's ``pyproject.toml`` declares the robots'), imported on first use, so
that the DMP library itself never imports MuJoCo. A task factory takes its options as
keyword arguments (:func:`options` lists them) and returns a
:class:`jaxdmp.training.Task`.
"""

from __future__ import annotations

import functools
import importlib
import importlib.metadata
import inspect
from collections.abc import Callable

from jaxdmp.training.task import Task


class TaskFilesError(OSError):
    """A task that cannot be built from its files (a model file that is missing or
    does not load); the message names the file and says why."""


ENTRY_POINTS = "jaxdmp.tasks"  # the entry-point group of installed task factories
_REGISTRY: dict[str, Callable[..., Task] | str] = {
    "toy": "jaxdmp.tasks.toy:make_task", "viapoint": "jaxdmp.tasks.viapoint:make_task"}


def _installed() -> dict[str, str]:
    """``{name: "module:function"}`` of the installed packages' task entry points (read
    once per process)."""
    return dict(_entry_points())


@functools.cache
def _entry_points() -> tuple[tuple[str, str], ...]:
    return tuple((ep.name, ep.value)
                 for ep in importlib.metadata.entry_points(group=ENTRY_POINTS))


def register(name: str, factory: Callable[..., Task] | str) -> None:
    """Register a task factory, or a ``"module:function"`` path imported on first use,
    in this process (it takes precedence over an installed task of the same name)."""
    _REGISTRY[name] = factory


def names() -> list[str]:
    """Every task name: the installed entry points and the registered ones."""
    return sorted(set(_installed()) | set(_REGISTRY))


def _factory(name: str) -> Callable[..., Task] | str:
    if name in _REGISTRY:
        return _REGISTRY[name]
    installed = _installed()
    if name not in installed:
        raise ValueError(f"unknown env {name!r}; known: {', '.join(names())}")
    return installed[name]


def source_packages() -> tuple[str, ...]:
    """The top-level packages that define the known tasks (``jaxdmp`` first): the
    program cache's digest covers their source."""
    out = ["jaxdmp"]
    for name in names():
        f = _factory(name)
        module = f.split(":")[0] if isinstance(f, str) else getattr(
            getattr(f, "func", f), "__module__", "jaxdmp")
        top = module.split(".")[0]
        if top not in out:
            out.append(top)
    return tuple(out)


def factory(name: str) -> Callable[..., Task]:
    """The factory of task ``name``, its module imported; an unknown name raises a
    ValueError listing the known ones."""
    f = _factory(name)
    if isinstance(f, str):
        module, attr = f.split(":")
        f = getattr(importlib.import_module(module), attr)
    return f


def options(name: str) -> tuple[str, ...]:
    """The options (keyword parameters) that task ``name``'s factory names."""
    params = inspect.signature(factory(name)).parameters.values()
    return tuple(p.name for p in params
                 if p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD))


def takes(name: str, option: str) -> bool:
    """Whether task ``name``'s factory takes ``option``: it names it, or takes any
    keyword (``**kwargs``, passed on to a factory that checks them itself)."""
    params = inspect.signature(factory(name)).parameters.values()
    return option in options(name) or any(p.kind == p.VAR_KEYWORD for p in params)


def make(name: str, **kwargs) -> Task:
    """Create a task by name; an unknown name raises a ValueError listing the known, an
    option it does not take a TypeError naming it, a task whose files do not load a
    :class:`TaskFilesError`."""
    f = factory(name)
    unknown = sorted(k for k in kwargs if not takes(name, k))
    if unknown:
        raise TypeError(f"task {name!r} takes no option {', '.join(map(repr, unknown))}; "
                        f"its options: {', '.join(options(name)) or 'none'}")
    return f(**kwargs)
