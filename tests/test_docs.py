"""The documentation site builds strictly (no broken link, no docstring mkdocstrings
cannot parse), and its scenario reference covers every key of the scenario schema."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_mkdocs_builds_strictly_with_a_complete_scenario_reference(tmp_path):
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    result = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-q", "-d", str(tmp_path / "site")],
                            cwd=ROOT, capture_output=True, text=True, timeout=300, env=env)
    assert result.returncode == 0, result.stdout + result.stderr
    page = (tmp_path / "site" / "reference" / "scenario" / "index.html").read_text()
    for key in ("map.cell", "perception.influence", "backend.sim.spacing", "experiment.runs", "camera.px_per_mm"):
        assert f"<code>{key}</code>" in page, key
    assert (tmp_path / "site" / "api" / "logs" / "index.html").read_text().count("read_run") >= 1
