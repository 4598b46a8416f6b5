"""Rendering never stops training: the OpenGL backend is chosen from the libraries that
load, and a machine without any trains and skips only the video."""

import json
import os
import shutil
import subprocess
import sys

import pytest
from jaxdmp_envs import opengl


def test_the_backend_is_chosen_at_render_time_and_the_environment_is_left_as_it_was(
        monkeypatch):
    import mujoco  # noqa: F401  (MUJOCO_GL is read at its import, not here)

    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.delenv("PYOPENGL_PLATFORM", raising=False)
    monkeypatch.setattr(opengl, "_unavailable", [])
    before = dict(os.environ)
    monkeypatch.setattr(opengl, "loads", lambda lib: False)
    assert opengl.context_class() == (None, "neither libEGL nor libOSMesa loads")
    assert opengl.DEBIAN_PACKAGES in opengl.missing_message()
    monkeypatch.setenv("MUJOCO_GL", "disable")
    assert opengl.context_class() == (None, "MUJOCO_GL=disable")
    monkeypatch.delenv("MUJOCO_GL")
    monkeypatch.undo()  # the real loader: EGL where libEGL loads (CI installs Mesa's)
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.delenv("PYOPENGL_PLATFORM", raising=False)
    monkeypatch.setattr(opengl, "_unavailable", [])
    if not opengl.backend_available("egl"):
        pytest.skip("no libEGL here")
    cls, why = opengl.context_class()
    assert why is None and cls.__module__ == "mujoco.egl"
    assert dict(os.environ) == {k: v for k, v in before.items()}  # PYOPENGL_PLATFORM put back


def test_the_loader_check_is_real():
    assert not opengl.loads("libjaxdmp-no-such-library.so.0")
    assert opengl.loads("libc.so.6")


def _gl_libraries() -> list[str]:
    out = subprocess.run(["ldconfig", "-p"], capture_output=True, text=True).stdout
    names = ("libEGL", "libOSMesa")
    return sorted({line.split("=>")[-1].strip() for line in out.splitlines()
                   if any(n in line for n in names) and "=>" in line})


def _namespace_or_skip():
    if os.geteuid() != 0 or shutil.which("unshare") is None:
        pytest.skip("hiding libraries needs root and unshare (CI runs as root)")
    probe = subprocess.run(["unshare", "-m", "true"], capture_output=True)
    if probe.returncode != 0:
        pytest.skip(f"cannot make a mount namespace: {probe.stderr.decode().strip()}")


def _without_opengl(command: str) -> str:
    """A shell line that runs ``command`` with every libEGL and libOSMesa on the
    loader's path replaced by /dev/null, in a private mount namespace."""
    mounts = "".join(f"mount --bind /dev/null {lib} && " for lib in _gl_libraries())
    return f"unshare -m sh -c '{mounts}exec {command}'"


def test_walker_trains_on_a_machine_without_opengl(tmp_path):
    """The README's first command on a machine without libEGL and libOSMesa: it trains,
    writes its outputs and skips the video with one line naming the packages. With
    MUJOCO_GL=egl or osmesa set, whose library does not load, ``import mujoco`` alone
    crashes inside PyOpenGL; ``import jaxdmp_envs`` works, and leaves MUJOCO_GL as it
    was."""
    _namespace_or_skip()
    py = sys.executable
    for asked in ("", "egl", "osmesa"):
        out = tmp_path / (asked or "default")
        env = dict(os.environ, MUJOCO_GL=asked) if asked else {
            k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
        if asked != "":  # importing is the part that crashed
            script = tmp_path / "import_envs.py"
            script.write_text("import os\nimport jaxdmp_envs, mujoco\nprint(os.environ['MUJOCO_GL'])\n")
            cmd = f"{py} {script}"
        else:  # the whole command, as the README gives it (its programs are cached)
            cmd = (f"{py} -m jaxdmp.cli --env walker --popsize 16 --generations 1 "
                   f"--no-progress --out {out}")
        r = subprocess.run(_without_opengl(cmd), shell=True, env=env, capture_output=True,
                           text=True, timeout=900)
        assert r.returncode == 0, r.stderr[-3000:]
        assert "Failed to import warp" not in r.stdout
        if asked != "":
            assert r.stdout.strip().splitlines()[-1] == asked
            continue
        skipped = [line for line in r.stdout.splitlines() if line.startswith("video skipped")]
        assert len(skipped) == 1 and opengl.DEBIAN_PACKAGES in skipped[0], r.stdout
        assert json.loads((out / "result.json").read_text())["generations"] == 1
        assert (out / "joint_trajectories.png").exists()
        assert not list(out.glob("gait.*[!v]"))  # a video: neither gait.mp4 nor gait.gif
