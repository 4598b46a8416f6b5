"""One training run over two processes (jax.distributed, CPU collectives on localhost)
equals the same run in one process with the same number of devices.

The reference has two CPU devices too: the population is split the same way, so the
compiled generation is the same. (Against one device the costs agree to float
rounding, but CMA-ES's eigendecomposition of its nearly isotropic early covariance
turns rounding into different eigenvectors and a different, equally valid, path.)"""

import json
import os
import socket
import subprocess
import sys

import numpy as np
import pytest

CMD = [sys.executable, "-m", "jaxdmp.cli", "--env", "toy", "--popsize", "8",
       "--generations", "4", "--seed", "3", "--no-progress"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def _run_two_processes(cmd, env, out, timeout):
    """Run ``cmd`` as processes 0 and 1 of one jax.distributed run (outputs in
    ``out/p0`` and ``out/p1``); both must exit 0."""
    port = _free_port()
    procs = [subprocess.Popen(cmd + ["--coordinator", f"localhost:{port}", "--num-processes",
                                     "2", "--process-id", str(i), "--out", str(out / f"p{i}")],
                              env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for i in range(2)]
    outs = [p.communicate(timeout=timeout)[0] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs


@pytest.mark.slow
def test_two_processes_give_the_one_process_result(tmp_path):
    # one CPU device per process: the population of 8 is split 4 + 4 over the processes
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=1")
    _run_two_processes(CMD, env, tmp_path, timeout=300)
    one_env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2")
    one = subprocess.run(CMD + ["--out", str(tmp_path / "one")], env=one_env,
                         capture_output=True, text=True, timeout=300)
    assert one.returncode == 0, one.stderr
    two = json.loads((tmp_path / "p0" / "result.json").read_text())
    ref = json.loads((tmp_path / "one" / "result.json").read_text())
    assert two["processes"] == 2 and two["devices"] == 2
    assert ref["processes"] == 1 and ref["devices"] == 2
    assert not (tmp_path / "p1" / "result.json").exists()  # only process 0 writes
    assert two["best_cost"] == pytest.approx(ref["best_cost"], rel=1e-5)
    a = np.load(tmp_path / "p0" / "best_params.npz")
    b = np.load(tmp_path / "one" / "best_params.npz")
    for k in b.files:
        np.testing.assert_allclose(a[k], b[k], rtol=1e-5, atol=1e-6)


@pytest.mark.slow
def test_native_physics_over_two_processes(tmp_path):
    """--physics native over two processes: each simulates its half of the population
    in its own C MuJoCo thread pool (a pure_callback under shard_map over the
    processes' devices), and process 0 writes the run. (Its path is not the one-process
    run's: the DMP targets of a half population round differently in the last bit, and
    the walker's falls turn that into other costs.)"""
    cmd = [sys.executable, "-m", "jaxdmp.cli", "--env", "walker", "--physics", "native",
           "--popsize", "6", "--generations", "3", "--seed", "1", "--no-progress"]
    # one CPU device per process, no video (it is not what this tests)
    env = dict(os.environ, MUJOCO_GL="disable",
               XLA_FLAGS="--xla_force_host_platform_device_count=1")
    _run_two_processes(cmd, env, tmp_path, timeout=600)
    two = json.loads((tmp_path / "p0" / "result.json").read_text())
    assert two["processes"] == 2 and two["devices"] == 2 and two["physics"] == "native"
    assert two["rollouts"] == 18 and np.isfinite(two["best_cost"])
    assert not (tmp_path / "p1" / "result.json").exists()  # only process 0 writes
    rows = np.loadtxt(tmp_path / "p0" / "history.csv", delimiter=",", skiprows=1, ndmin=2)
    assert rows.shape[0] == 3 and np.all(np.diff(rows[:, 5]) <= 0)  # best so far never rises


@pytest.mark.slow
def test_closed_loop_randomized_training_over_two_processes(tmp_path):
    """--feedback phase_reset --randomize over two processes: the closed-loop episodes
    and the drawn condition's lax.cond under shard_map over the processes' devices.
    (The one-process reference is the toy's test above: the sharded generation is the
    same program whatever the cost.) Each process compiles its generation and then the
    two meet, so a compile that takes minutes longer in one of them does not time out
    the first collective. The task has no criterion: a check over processes runs in the
    toy's test above and in the native one, and here it would be one more walker program
    for each process to compile."""
    # 1 s episodes (a task registered in the process itself, so each process runs the
    # command's worker directly rather than under its supervisor, which starts a fresh
    # interpreter; tests/distributed_task.py)
    code = ("import os, sys; from jaxdmp import cli, tasks; "
            f"sys.path.insert(0, {os.path.dirname(__file__)!r}); import distributed_task; "
            "os.environ[cli.WORKER] = '1'; "
            "tasks.register('walker_1s', distributed_task.walker_1s); "
            "sys.exit(cli.main(sys.argv[1:]))")
    cmd = [sys.executable, "-c", code, "--env", "walker_1s", "--feedback", "phase_reset",
           "--randomize", "--popsize", "4", "--generations", "2", "--seed", "2",
           "--no-progress", "--video", "none"]  # the outputs' videos are tested elsewhere
    env = dict(os.environ, MUJOCO_GL="disable",
               XLA_FLAGS="--xla_force_host_platform_device_count=1")
    _run_two_processes(cmd, env, tmp_path, timeout=900)
    two = json.loads((tmp_path / "p0" / "result.json").read_text())
    assert two["processes"] == 2 and two["devices"] == 2
    assert two["feedback"] == "phase_reset" and two["randomize"] is True
    assert two["rollouts"] == 8 and np.isfinite(two["best_cost"])
    assert not (tmp_path / "p1" / "result.json").exists()  # only process 0 writes
    assert (tmp_path / "p0" / "rough_trajectories.npz").exists()  # and its rough-ground outputs
