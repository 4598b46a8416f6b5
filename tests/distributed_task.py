"""A task for the two-process closed-loop test, in a file of its own so that the
program cache can key its programs on this file (a task registered in ``python -c``
code has none, and is traced every time)."""

import dataclasses
import importlib


def walker_1s(**kw):
    """The walker task with 1 s episodes and no criterion. The robot is imported when
    the task is made, after ``jax.distributed.initialize``."""
    task = importlib.import_module("jaxdmp_envs.walker").make_task(t_max=1.0, **kw)
    return dataclasses.replace(task, criterion=None)
