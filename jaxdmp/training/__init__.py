"""A training run: the task protocol (:mod:`~jaxdmp.training.task`), the loop with its
champion and history (:mod:`~jaxdmp.training.loop`), how its programs are compiled
(:mod:`~jaxdmp.training.compile`), checkpoints (:mod:`~jaxdmp.training.checkpoint`) and
:func:`minimize` for a bare cost function."""

from jaxdmp.training.compile import Jit, tagged
from jaxdmp.training.loop import (
    Champion,
    History,
    Passes,
    Programs,
    Progress,
    Reported,
    TrainResult,
    champion,
    optimizer,
    programs_for,
    reported_flat,
    train,
)
from jaxdmp.training.minimize import CMAESResult, minimize
from jaxdmp.training.task import REPORTS, Task

__all__ = ["CMAESResult", "Champion", "History", "Jit", "Passes", "Programs", "Progress",
           "REPORTS", "Reported", "Task", "TrainResult", "champion", "minimize", "optimizer",
           "programs_for", "reported_flat", "tagged", "train"]
