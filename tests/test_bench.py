"""The rollout benchmark runs end to end on a tiny setting and writes its JSON (speed
itself is measured by running the script, never by tests)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "bench_rollouts.py"


@pytest.mark.slow
def test_bench_rollouts_writes_rows_and_the_ratio(tmp_path):
    out = tmp_path / "bench.json"
    cmd = [sys.executable, str(SCRIPT), "--out", str(out), "--pops", "4", "256", "--seconds",
           "0.05", "--repeats", "1", "--envs", "walker"]
    subprocess.run(cmd, check=True, capture_output=True, timeout=600)
    r = json.loads(out.read_text())
    assert [(row["popsize"], row["backend"]) for row in r["rows"]] == [
        (p, b) for p in (4, 256) for b in ("mjx", "native_full", "native")]
    by = {(row["popsize"], row["backend"]): row for row in r["rows"]}
    assert r["ratio_vs_native"] == by[256, "mjx"]["ratio"]
    assert r["native_backend_ratio"] == by[256, "native_full"]["ratio"]
    for row in r["rows"]:  # each backend against the raw rollout of its own controls
        assert row["ratio"] == pytest.approx(row["steps_per_s"] / row["raw_steps_per_s"])
        assert row["physics_steps"] == 10  # 0.05 s of 5 ms steps
    # the two rows of a population size time the same raw rollout
    assert by[256, "mjx"]["raw_steps_per_s"] == by[256, "native"]["raw_steps_per_s"]
