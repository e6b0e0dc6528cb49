"""Behaviour is pinned: the quick scenario's logs (2 runs x 4 controllers) match the
committed digests, wall-clock fields masked (tests/golden.py says how to regenerate them
for a deliberate change)."""

from __future__ import annotations

import json
from pathlib import Path

from click.testing import CliRunner
from golden import digests

from grc.cli.main import main

HERE = Path(__file__).resolve().parent


def test_quick_logs_match_the_committed_digests(tmp_path):
    result = CliRunner().invoke(main, ["run", str(HERE.parent / "scenarios" / "quick.yaml"), "--runs", "2",
                                       "--out", str(tmp_path), "--quiet", "--workers", "1"])
    assert result.exit_code == 0, result.output
    expected = json.loads((HERE / "data" / "golden_quick.json").read_text())
    assert digests(tmp_path / "quick") == expected
