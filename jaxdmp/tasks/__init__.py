"""Tasks by name (:mod:`~jaxdmp.tasks.registry`) and the library's own tasks: the
report's toy fit by RL (:mod:`~jaxdmp.tasks.toy`) and dmpbbo's via-point task
(:mod:`~jaxdmp.tasks.viapoint`). The robots' tasks live in ``jaxdmp_envs`` and are
found through their entry points."""

from jaxdmp.tasks.registry import (
    ENTRY_POINTS,
    TaskFilesError,
    factory,
    make,
    names,
    options,
    register,
    source_packages,
    takes,
)
from jaxdmp.training.task import REPORTS, Task

__all__ = ["ENTRY_POINTS", "REPORTS", "Task", "TaskFilesError", "factory", "make", "names",
           "options", "register", "source_packages", "takes"]
