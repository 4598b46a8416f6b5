"""The via-point task (jaxdmp.tasks.viapoint): its cost, and CMA-ES meeting its criterion
within dmpbbo's budget of 375 rollouts."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxdmp import cli, tasks
from jaxdmp.tasks import viapoint


def test_the_cost_is_the_via_point_distance_plus_the_acceleration_term():
    task = tasks.make("viapoint")
    assert task.x0.shape == (2, 10) and task.final == "mean"
    m = jax.jit(task.metrics)(task.x0)
    # the straight fit passes (0.3 s along a minimum-jerk line) far from (0.4, 0.7)
    t, y = viapoint.min_jerk()
    line = y[np.searchsorted(t, 0.3)]
    assert abs(float(m["viapoint_error_m"]) - np.linalg.norm(line - viapoint.VIAPOINT)) < 0.08
    np.testing.assert_allclose(float(m["cost"]),
                               float(m["viapoint_error_m"] + m["acceleration_cost"]), rtol=1e-6)
    np.testing.assert_allclose(float(task.cost(task.x0)), float(m["cost"]), rtol=1e-6)
    assert float(m["end_error_m"]) < 1e-2
    assert not task.criterion(m)
    with pytest.raises(ValueError, match="init must be"):
        tasks.make("viapoint", init="random")


def test_training_meets_the_criterion_within_dmpbbos_budget(tmp_path):
    # One seed's rollout count depends on float rounding, which differs between CPUs
    # (XLA vectorizes for the machine's ISA) and sends CMA-ES down other paths; the claim
    # is about the seeds together: every one meets the criterion within 40 generations,
    # and their median within dmpbbo's 375 rollouts.
    counts = []
    for seed in range(5):
        out = tmp_path / f"seed{seed}"
        flags = ["--env", "viapoint", "--popsize", "15", "--generations", "40",
                 "--seed", str(seed), "--no-progress", "--out", str(out)]
        assert cli.main(flags) == 0
        r = json.loads((out / "result.json").read_text())
        assert r["criterion_rollouts"] is not None, f"seed {seed} never met the criterion"
        assert r["metrics"]["viapoint_error_m"] < 0.05 and r["metrics"]["end_error_m"] < 0.01
        counts.append(r["criterion_rollouts"])
    assert np.median(counts) <= 375, counts
    png = (tmp_path / "seed0" / "viapoint.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10000
    # what the run hands back is its champion, and it meets the criterion
    r = json.loads((tmp_path / "seed0" / "result.json").read_text())
    assert r["reported_params"] == "champion" and r["reported_meets_criterion"] is True
    saved = np.load(tmp_path / "seed0" / "best_params.npz")["params"]
    m = tasks.make("viapoint").metrics(jnp.asarray(saved))
    assert float(m["viapoint_error_m"]) < viapoint.CRITERION_M
