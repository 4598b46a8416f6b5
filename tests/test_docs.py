"""The documentation site builds with no warning: every cross-reference into the API
resolves and every page is in the navigation (mkdocs build --strict)."""

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_mkdocs_builds_strict(tmp_path):
    mkdocs = shutil.which("mkdocs") or str(Path(sys.executable).with_name("mkdocs"))
    r = subprocess.run([mkdocs, "build", "--strict", "--site-dir", str(tmp_path / "site")],
                       cwd=ROOT, capture_output=True, text=True, timeout=600,
                       env={"PATH": str(Path(sys.executable).parent), "NO_MKDOCS_2_WARNING": "1",
                            "MPLBACKEND": "Agg", "HOME": str(tmp_path)})
    assert r.returncode == 0, r.stderr[-4000:]
    api = (tmp_path / "site" / "api" / "index.html").read_text()
    for name in ("jaxdmp.training.train", "jaxdmp.fit.fit", "jaxdmp_envs.walker.make_task"):
        assert name in api
    assert 'href="../api/#jaxdmp.dmp.forcing"' in (
        tmp_path / "site" / "formulations" / "index.html").read_text()
