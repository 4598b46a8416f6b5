"""Checkpoint files: a run's :class:`jaxdmp.training.Progress` as named arrays.

A checkpoint is an ``.npz`` file. The optimizer's state is stored leaf by leaf under
its field names (``state/.mean``, ``state/.C``, ...), the history under
``history/<field>``, the generations that passed the criterion (the champion's
candidates, :class:`jaxdmp.training.Passes`) under ``passes/<field>`` and
``passes/metrics/<name>``, with the generation count and the run's configuration
(JSON).
Loading matches the names against the state of the run being resumed, so a
checkpoint of another optimizer or another parameter shape is refused with a
:class:`CheckpointError` that says why. Writes are atomic: a failed or interrupted
write leaves the previous checkpoint as it was and no temporary file behind.
"""

from __future__ import annotations

import json
import os
import zipfile

import jax
import numpy as np

from jaxdmp.es.generations import Generation
from jaxdmp.training.loop import History, Passes, Progress


class CheckpointError(ValueError):
    """A checkpoint that cannot be read, or that belongs to another run."""


def _names(state) -> list[tuple[str, object]]:
    return [(jax.tree_util.keystr(p), x) for p, x in jax.tree_util.tree_flatten_with_path(state)[0]]


def save(path: str, progress: Progress, config: dict) -> None:
    """Write ``progress`` and ``config`` to ``path`` atomically (through ``path.tmp.npz``,
    removed if the write fails)."""
    arrays = {f"state/{name}": np.asarray(x) for name, x in _names(progress.state)}
    h = progress.history
    arrays.update({f"history/{f}": np.asarray(v) for f, v in zip(Generation._fields,
                                                                   h.generation, strict=True)})
    arrays["history/criterion_met"] = np.asarray(h.criterion_met)
    arrays["history/wall_s"] = np.asarray(h.wall_s)
    arrays["history/passed"] = np.asarray(h.passed)
    passes = progress.passes
    if passes is not None:
        arrays.update({"passes/generation": passes.generation, "passes/params": passes.params,
                       "passes/alone": passes.alone})
        arrays.update({f"passes/metrics/{k}": v for k, v in passes.metrics.items()})
    tmp = path + ".tmp.npz"
    try:
        np.savez(tmp, generation=progress.generation, config=json.dumps(config), **arrays)
        os.replace(tmp, path)  # atomic: an interrupted write never leaves a broken checkpoint
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def load(path: str, state_template) -> tuple[Progress, dict]:
    """``(progress, config)`` from the checkpoint at ``path``; the state's arrays take the
    dtypes of ``state_template`` (the initial state of the run being resumed).

    Raises
    ------
    CheckpointError : the file is unreadable, truncated, not a checkpoint, or holds
        another state (names, shapes) than ``state_template``
    """
    try:
        with np.load(path, allow_pickle=False) as ck:
            data = {k: ck[k] for k in ck.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise CheckpointError(f"{path} is not a readable checkpoint ({type(exc).__name__}: "
                              f"{exc})") from None
    try:
        config = json.loads(str(data["config"]))
        generation = int(data["generation"])
        fields = [data[f"history/{f}"] for f in Generation._fields]
        met = data["history/criterion_met"].astype(bool)
        history = History(Generation(*fields), met, data["history/wall_s"],
                          data.get("history/passed", _passed(met)).astype(np.int8))
        passes = None
        if "passes/generation" in data:
            prefix = "passes/metrics/"
            passes = Passes(data["passes/generation"], data["passes/params"],
                            data["passes/alone"].astype(bool),
                            {k[len(prefix):]: v for k, v in data.items()
                             if k.startswith(prefix)})
        elif "criterion_params" in data:  # a checkpoint that kept the first pass alone
            first = np.flatnonzero(met)[:1] + 1
            passes = Passes(first.astype(np.int64), data["criterion_params"][None],
                            np.zeros(1, bool), {})
    except (KeyError, ValueError) as exc:
        raise CheckpointError(f"{path} is not a jaxdmp checkpoint (no {exc})") from None
    leaves = []
    for name, like in _names(state_template):
        x = data.get(f"state/{name}")
        if x is None or x.shape != np.shape(like):
            found = "missing" if x is None else f"shape {x.shape}"
            raise CheckpointError(f"{path} holds another optimizer state: {name} is {found}, "
                                  f"expected shape {np.shape(like)}")
        leaves.append(jax.numpy.asarray(x, dtype=like.dtype))
    if len(history) != generation:
        raise CheckpointError(f"{path}: {len(history)} history rows for {generation} "
                              "generations")
    state = jax.tree.unflatten(jax.tree.structure(state_template), leaves)
    return Progress(generation, state, history, passes), config


def _passed(criterion_met: np.ndarray) -> np.ndarray:
    """``history/passed`` for a checkpoint without it: the generation that first met the
    criterion passed; the others are not known (-1)."""
    passed = np.full(len(criterion_met), -1, np.int8)
    hits = np.flatnonzero(criterion_met)
    if len(hits):
        passed[hits[0]] = 1
    return passed
