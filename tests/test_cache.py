"""The persistent compilation cache: on by default in a documented folder, and it fills."""

import os
import subprocess
import sys

from jaxdmp.cli import cache


def test_cache_folder_default_override_and_off(monkeypatch, tmp_path):
    monkeypatch.delenv("JAXDMP_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache.cache_dir() == str(tmp_path / "xdg" / "jaxdmp" / "jax")
    monkeypatch.setenv("JAXDMP_CACHE_DIR", str(tmp_path / "mine"))
    assert cache.cache_dir() == str(tmp_path / "mine")
    monkeypatch.setenv("JAXDMP_CACHE_DIR", "off")
    assert cache.cache_dir() is None and cache.enable_compilation_cache() is None


def test_training_command_fills_the_cache(tmp_path):
    folder = tmp_path / "cache"
    env = dict(os.environ, JAXDMP_CACHE_DIR=str(folder))
    cmd = [sys.executable, "-m", "jaxdmp.cli", "--env", "toy", "--popsize", "8",
           "--generations", "1", "--no-progress", "--out", str(tmp_path / "run")]
    subprocess.run(cmd, check=True, env=env, capture_output=True, timeout=300)
    assert folder.is_dir() and any(folder.iterdir())  # compiled executables were written
