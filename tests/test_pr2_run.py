"""End to end on loopback: `grc serve-sim` + `grc run --backend pr2` on the quick scenario."""

import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from click.testing import CliRunner

from grc.cli.main import main
from grc import logs

ROOT = Path(__file__).resolve().parent.parent


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture()
def pr2_scenario(tmp_path):
    data = yaml.safe_load((ROOT / "scenarios" / "quick.yaml").read_text())
    port = free_port()
    data["backend"] = {"name": "sim", "pr2": {"port": port, "reset_service": "/grc_sim/reset", "connection_timeout": 20.0}}
    path = tmp_path / "quick.yaml"
    path.write_text(yaml.safe_dump(data))
    server = subprocess.Popen([sys.executable, "-m", "grc", "serve-sim", str(path), "--port", str(port)],
                              cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
            break
        except OSError:
            assert server.poll() is None, server.stderr.read().decode()
            time.sleep(0.1)
    yield path
    server.terminate()
    server.wait(timeout=20)


def test_pr2_backend_over_simulated_pr2_matches_sim_backend(pr2_scenario, tmp_path):
    args = ["run", str(pr2_scenario), "--runs", "1", "--workers", "1", "--controller", "open-loop",
            "--controller", "grc-one-step", "--camera-every", "0"]
    r = CliRunner().invoke(main, [*args, "--backend", "pr2", "--out", str(tmp_path / "pr2")], catch_exceptions=False)
    assert r.exit_code == 0, r.output
    # The simulated PR2's camera images exactly the map (calibration 'ideal'), so the sim
    # run it is compared with does too.
    r = CliRunner().invoke(main, [*args, "--backend", "sim", "--set", "camera.margin=0", "--out", str(tmp_path / "sim")],
                           catch_exceptions=False)
    assert r.exit_code == 0, r.output
    for controller in ("open-loop", "grc-one-step"):
        over_ros = logs.read_run(tmp_path / "pr2" / "quick" / controller / "run-000.mcap")
        direct = logs.read_run(tmp_path / "sim" / "quick" / controller / "run-000.mcap")
        assert over_ros.meta["backend"] == "pr2" and over_ros.summary["status"] == "complete"
        assert len(over_ros.steps) == len(direct.steps)
        # The same seed drives both sims, but the PR2 path draws its random numbers in
        # another order (extra frames, lifted reset), so agreement is statistical:
        # within 10% of total cost, and open loop within 3 mm of every reached position (the
        # actuator noise, 0.5 mm std). GRC feeds the differing noise back through its
        # corrections (each up to alpha x 5 mm = 10 mm), so its paths agree to 6 mm (seen: 4.4).
        assert over_ros.summary["total_cost"] == pytest.approx(direct.summary["total_cost"], rel=0.10)
        tolerance = 3e-3 if controller == "open-loop" else 6e-3
        for a, b in zip(over_ros.steps, direct.steps):
            assert abs(a["reached"][0] - b["reached"][0]) < tolerance and abs(a["reached"][1] - b["reached"][1]) < tolerance
