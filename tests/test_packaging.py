"""The built wheel is a working grc on its own: from an empty directory, outside the
checkout, it lists the shipped scenarios and runs one (issue: a fresh machine)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    # Build from a copy of the tracked files: setuptools writes build/ and *.egg-info into
    # the source tree, and a clean copy is what a user's clone holds.
    src = tmp_path_factory.mktemp("src") / "grc"
    tracked = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, check=True, capture_output=True).stdout
    for name in filter(None, tracked.decode().split("\0")):
        if (ROOT / name).is_file():
            (src / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, src / name)
    out = tmp_path_factory.mktemp("dist")
    subprocess.run([sys.executable, "-m", "build", "--wheel", "--outdir", str(out), str(src)],
                   check=True, capture_output=True, text=True, timeout=600)
    (found,) = out.glob("grc_runner-*.whl")
    return found


def test_wheel_has_one_top_level_package_and_the_shipped_data(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    top = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert top == {"grc"}
    assert {"grc/scenarios/paper.yaml", "grc/scenarios/quick.yaml", "grc/cli/main.py", "grc/__main__.py"} <= set(names)
    assert any(n.endswith(".dist-info/licenses/LICENSE") for n in names)


def test_installed_wheel_runs_from_an_empty_directory(wheel, tmp_path):
    site = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--target", str(site), str(wheel)],
                   check=True, timeout=300)
    work = tmp_path / "empty"
    work.mkdir()
    # The installed copy, not the checkout: PYTHONPATH puts it before any editable install.
    env = {**os.environ, "PYTHONPATH": str(site)}
    run = lambda *args: subprocess.run([sys.executable, "-m", "grc", *args], cwd=work, env=env,  # noqa: E731
                                       capture_output=True, text=True, timeout=300)
    where = run("scenarios", "list")
    assert where.returncode == 0, where.stderr
    listed = {line.split()[0]: line.split()[1] for line in where.stdout.splitlines()}
    assert {"paper", "quick"} <= set(listed)
    assert all(Path(p).is_relative_to(site) for p in listed.values())
    done = run("run", "quick", "--runs", "1", "--controller", "open-loop", "--quiet")
    assert done.returncode == 0, done.stderr
    logs = sorted((work / "logs" / "quick").rglob("run-*.mcap"))
    assert [p.parent.name for p in logs] == ["open-loop"]
    provenance = json.loads((work / "logs" / "quick" / "provenance.json").read_text())
    assert provenance
