"""The training command's output files, from a TrainResult."""

import csv
import dataclasses
import json
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxdmp
from jaxdmp import tasks
from jaxdmp.cli import outputs


@pytest.fixture(scope="module")
def run():
    task = tasks.Task(name="sphere", x0={"w": jnp.zeros((2, 2))},
                      cost=lambda x: jnp.sum((x["w"] - 1) ** 2),
                      metrics=lambda x: {"cost": jnp.sum((x["w"] - 1) ** 2)}, sigma=0.5,
                      criterion=lambda m: m["cost"] < 1.0)
    return task, jaxdmp.train(task, generations=12, popsize=8, key=jax.random.key(0))


def test_every_file_holds_what_the_result_says(run, tmp_path):
    task, result = run
    config = dict(env="sphere", popsize=8, init=None)
    r = outputs.write_outputs(str(tmp_path), task, result, config)
    assert json.loads((tmp_path / "result.json").read_text()) == r
    assert r["generations"] == 12 and r["rollouts"] == 96
    g = result.criterion_generation
    assert g is not None and r["criterion_rollouts"] == 8 * g
    assert r["criterion_wall_s"] == float(result.history.wall_s[g - 1])
    np.testing.assert_allclose(r["metrics"]["cost"], float(jnp.sum((result.params["w"] - 1) ** 2)),
                               rtol=1e-6)
    rows = list(csv.reader(open(tmp_path / "history.csv")))
    assert tuple(rows[0]) == outputs.HISTORY_HEADER and len(rows) == 13
    col = {name: [float(x[i]) if x[i] else None for x in rows[1:]]
           for i, name in enumerate(rows[0])}
    gen = result.history.generation
    for name in gen._fields:
        assert col[name] == [float(v) for v in getattr(gen, name)], name
    assert col["criterion_met"] == [float(m) for m in result.history.criterion_met]
    # final="best": checked when the best improved (passed 1 or 0), else not (empty)
    assert col["criterion_passed"] == [None if p < 0 else float(p)
                                       for p in result.history.passed]
    assert col["criterion_passed"][0] is not None
    # the champion (the latest that passed) is what is reported and saved
    champ = result.champion
    assert champ.generation == int(np.flatnonzero(result.history.passed == 1)[-1]) + 1
    assert r["reported_params"] == "champion" and r["reported_generation"] == champ.generation
    assert r["reported_meets_criterion"] is True and r["metrics"] == champ.metrics
    assert r["champion"] == dict(generation=champ.generation, passes=result.passes.size,
                                 refuted=[])
    np.testing.assert_allclose(r["final_mean_metrics"]["cost"],
                               float(jnp.sum((result.mean["w"] - 1) ** 2)), rtol=1e-6)
    assert col["worst_cost"][0] >= col["median_cost"][0] >= col["best_cost"][0]
    assert r["stopped"] == dict(reason="generations", generation=12, conditions=[])
    with np.load(tmp_path / "best_params.npz") as p:
        np.testing.assert_array_equal(p["w"], result.params["w"])
    png = (tmp_path / "learning_curve.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 5000


def test_the_tasks_outputs_run_beside_the_record_and_hand_back_their_error(run, tmp_path):
    """The task's own outputs (its video) run in a thread beside the record: they get
    the reported parameters and the video format, and their error reaches the caller
    once the other files are written."""
    task, result = run
    seen = {}

    def save(x, out_dir, compiler, video="mp4"):
        seen.update(x=x, video=video)
        raise OSError("No space left on device")

    config = dict(env="sphere", popsize=8, init=None)
    with pytest.raises(OSError, match="No space left"):
        outputs.write_outputs(str(tmp_path), dataclasses.replace(task, save_outputs=save),
                              result, config, video="none")
    assert seen["video"] == "none"
    np.testing.assert_array_equal(seen["x"]["w"], result.reported(None).params["w"])
    assert (tmp_path / "result.json").exists() and (tmp_path / "history.csv").exists()


def test_the_plot_is_skipped_with_a_line_without_matplotlib(tmp_path):
    code = ("import sys\n"
            "class B:\n"
            "    def find_spec(self, n, p=None, t=None):\n"
            "        if n.split('.')[0] == 'matplotlib': raise ImportError(n)\n"
            "sys.meta_path.insert(0, B())\n"
            "from jaxdmp.cli import outputs\n"
            "from jaxdmp.training import History\n"
            f"outputs.plot_learning_curve(History.empty(), 8, {str(tmp_path / 'c.png')!r})\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "no matplotlib" in r.stderr and "jaxdmp[plot]" in r.stderr
    assert not (tmp_path / "c.png").exists()
