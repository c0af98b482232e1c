"""The docs site (issue 34 item 6): MkDocs builds from docs/ and the docstrings in strict mode, so a
broken link or a page missing from the build fails CI."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def test_docs_site_builds_strictly(tmp_path):
    pytest.importorskip("mkdocstrings_handlers.python")
    args = [
        sys.executable,
        "-m",
        "mkdocs",
        "build",
        "--strict",
        "-f",
        str(ROOT / "mkdocs.yml"),
        "-d",
        str(tmp_path),
    ]
    done = subprocess.run(args, capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert done.returncode == 0, done.stderr[-3000:]
    reference = (tmp_path / "reference" / "index.html").read_text()
    assert "FlingEnv" in reference and "env_preset" in reference  # the API pages come from the docstrings
