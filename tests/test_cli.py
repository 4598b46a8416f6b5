"""The training command: outputs, resume == uninterrupted, bad flags, Ctrl-C."""

import csv
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from jaxdmp import cli, tasks

ARGS = ["--env", "toy", "--popsize", "6", "--seed", "3", "--no-progress", "--checkpoint-every", "2"]


def run(out, *extra):
    return cli.main([*ARGS, "--out", str(out), *extra])


def test_writes_every_output(tmp_path):
    assert run(tmp_path, "--generations", "6") == 0
    result = json.loads((tmp_path / "result.json").read_text())
    for k in ("env", "popsize", "generations", "rollouts", "best_cost", "wall_s", "metrics"):
        assert k in result
    assert result["rollouts"] == 36 and result["env"] == "toy"
    assert set(result["metrics"]) >= {"cost", "rmse_y", "rmse_yd"}
    np.testing.assert_allclose(result["metrics"]["cost"], result["best_cost"], rtol=1e-5)
    rows = list(csv.DictReader((tmp_path / "history.csv").open()))
    assert len(rows) == 6 and float(rows[-1]["best_so_far"]) == pytest.approx(result["best_cost"])
    assert np.load(tmp_path / "best_params.npz")["params"].shape == (1, 20)
    png = (tmp_path / "learning_curve.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 5000  # a plot, not an empty file
    with np.load(tmp_path / "checkpoint.npz") as ck:
        assert int(ck["generation"]) == 6 and ck["history/best_so_far"].shape == (6,)
    assert result["constants"] == "pycma"


def test_resume_ends_where_the_uninterrupted_run_ends(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    assert run(a, "--generations", "8") == 0
    assert run(b, "--generations", "4") == 0
    assert run(b, "--generations", "8", "--resume") == 0
    ra, rb = (json.loads((d / "result.json").read_text()) for d in (a, b))
    assert ra["best_cost"] == rb["best_cost"] and rb["generations"] == 8
    np.testing.assert_array_equal(np.load(a / "best_params.npz")["params"],
                                  np.load(b / "best_params.npz")["params"])

    def history(d):  # every column but the wall clock
        return [{k: v for k, v in r.items() if k != "wall_s"}
                for r in csv.DictReader((d / "history.csv").open())]

    assert history(a) == history(b)


@pytest.mark.parametrize("flags, message", [
    (["--env", "moon"], "unknown env 'moon'"),
    (["--popsize", "1"], "--popsize must be >= 2"),
    (["--sigma", "0"], "--sigma must be > 0"),
    (["--sigma", "-1"], "--sigma must be > 0"),
    (["--generations", "0"], "--generations must be >= 1"),
    (["--resume", "--out", "/nonexistent/x"], "no checkpoint"),
])
def test_bad_flags_exit_with_a_message(capsys, flags, message):
    with pytest.raises(SystemExit) as e:
        cli.parse_args(flags)
    assert e.value.code == 2
    assert message in capsys.readouterr().err


def test_unknown_task_in_the_library():
    with pytest.raises(ValueError, match="unknown env 'moon'; known: quadruped, quadruped_full, toy"):
        tasks.make("moon")


@pytest.mark.slow
def test_ctrl_c_writes_a_checkpoint_and_exits_cleanly(tmp_path):
    cmd = [sys.executable, "-m", "jaxdmp.cli", *ARGS, "--generations", "100000",
           "--out", str(tmp_path)]
    # pytest started as a background job of a non-interactive shell ignores SIGINT, and a
    # child inherits that (Python then installs no KeyboardInterrupt handler): start the
    # run as a terminal would, with the default
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    ck = tmp_path / "checkpoint.npz"
    deadline = time.time() + 120
    while not ck.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.2)
    assert ck.exists(), proc.stderr.read() if proc.poll() is not None else "no checkpoint"
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "checkpoint written" in err
    with np.load(ck) as saved:
        assert int(saved["generation"]) >= 2
        assert saved["history/best_cost"].shape == (int(saved["generation"]),)
        assert saved["history/wall_s"].shape == (int(saved["generation"]),)
    # and it resumes from there
    assert run(tmp_path, "--generations", str(int(np.load(ck)["generation"]) + 2), "--resume") == 0
    assert os.path.exists(tmp_path / "result.json")


def flat_task():
    """A constant cost: CMA-ES cannot rank it, so pycma's flat-fitness stop holds."""
    import jax.numpy as jnp

    return tasks.Task(name="flat", x0=jnp.zeros(3), cost=lambda x: 0.0 * x[0],
                      metrics=lambda x: {"cost": 0.0 * x[0]}, sigma=0.5)


def test_stop_on_ends_the_run_and_result_json_says_why(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(tasks._REGISTRY, "flat", flat_task)
    flags = ["--env", "flat", "--popsize", "6", "--no-progress", "--generations", "50"]
    assert cli.main([*flags, "--out", str(tmp_path), "--stop-on", "flatfitness,tolx"]) == 0
    assert "stopped on flatfitness" in capsys.readouterr().out
    r = json.loads((tmp_path / "result.json").read_text())
    assert r["stopped"] == {"reason": "flatfitness", "generation": 2, "conditions": ["flatfitness"]}
    assert r["generations"] == 2 and r["stop_on"] == "tolx,flatfitness"
    assert len(list(csv.DictReader((tmp_path / "history.csv").open()))) == 2
    # the conditions are part of the run: a resume with others is refused
    assert cli.main([*flags, "--out", str(tmp_path), "--resume"]) == 2
    plain = tmp_path / "plain"
    assert cli.main([*flags, "--generations", "4", "--out", str(plain)]) == 0
    r = json.loads((plain / "result.json").read_text())
    assert r["stopped"]["reason"] == "generations" and r["generations"] == 4


@pytest.mark.slow
def test_x64_runs_in_float64_resumes_and_equals_itself(tmp_path):
    def x64(out, *extra):  # a process of its own: float64 is a process-wide JAX setting
        cmd = [sys.executable, "-m", "jaxdmp.cli", *ARGS, "--x64", "--out", str(out), *extra]
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
        assert p.returncode == 0, p.stderr

    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    x64(a, "--generations", "6")
    x64(b, "--generations", "6")
    x64(c, "--generations", "3")
    x64(c, "--generations", "6", "--resume")
    params = [np.load(d / "best_params.npz")["params"] for d in (a, b, c)]
    assert params[0].dtype == np.float64
    np.testing.assert_array_equal(params[0], params[1])
    np.testing.assert_array_equal(params[0], params[2])
    with np.load(a / "checkpoint.npz") as ck:
        assert ck["state/.mean"].dtype == np.float64 and ck["state/.C"].dtype == np.float64
    assert json.loads((a / "result.json").read_text())["x64"] is True
    # a float32 resume of a float64 run is refused
    assert run(c, "--generations", "8", "--resume") == 2
