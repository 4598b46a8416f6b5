"""Faults at the command's boundary, tried on purpose: each ends with one line on
stderr and its documented exit code, never a traceback (docs: the fault table)."""

import errno
import fcntl
import os
import shutil
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from jaxdmp import cli
from jaxdmp.training import checkpoint

ARGS = ["--env", "toy", "--popsize", "6", "--seed", "3", "--no-progress", "--checkpoint-every", "5"]


def run(out, *extra):
    return cli.main([*ARGS, "--out", str(out), *extra])


def one_line(err: str) -> str:
    assert "Traceback" not in err, err
    lines = [x for x in err.strip().splitlines() if x.startswith("jaxdmp-train:")]
    assert len(lines) == 1, err
    return lines[0]


def test_out_is_a_file(tmp_path, capsys):
    f = tmp_path / "taken"
    f.write_text("x")
    assert run(f, "--generations", "1") == cli.EXIT_IO
    assert "is a file, not a folder" in one_line(capsys.readouterr().err)


def test_physics_for_an_env_without_physics(tmp_path, capsys):
    assert run(tmp_path, "--generations", "1", "--physics", "native") == cli.EXIT_USAGE
    assert "has no physics backends" in one_line(capsys.readouterr().err)


@pytest.mark.parametrize("model", ["broken", "missing"])
def test_an_env_whose_model_does_not_load(tmp_path, capsys, monkeypatch, model):
    from jaxdmp_envs import walker

    xml = tmp_path / "walker.xml"
    if model == "broken":
        xml.write_text(walker.XML.read_text().replace("</mujoco>", ""))
    monkeypatch.setattr(walker.Walker, "xml", xml)
    assert cli.main(["--env", "walker", "--generations", "1", "--no-progress",
                     "--out", str(tmp_path / "run")]) == cli.EXIT_IO
    line = one_line(capsys.readouterr().err)
    assert f"cannot load the MJCF model {xml}" in line
    assert ("XML parse error" in line) if model == "broken" else ("Error opening file" in line)


def test_an_unknown_stop_condition(capsys):
    with pytest.raises(SystemExit) as e:
        cli.parse_args(["--stop-on", "criterion,tolxx"])
    assert e.value.code == cli.EXIT_USAGE
    assert "unknown condition 'tolxx'" in capsys.readouterr().err


def test_a_second_run_on_the_same_out_is_refused(tmp_path, capsys):
    tmp_path.mkdir(exist_ok=True)
    with open(tmp_path / cli.LOCK, "a+") as held:  # as a running jaxdmp-train holds it
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        held.write("pid 4242")
        held.flush()
        assert run(tmp_path, "--generations", "1") == cli.EXIT_IO
    line = one_line(capsys.readouterr().err)
    assert "in use by another run (pid 4242)" in line and "another --out" in line
    assert run(tmp_path, "--generations", "1") == 0  # released: it runs


@pytest.mark.parametrize("damage", ["truncated", "foreign", "garbage"])
def test_a_broken_checkpoint_is_refused_on_resume(tmp_path, capsys, damage):
    assert run(tmp_path, "--generations", "5") == 0
    ck = tmp_path / cli.CHECKPOINT
    if damage == "truncated":
        ck.write_bytes(ck.read_bytes()[: len(ck.read_bytes()) // 2])
    elif damage == "foreign":
        np.savez(ck, leaf_0=np.zeros(3))  # an older numbered-leaf file, or anything else
    else:
        ck.write_bytes(b"not a zip file at all")
    capsys.readouterr()
    assert run(tmp_path, "--generations", "8", "--resume") == cli.EXIT_IO
    line = one_line(capsys.readouterr().err)
    assert "--resume:" in line and ("not a readable checkpoint" in line
                                     or "not a jaxdmp checkpoint" in line)


def test_a_full_disk_while_checkpointing_keeps_the_last_good_one(tmp_path, capsys,
                                                                 monkeypatch):
    """The write at generation 10 fails with ENOSPC: exit 3, the generation-5 checkpoint
    is intact, no temporary file is left, and --resume then ends where an uninterrupted
    run ends."""
    real = np.savez
    calls = []

    def savez(file, *a, **k):
        calls.append(file)
        if len(calls) == 2:
            with open(file, "wb") as f:
                f.write(b"PK\x03\x04 half")
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(file, *a, **k)

    monkeypatch.setattr(checkpoint.np, "savez", savez)
    assert run(tmp_path / "a", "--generations", "12") == cli.EXIT_IO
    line = one_line(capsys.readouterr().err)
    assert "at generation 10" in line and "No space left" in line
    assert "generation 5 is kept" in line and "--resume" in line
    assert sorted(os.listdir(tmp_path / "a")) == [cli.LOCK, cli.CHECKPOINT]
    with np.load(tmp_path / "a" / cli.CHECKPOINT) as ck:
        assert int(ck["generation"]) == 5
    monkeypatch.setattr(checkpoint.np, "savez", real)
    assert run(tmp_path / "a", "--generations", "12", "--resume") == 0
    assert run(tmp_path / "b", "--generations", "12") == 0
    np.testing.assert_array_equal(np.load(tmp_path / "a" / "best_params.npz")["params"],
                                  np.load(tmp_path / "b" / "best_params.npz")["params"])


def _namespace_or_skip():
    if os.geteuid() != 0 or shutil.which("unshare") is None:
        pytest.skip("a read-only mount needs root and unshare (CI runs as root)")
    if subprocess.run(["unshare", "-m", "true"], capture_output=True).returncode != 0:
        pytest.skip("cannot make a mount namespace")


def test_a_read_only_output_folder_fails_before_anything_compiles(tmp_path):
    """Root ignores file modes, so the folder is a read-only bind mount."""
    _namespace_or_skip()
    ro = tmp_path / "ro"
    ro.mkdir()
    cmd = (f"mount --bind {ro} {ro} && mount -o remount,bind,ro {ro} && exec "
           f"{sys.executable} -m jaxdmp.cli {' '.join(ARGS)} --generations 1 --out {ro}/run")
    t = time.perf_counter()
    r = subprocess.run(["unshare", "-m", "sh", "-c", cmd], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == cli.EXIT_IO, r.stderr[-2000:]
    assert "cannot write to the output folder" in one_line(r.stderr)
    assert "Read-only file system" in r.stderr
    assert time.perf_counter() - t < 60  # no compile happened


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def _process(i, port, out, generations, timeout=5):
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=1")
    cmd = [sys.executable, "-m", "jaxdmp.cli", *ARGS, "--generations", str(generations),
           "--coordinator", f"localhost:{port}", "--num-processes", "2", "--process-id",
           str(i), "--out", str(out / f"p{i}"), "--peer-timeout", str(timeout),
           "--checkpoint-every", "1"]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


@pytest.mark.slow
def test_a_peer_that_never_arrives_ends_the_run_within_the_timeout(tmp_path):
    """Within --peer-timeout (not JAX's 5-minute default), exit 4 and a last line that
    names the process that never came (JAX aborts the process that waits: the
    supervising parent says so)."""
    t = time.perf_counter()
    p = _process(0, _free_port(), tmp_path, 3, timeout=5)
    _, err = p.communicate(timeout=120)
    assert p.returncode == cli.EXIT_DISTRIBUTED, err[-2000:]
    line = err.strip().splitlines()[-1]
    assert line.startswith("jaxdmp-train: process 0:") and "process 1" in line, err[-2000:]
    assert "did not arrive" in line or "did not start within 5 s" in line, err[-2000:]
    assert time.perf_counter() - t < 60


@pytest.mark.slow
def test_a_peer_that_dies_mid_run_ends_the_survivor_within_the_timeout(tmp_path):
    """Process 1 is killed once the run is under way: process 0 ends within a bounded
    time (--peer-timeout 5: the coordination service's heartbeat) with exit 4 and a
    last line naming process 1, and its checkpoint resumes the run."""
    port = _free_port()
    procs = [_process(i, port, tmp_path, 100000, timeout=5) for i in range(2)]
    ck = tmp_path / "p0" / cli.CHECKPOINT
    deadline = time.time() + 240
    while not ck.exists() and time.time() < deadline and procs[0].poll() is None:
        time.sleep(0.2)
    assert ck.exists(), procs[0].communicate(timeout=10)[1][-2000:]
    procs[1].kill()
    t = time.perf_counter()
    _, err = procs[0].communicate(timeout=180)
    waited = time.perf_counter() - t
    procs[1].communicate()
    assert procs[0].returncode == cli.EXIT_DISTRIBUTED, err[-2000:]
    line = err.strip().splitlines()[-1]
    assert line.startswith("jaxdmp-train: process 0: process 1 of the run over 2 processes "
                           "stopped responding"), err[-2000:]
    assert "--resume" in line
    assert waited < 90, waited
    with np.load(ck) as saved:
        assert int(saved["generation"]) >= 1
