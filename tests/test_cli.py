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
from jaxdmp.tasks import registry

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


ENTRY = """
import atexit, sys
from jaxdmp.cli import entry
atexit.register(lambda: print("torn down", flush=True))
sys.argv = ["jaxdmp-train", *sys.argv[1:]]
entry()
"""


@pytest.mark.parametrize("flags, code, line", [
    (["--env", "toy", "--popsize", "6", "--generations", "2", "--no-progress"], 0, "wrote"),
    (["--env", "toy", "--popsize", "6", "--report", "champion"], 2, "--report champion"),
])
def test_the_console_script_ends_with_mains_code_and_skips_the_teardown(tmp_path, flags, code,
                                                                         line):
    # one process: its last lines arrive, and the interpreter's teardown (atexit) is skipped
    proc = subprocess.run([sys.executable, "-c", ENTRY, *flags, "--out", str(tmp_path / "run")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == code, proc.stderr
    assert line in proc.stdout + proc.stderr
    assert "torn down" not in proc.stdout
    if code == 0:
        assert json.loads((tmp_path / "run" / "result.json").read_text())["generations"] == 2
        assert (tmp_path / "run" / "best_params.npz").exists()


def test_unknown_task_in_the_library():
    with pytest.raises(ValueError, match="unknown env 'moon'; known: dog, quadruped, "
                                         "quadruped_full, robot, toy"):
        tasks.make("moon")


def _stopped_by(signum, out) -> tuple[subprocess.Popen, str]:
    """A long run started as a terminal would (the default SIGINT handler: pytest
    started as a background job of a non-interactive shell ignores SIGINT, and a child
    inherits that), sent ``signum`` once its first checkpoint exists; (process, stderr)."""
    cmd = [sys.executable, "-m", "jaxdmp.cli", *ARGS, "--generations", "100000",
           "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    ck = out / "checkpoint.npz"
    deadline = time.time() + 120
    while not ck.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.2)
    assert ck.exists(), proc.stderr.read() if proc.poll() is not None else "no checkpoint"
    proc.send_signal(signum)
    return proc, proc.communicate(timeout=120)[1]


@pytest.mark.slow
def test_ctrl_c_writes_a_checkpoint_and_exits_cleanly(tmp_path):
    proc, err = _stopped_by(signal.SIGINT, tmp_path)
    ck = tmp_path / "checkpoint.npz"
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
    monkeypatch.setitem(registry._REGISTRY, "flat", flat_task)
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


def test_a_run_reports_its_champion_and_report_mean_the_final_mean(tmp_path, monkeypatch,
                                                                    capsys, drifting_task):
    """The drifting task's final mean fails the criterion it met: the run hands back
    its champion, and ``--report mean`` the final mean, as the command did before it
    kept champions; the training itself is the same."""
    monkeypatch.setitem(registry._REGISTRY, "drift", drifting_task)
    monkeypatch.setenv("JAXDMP_PROGRAM_CACHE", "off")  # the task is not in the digest
    flags = ["--env", "drift", "--popsize", "8", "--seed", "3", "--generations", "12",
             "--no-progress"]
    champ, mean = tmp_path / "champion", tmp_path / "mean"
    assert cli.main([*flags, "--out", str(champ)]) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert cli.main([*flags, "--out", str(mean), "--report", "mean"]) == 0
    mean_line = capsys.readouterr().out.strip().splitlines()[-1]
    rc, rm = (json.loads((d / "result.json").read_text()) for d in (champ, mean))
    g = rc["champion"]["generation"]
    assert rc["reported_params"] == "champion" and rc["reported_generation"] == g
    assert rc["reported_meets_criterion"] is True and rc["metrics"]["x0"] < 0.5
    assert rc["final_mean_meets_criterion"] is False and rc["final_mean_metrics"]["x0"] >= 0.5
    assert f"reported the champion (generation {g}), which meets the criterion" in line
    assert rm["reported_params"] == "mean" and rm["reported_generation"] == 12
    assert rm["metrics"] == rm["final_mean_metrics"] == rc["final_mean_metrics"]
    assert rm["reported_meets_criterion"] is False
    assert (f"reported the final mean (generation 12), which does not meet the criterion "
            f"(the champion is generation {g})") in mean_line
    with np.load(mean / "checkpoint.npz") as ck:
        np.testing.assert_array_equal(np.load(mean / "best_params.npz")["params"],
                                      ck["state/.mean"])
        np.testing.assert_array_equal(np.load(champ / "best_params.npz")["params"],
                                      ck["passes/params"][-1])
        assert int(ck["passes/generation"][-1]) == g
    rows = [list(csv.DictReader((d / "history.csv").open())) for d in (champ, mean)]
    for a, b in zip(*rows, strict=True):
        assert {k: v for k, v in a.items() if k != "wall_s"} == {
            k: v for k, v in b.items() if k != "wall_s"}
    assert rows[0][g - 1]["criterion_passed"] == "1"
    assert {r["criterion_passed"] for r in rows[0][g:]} == {"0"}


@pytest.mark.parametrize("flags, message", [
    (["--report", "last"], "argument --report: invalid choice: 'last'"),
    (["--report", "champion"], "--report champion needs a task with a criterion"),
])
def test_bad_report_exits_2_with_one_line(tmp_path, capsys, flags, message):
    try:
        code = run(tmp_path, "--generations", "1", *flags)
    except SystemExit as e:
        code = e.code
    assert code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert [x for x in err.splitlines() if message in x]


@pytest.mark.slow
def test_sigterm_writes_a_checkpoint_exits_143_and_resumes_to_the_same_end(tmp_path):
    """A scheduler's SIGTERM ends the run as Ctrl-C does: the checkpoint of the last
    generation recorded, one line, exit 143; the resumed run ends where the
    uninterrupted one ends."""
    out = tmp_path / "stopped"
    proc, err = _stopped_by(signal.SIGTERM, out)
    ck = out / "checkpoint.npz"
    assert proc.returncode == 143, err
    assert "terminated (SIGTERM) at generation" in err and "continue with --resume" in err
    assert "Traceback" not in err
    done = int(np.load(ck)["generation"])
    assert done >= 2
    end = str(done + 2)
    assert run(out, "--generations", end, "--resume") == 0
    assert run(tmp_path / "whole", "--generations", end) == 0
    ra, rb = (json.loads((d / "result.json").read_text()) for d in (out, tmp_path / "whole"))
    assert ra["best_cost"] == rb["best_cost"] and ra["metrics"] == rb["metrics"]
    np.testing.assert_array_equal(np.load(out / "best_params.npz")["params"],
                                  np.load(tmp_path / "whole" / "best_params.npz")["params"])
