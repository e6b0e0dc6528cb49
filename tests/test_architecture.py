"""The architecture is enforced, not hoped for: import-linter's contracts in pyproject.toml
(stages import only downward; grc.core imports no I/O, plotting, physics, ROS, CLI or
table library; only the CLI imports click)."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def lint(cwd: Path) -> subprocess.CompletedProcess:
    exe = shutil.which("lint-imports") or str(Path(sys.executable).with_name("lint-imports"))
    return subprocess.run([exe, "--no-cache"], cwd=cwd, capture_output=True, text=True, timeout=120)


def test_import_contracts_are_kept():
    result = lint(ROOT)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "3 kept, 0 broken" in result.stdout


@pytest.mark.parametrize(("module", "line", "contract"), [
    ("core/geometry.py", "import yaml", "The core is pure"),
    ("core/control.py", "from grc.backends import make_backend", "The core is pure"),
    ("scenario/spec.py", "import grc.run.loop", "Stages import only downward"),
    ("logs/channels.py", "from grc.backends import REGISTRY", "Stages import only downward"),
])
def test_a_forbidden_import_breaks_a_contract(tmp_path, module, line, contract):
    """The contracts bite: the same tree with one forbidden import fails."""
    shutil.copytree(ROOT / "grc", tmp_path / "grc", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    target = tmp_path / "grc" / module
    target.write_text(target.read_text() + f"\n{line}\n")
    result = subprocess.run([sys.executable, "-c", "import sys; from importlinter.cli import lint_imports_command; "
                             "sys.exit(lint_imports_command())", "--no-cache"],
                            cwd=tmp_path, capture_output=True, text=True, timeout=120,
                            env={"PYTHONPATH": str(tmp_path), "PATH": "/usr/bin:/bin"})
    assert result.returncode != 0
    broken = [ln for ln in result.stdout.splitlines() if ln.endswith("BROKEN")]
    assert any(ln.startswith(contract) for ln in broken), result.stdout + result.stderr
