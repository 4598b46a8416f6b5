"""Checkpoint files: a run's :class:`jaxdmp.training.Progress` as named arrays.

A checkpoint is an ``.npz`` file. The optimizer's state is stored leaf by leaf under
its field names (``state/.mean``, ``state/.C``, ...), the history under
``history/<field>``, with the generation count and the run's configuration (JSON).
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

from jaxdmp.optimize import Generation
from jaxdmp.training import History, Progress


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
    if progress.criterion_params is not None:
        arrays["criterion_params"] = np.asarray(progress.criterion_params)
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
        history = History(Generation(*fields), data["history/criterion_met"].astype(bool),
                          data["history/wall_s"])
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
    return Progress(generation, state, history, data.get("criterion_params")), config
