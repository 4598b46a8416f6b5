"""The documentation is true to the code: every Python block of the README and of the
docs runs (mktestdocs), and the site builds with no warning: every cross-reference into
the API resolves and every page is in the navigation (mkdocs build --strict)."""

import shutil
import subprocess
import sys
from pathlib import Path

import mktestdocs
import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]


@pytest.mark.parametrize("page", [p for p in PAGES if "```python" in p.read_text()],
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_every_python_block_runs(page, tmp_path, monkeypatch):
    """The page's Python blocks, in order, in one namespace (a block may use what an
    earlier one defined), from an empty working folder."""
    monkeypatch.chdir(tmp_path)
    mktestdocs.check_md_file(page, memory=True)


def test_mkdocs_builds_strict(tmp_path):
    mkdocs = shutil.which("mkdocs") or str(Path(sys.executable).with_name("mkdocs"))
    r = subprocess.run([mkdocs, "build", "--strict", "--site-dir", str(tmp_path / "site")],
                       cwd=ROOT, capture_output=True, text=True, timeout=600,
                       env={"PATH": str(Path(sys.executable).parent), "NO_MKDOCS_2_WARNING": "1",
                            "MPLBACKEND": "Agg", "HOME": str(tmp_path)})
    assert r.returncode == 0, r.stderr[-4000:]
    api = (tmp_path / "site" / "api" / "index.html").read_text()
    for name in ("jaxdmp.training.loop.train", "jaxdmp.dmp.fit.fit", "jaxdmp_envs.walker.make_task"):
        assert name in api
    assert 'href="../api/#jaxdmp.dmp.systems.forcing"' in (
        tmp_path / "site" / "formulations" / "index.html").read_text()
