"""Checkpoint files: named arrays, atomic writes, and clear refusals."""

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxdmp
from jaxdmp import es, tasks, training
from jaxdmp.training import checkpoint


@pytest.fixture(scope="module")
def full():
    task = tasks.Task(name="sphere", x0=jnp.zeros(4), cost=lambda x: jnp.sum((x - 1) ** 2),
                      metrics=dict, sigma=0.5)
    return jaxdmp.train(task, generations=3, popsize=8, key=jax.random.key(3))


KW = dict(key=jax.random.key(3))


def test_a_checkpoint_names_its_arrays_and_refuses_another_run(full, tmp_path):
    path = str(tmp_path / "ck.npz")
    progress = training.Progress(30, full.state, full.history)
    checkpoint.save(path, progress, {})
    with np.load(path) as ck:
        assert {"state/.mean", "state/.C", "state/.std", "history/best_cost",
                "history/criterion_met"} <= set(ck.files)
        np.testing.assert_array_equal(ck["state/.mean"], full.state.mean)
    other = es.init(es.cma_es(jnp.zeros(5), sigma=0.5, popsize=8), jnp.zeros(5),
                          KW["key"])
    shapes = r"\.best_solution is shape \(4,\), expected shape \(5,\)"
    with pytest.raises(checkpoint.CheckpointError, match=shapes):
        checkpoint.load(path, other)
    (tmp_path / "half.npz").write_bytes((tmp_path / "ck.npz").read_bytes()[:200])
    with pytest.raises(checkpoint.CheckpointError, match="not a readable checkpoint"):
        checkpoint.load(str(tmp_path / "half.npz"), full.state)
    np.savez(tmp_path / "foreign.npz", weights=np.zeros(3))
    with pytest.raises(checkpoint.CheckpointError, match="not a jaxdmp checkpoint"):
        checkpoint.load(str(tmp_path / "foreign.npz"), full.state)
    assert sorted(os.listdir(tmp_path)) == ["ck.npz", "foreign.npz", "half.npz"]  # no temp


def test_a_failed_write_keeps_the_last_checkpoint_and_no_temporary_file(full, tmp_path,
                                                                        monkeypatch):
    path = str(tmp_path / "ck.npz")
    checkpoint.save(path, training.Progress(3, full.state, full.history), {"n": 1})
    before = (tmp_path / "ck.npz").read_bytes()

    def full_disk(file, *args, **kwargs):
        with open(file, "wb") as f:
            f.write(b"PK")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(np, "savez", full_disk)
    with pytest.raises(OSError, match="No space"):
        checkpoint.save(path, training.Progress(3, full.state, full.history), {"n": 2})
    assert (tmp_path / "ck.npz").read_bytes() == before
    assert os.listdir(tmp_path) == ["ck.npz"]
