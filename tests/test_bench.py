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
    assert [row["popsize"] for row in r["rows"]] == [4, 256]
    assert r["devices"] >= 1 and r["ratio_vs_native"] > 0
    row = r["rows"][1]
    assert row["ours_steps_per_s"] > 0 and row["native_steps_per_s"] > 0
    assert row["ratio"] == pytest.approx(row["ours_steps_per_s"] / row["native_steps_per_s"])
