"""A Dask run whose parent is SIGKILLed leaves no scheduler, nanny or worker behind (issue 12)."""

import subprocess
import sys
import time
from pathlib import Path

import pytest

from test_run_faults import QUICK, ROOT, _children, _survivors_of_a_kill

pytest.importorskip("distributed")


def _descendants(pid: int) -> set[int]:
    found, todo = set(), [pid]
    while todo:
        kids = _children(todo.pop())
        todo += list(kids - found)
        found |= kids
    return found


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
def test_sigkill_of_the_parent_takes_the_local_dask_cluster_with_it(tmp_path):
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "grc", "run", QUICK, "--out", str(out), "--runs", "6",
                             "--workers", "2", "--executor", "dask", "--camera-every", "1"], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    kids: set[int] = set()
    while time.monotonic() < deadline and proc.poll() is None and not list(out.glob("quick/*/run-*.mcap")):
        kids |= _descendants(proc.pid)
        time.sleep(0.05)
    kids |= _descendants(proc.pid)
    assert proc.poll() is None, "the run finished before it could be killed"
    assert len(kids) >= 2, kids  # the cluster's processes
    assert _survivors_of_a_kill(proc, kids, wait=60) == []
