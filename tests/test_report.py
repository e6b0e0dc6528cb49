"""grc report: statistics on known numbers, figures and files end to end on synthetic logs."""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from grc.backends import scenario_from_data
from grc import logs, report

#: A small scenario of our own (not scenarios/quick.yaml, which may change under us).
SCENARIO = {
    "name": "quick",
    "map": {"width": 0.24, "height": 0.26, "cell": 0.005},
    "blocks": [{"name": "L", "rect": [0.000, 0.090, 0.080, 0.060]},
               {"name": "R", "rect": [0.160, 0.090, 0.080, 0.060]}],
    "start": [0.120, 0.025, 0.0],
    "goal": [0.120, 0.200, 0.0],
    "perturbations": [{"op": "narrow", "between": ["L", "R"], "by": 0.006, "shift": 0.010}],
    "passages": [{"name": "passage 1", "region": [0.0, 0.030, 0.24, 0.170]}],
    "experiment": {"runs": 2, "seed": 7, "controllers": [
        {"name": "open-loop", "kind": "open_loop"}, {"name": "grc-zero-step", "kind": "grc", "lookahead": 0},
        {"name": "grc-one-step", "kind": "grc", "lookahead": 1}]},
}
START_NS = 1_700_000_000_000_000_000
N_STEPS = 30
PASSAGE = (10, 20)  # states of "passage 1", inclusive
#: name -> (kind, lookahead, cost scale, lateral pattern)
CONTROLLERS = {
    "open-loop": ("open_loop", None, 3.0, "steady"),
    "grc-zero-step": ("grc", 0, 1.5, "zigzag"),
    "grc-one-step": ("grc", 1, 1.0, "steady"),
}


# ---------------------------------------------------------------- synthetic logs
def synthetic_cost(scale: float, n: int, run: int) -> float:
    """Incremental cost: 10x inside the passage, +0.1 per run index."""
    return scale * (10.0 if PASSAGE[0] <= n <= PASSAGE[1] else 1.0) + 0.1 * run


def synthetic_lateral(pattern: str, n: int) -> float:
    """Metres: zigzag +-2 mm in the passage (0 outside), steady +1 mm everywhere."""
    if pattern == "zigzag":
        return 0.002 * (-1) ** n if PASSAGE[0] <= n <= PASSAGE[1] else 0.0
    return 0.001


def _frame_image(s, n: int) -> np.ndarray:
    """A camera frame like the sim's (1 px/mm, row 0 at y = 0): the real blocks, squeezed by n % 3 px."""
    import cv2

    img = np.full((round(s.real.height * 1e3), round(s.real.width * 1e3), 3), 225, np.uint8)
    for b in s.real.blocks:
        poly = b.polygon * 1e3
        poly[:, 0] += np.sign(poly[:, 0] - s.real.width * 500) * (n % 3)
        cv2.fillPoly(img, [np.rint(poly).astype(np.int32)], (60, 150, 235))
    return img


def write_experiment(root: Path, controllers=None, runs: int = 3, *, frames: bool = True, lateral: bool = True,
                     abort: dict | None = None, scale: dict | None = None, name: str = "quick",
                     summary_patch: dict | None = None, sha: dict | None = None,
                     replans: dict | None = None) -> Path:
    """Write ``root/<name>/<controller>/run-NNN.mcap`` the way the executor does.

    ``abort``: {controller: (run, last_state)} runs that stop early (status aborted).
    ``scale``: {controller: factor} multiplies that controller's costs.
    ``summary_patch``: {(controller, run): {field: value}} overrides summary fields.
    ``sha``: {controller: sha256} logs another scenario version for that controller.
    ``replans``: {(controller, run): [state n, ...]} writes a /grc/replan message there.
    """
    s = scenario_from_data(SCENARIO)
    resolved = dict(s.resolved, name=name)
    controllers = controllers or list(CONTROLLERS)
    start, goal = s.start, s.goal
    states = [[start[0], start[1] + (goal[1] - start[1]) * i / N_STEPS, 0.0] for i in range(N_STEPS + 1)]
    plan = {"states": states,
            "planned_cost": [0.0 if i == 0 else (8.0 if PASSAGE[0] <= i <= PASSAGE[1] else 0.5)
                             for i in range(N_STEPS + 1)],
            "passages": [{"name": "passage 1", "first": PASSAGE[0], "last": PASSAGE[1]}],
            "stats": {"length": 0.165}}
    for c in controllers:
        kind, lookahead, k, pattern = CONTROLLERS[c]
        k *= (scale or {}).get(c, 1.0)
        for r in range(runs):
            stop = (abort or {}).get(c)
            last = stop[1] if stop and stop[0] == r else N_STEPS
            path = logs.run_path(root, name, c, r)
            with replan_channel(bool(replans)), logs.RunWriter(path, start_ns=START_NS + r) as w:
                w.meta({"scenario": resolved, "scenario_sha256": (sha or {}).get(c, s.sha256), "backend": "sim",
                        "seed": r, "run": r,
                        "controller": {"name": c, "kind": kind, "lookahead": lookahead, "alpha": 0.5,
                                       "metric": [1.0, 1.0, 0.05]}})
                w.plan(plan)
                total = 0.0
                for n in range(1, last + 1):
                    q = states[n]
                    lat = synthetic_lateral(pattern, n)
                    reached = [q[0] - lat, q[1], 0.0]  # travel is +y, so left is -x
                    cost = synthetic_cost(k, n, r)
                    total += cost
                    t = 0.1 * n
                    if frames and n % 10 == 5:
                        w.image(logs.encode_image(_frame_image(s, n), "png"), "png", t=t)
                    w.truth({"n": n, "penetration_mm2": cost / 2, "t": t})
                    w.poses(q, [q[0] - 1.5 * lat, q[1], 0.0], reached, t)  # as the executor does
                    step = {"n": n, "planned": q, "target": [q[0] - 1.5 * lat, q[1], 0.0], "reached": reached,
                            "gradient": None, "gradient_at": None, "correction": abs(lat), "bounded": False,
                            "back_projected": False, "cost": cost, "cumulative": total,
                            "planned_cost": plan["planned_cost"][n], "t": t}
                    if lateral:
                        step["lateral"] = lat
                    if n in (replans or {}).get((c, r), ()):  # as a re-planning controller logs one
                        w._write(REPLAN, {"n": n, "reason": "predicted cost above plan", "predicted_cost": 2.0 * cost,
                                          "planned_cost": cost, "states": states[n:], "planning_s": 0.01},
                                 w._ns(t))
                    w.step(step)
                w.summary({"status": "complete" if last == N_STEPS else "aborted",
                           "reason": None if last == N_STEPS else "sim exploded", "total_cost": total,
                           "steps": last, "wall_s": 1.0, "peak_penetration": (10.0 * k + r) / 1e3, "oscillation": None,
                           **(summary_patch or {}).get((c, r), {})})
    return root / name


REPLAN = getattr(logs.channels, "REPLAN", "/grc/replan")


@contextlib.contextmanager
def replan_channel(needed: bool):
    """Register /grc/replan with the writer if this branch's channels lack it (the logs
    stage adds it; until then a re-planning controller writes a plain dict there)."""
    ch = logs.channels
    if not needed or REPLAN in ch.BY_TOPIC:
        yield
        return
    spec = ch.ChannelSpec(REPLAN, "grc.Replan", {"type": "object"}, "one per re-plan")
    saved = ch.CHANNELS
    ch.CHANNELS = saved + (spec,)
    ch.BY_TOPIC[REPLAN] = spec
    try:
        yield
    finally:
        ch.CHANNELS = saved
        del ch.BY_TOPIC[REPLAN]


@pytest.fixture(scope="module")
def experiment(tmp_path_factory) -> Path:
    return write_experiment(tmp_path_factory.mktemp("logs"), abort={"grc-one-step": (2, 15)})


def cli():
    """The report/check commands on a group that maps GrcError to exit codes like ``grc``."""
    from grc.cli.main import GrcGroup
    from grc.cli.report_cmds import check, report as report_cmd

    return GrcGroup(commands={"report": report_cmd, "check": check})


# ---------------------------------------------------------------- statistics on hand-made frames
def frames_for(costs: dict, lateral_mm: dict | None = None, status: dict | None = None, peaks: dict | None = None,
               kinds: dict | None = None):
    """Steps/runs DataFrames from {(controller, run): [cost at n=1..]}; straight path along +x."""
    steps, runs = [], []
    for (c, r), values in costs.items():
        f = f"{c}/run-{r:03d}.mcap"
        lat = (lateral_mm or {}).get((c, r), [0.0] * len(values))
        for i, v in enumerate(values):
            n = i + 1
            steps.append({"controller": c, "file": f, "n": n, "cost": v, "planned_x": 0.01 * n, "planned_y": 0.0,
                          "reached_x": 0.01 * n, "reached_y": lat[i] / 1e3, "run": r})
        st = (status or {}).get((c, r), "complete")
        runs.append({"controller": c, "kind": (kinds or {}).get(c, "grc"), "lookahead": None, "run": r, "status": st,
                     "total_cost": float(sum(values)), "peak_penetration": (peaks or {}).get((c, r)), "file": f})
    return pd.DataFrame(steps), pd.DataFrame(runs)


PLANS = {None: {"states": [[0.01 * n, 0.0, 0.0] for n in range(7)],
                "passages": [{"name": "p1", "first": 2, "last": 3}, {"name": "p2", "first": 5, "last": 6}]}}


def plans_for(*controllers):
    return {c: PLANS[None] for c in controllers}


def test_summary_table_known_numbers():
    costs = {("ol", 0): [1, 2, 3, 4, 5, 6], ("ol", 1): [3, 4, 5, 6, 7, 8],
             ("g", 0): [1, 1, 1, 1, 1, 1], ("g", 1): [2, 2, 2, 2, 2, 2]}
    peaks = {("ol", 0): 0.004, ("ol", 1): 0.008, ("g", 0): 0.001, ("g", 1): None}  # metres
    steps, runs = frames_for(costs, peaks=peaks, kinds={"ol": "open_loop"})
    steps["truth_peak_penetration_m"] = steps["cost"] / 2e3  # the fallback for g run 1: 2 / 2 = 1 mm
    table = report.summary_table(steps, runs, plans_for("ol", "g"), order=["ol", "g"])
    ol, g = (table.set_index("controller").loc[c] for c in ("ol", "g"))
    assert list(table["controller"]) == ["ol", "g"]
    assert ol["runs"] == 2 and ol["complete"] == 2 and ol["aborted"] == 0
    assert ol["mean_cost_mm2"] == pytest.approx((21 + 33) / 2)
    assert ol["min_cost_mm2"] == 21 and ol["max_cost_mm2"] == 33
    assert g["mean_cost_mm2"] == pytest.approx(9.0)
    assert ol["ratio_open_loop"] == pytest.approx(1.0)
    assert g["ratio_open_loop"] == pytest.approx(9.0 / 27.0)
    # p1 = states 2..3: ol runs 2+3=5 and 4+5=9 -> 7; p2 = states 5..6: 5+6=11, 7+8=15 -> 13
    assert ol["cost_mm2[p1]"] == pytest.approx(7.0) and ol["cost_mm2[p2]"] == pytest.approx(13.0)
    assert g["cost_mm2[p1]"] == pytest.approx(3.0) and g["cost_mm2[p2]"] == pytest.approx(3.0)
    assert ol["peak_penetration_mean_mm"] == pytest.approx(6.0) and ol["peak_penetration_max_mm"] == 8.0
    assert g["peak_penetration_mean_mm"] == pytest.approx(1.0) and g["peak_penetration_max_mm"] == 1.0
    assert ol["oscillation_mm[p1]"] == 0.0 and ol["oscillation_mm[path]"] == 0.0


def test_oscillation_is_total_variation_within_each_passage():
    # offsets (mm) at n = 1..6; p1 = {2, 3}, p2 = {5, 6}
    lat = {("z", 0): [0, 2, -2, 2, -2, 2], ("z", 1): [0, 1, -1, 1, -1, 1], ("s", 0): [3, 3, 3, 3, 3, 3]}
    steps, runs = frames_for({k: [1.0] * 6 for k in lat}, lateral_mm=lat)
    table = report.summary_table(steps, runs, plans_for("z", "s")).set_index("controller")
    # run 0: |-2 - 2| = 4 in each passage; run 1: 2 -> mean 3. The jumps at n=3->4 and 1->2 are outside.
    assert table.at["z", "oscillation_mm[p1]"] == pytest.approx(3.0)
    assert table.at["z", "oscillation_mm[p2]"] == pytest.approx(3.0)
    # the whole path: run 0 sums 2+4+4+4+4 = 18, run 1: 1+2+2+2+2 = 9
    assert table.at["z", "oscillation_mm[path]"] == pytest.approx(13.5)
    assert table.at["s", "oscillation_mm[p1]"] == 0.0  # a steady offset does not oscillate


def test_commanded_oscillation_uses_the_commanded_pose():
    # Executed offsets swing (actuator noise); the commanded ones hold still, then step once.
    lat = {("z", 0): [0, 2, -2, 2, -2, 2]}
    steps, runs = frames_for({k: [1.0] * 6 for k in lat}, lateral_mm=lat)
    steps["target_x"], steps["target_y"] = steps["planned_x"], 0.0
    steps["commanded_lateral"] = np.array([0, 0, 0, 1, 1, 4]) / 1e3
    table = report.summary_table(steps, runs, plans_for("z")).set_index("controller")
    assert table.at["z", "oscillation_mm[p1]"] == pytest.approx(4.0)
    assert table.at["z", "commanded_oscillation_mm[p1]"] == pytest.approx(0.0)  # states 2, 3
    assert table.at["z", "commanded_oscillation_mm[p2]"] == pytest.approx(3.0)  # states 5, 6


def test_lateral_sign_and_logged_column_wins():
    steps, _ = frames_for({("c", 0): [1.0] * 4}, lateral_mm={("c", 0): [1.0, -2.0, 0.5, 0.0]})
    lat = report.lateral_offset(steps, "reached", plans_for("c"))  # travel +x: left is +y
    np.testing.assert_allclose(lat.to_numpy() * 1e3, [1.0, -2.0, 0.5, 0.0], atol=1e-12)
    steps["lateral"] = [0.1, np.nan, 0.3, 0.4]
    np.testing.assert_allclose(report.lateral_offset(steps, "reached").to_numpy(), [0.1, -0.002, 0.3, 0.4])
    # shuffled rows keep their own values; without a plan the first step takes the next direction
    shuffled = steps.drop(columns="lateral").sample(frac=1.0, random_state=1)
    np.testing.assert_allclose(report.lateral_offset(shuffled, "reached").to_numpy() * 1e3,
                               shuffled["reached_y"].to_numpy() * 1e3, atol=1e-12)


def test_aborted_runs_counted_not_averaged_and_incomplete_passages_excluded():
    costs = {("c", 0): [1, 1, 1, 1, 1, 1], ("c", 1): [5, 5, 5, 5], ("c", 2): [2, 2, 2, 2, 2, 2]}
    steps, runs = frames_for(costs, status={("c", 1): "aborted"})
    row = report.summary_table(steps, runs, plans_for("c")).iloc[0]
    assert (row["runs"], row["complete"], row["aborted"]) == (3, 2, 1)
    assert row["mean_cost_mm2"] == pytest.approx(9.0)  # (6 + 12) / 2: the aborted 20 is left out
    assert row["cost_mm2[p1]"] == pytest.approx((2 + 10 + 4) / 3)  # run 1 completed p1 (states 2, 3)
    assert row["cost_mm2[p2]"] == pytest.approx((2 + 4) / 2)  # but stopped at state 4, before p2
    assert np.isnan(row["ratio_open_loop"])  # no open loop


def test_state_stats_mean_min_max():
    steps, _ = frames_for({("c", 0): [1, 2, 3], ("c", 1): [3, 6], ("d", 0): [7, 7, 7]})
    s = report.state_stats(steps, "cost")
    assert s.loc[("c", 1)].tolist() == [2.0, 1.0, 3.0, 2]
    assert s.loc[("c", 3)].tolist() == [3.0, 3.0, 3.0, 1]  # only the runs that reached n = 3
    assert s.loc[("d", 2), "mean"] == 7.0


def test_display_and_markdown_tables():
    steps, runs = frames_for({("ol", 0): [1, 2, 3, 4, 5, 6]}, kinds={"ol": "open_loop"})
    shown = report.display_table(report.summary_table(steps, runs, plans_for("ol")))
    assert shown.at[0, "mean cost (mm²)"] == "21.0" and shown.at[0, "ratio to open loop"] == "1.000"
    assert shown.at[0, "peak penetration mean (mm)"] == ""  # NaN is blank
    md = report.markdown_table(shown).splitlines()
    assert md[0].startswith("| controller | kind |") and "p1 cost (mm²)" in md[0]
    assert len(md) == 3 and md[2].startswith("| ol | open_loop |")


def test_colors_fixed_by_role_and_distinct():
    colors = report.controller_colors([("a", "grc_damped", 0), ("ol", "open_loop", None), ("one", "grc", 1),
                                       ("zero", "grc", 0), ("w", "grc_window", 1)])
    assert colors["ol"] == "#0072B2" and colors["zero"] == "#009E73" and colors["one"] == "#CC79A7"
    assert len(set(colors.values())) == 5 and list(colors) == ["a", "ol", "one", "zero", "w"]
    assert report.controller_colors([("x", "grc", pd.NA)]) == {"x": "#E69F00"}


def test_statistics_do_not_import_matplotlib_or_click():
    code = ("import sys, grc.report as r, grc.report.baseline; import pandas as pd; "
            "r.summary_table(pd.DataFrame(columns=['controller','file','n','cost']), "
            "pd.DataFrame(columns=['controller','kind','lookahead','status','total_cost','file'])); "
            "bad = [m for m in ('matplotlib', 'click') if m in sys.modules]; print(bad); sys.exit(bool(bad))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr


# ---------------------------------------------------------------- reading synthetic logs
def test_load_and_table_on_synthetic_logs(experiment):
    exp = report.load(experiment)
    assert exp.order == ["open-loop", "grc-zero-step", "grc-one-step"]  # the scenario's order
    assert exp.scenario_name == "quick" and len(exp.runs) == 9
    table = report.summary_table(exp.steps, exp.runs, exp.plans, exp.order).set_index("controller")
    ol, zero, one = (table.loc[c] for c in exp.order)
    base = 10 * 11 + 19  # cost units per run at scale 1: 11 passage states x 10, 19 others x 1
    assert ol["mean_cost_mm2"] == pytest.approx(3.0 * base + 3.0)  # + 0.1 x 30 states x mean run index 1
    assert one["complete"] == 2 and one["aborted"] == 1
    assert one["mean_cost_mm2"] == pytest.approx(base + 1.5)  # runs 0 and 1
    assert zero["ratio_open_loop"] == pytest.approx((1.5 * base + 3) / (3 * base + 3))
    assert ol["cost_mm2[passage 1]"] == pytest.approx(3.0 * 110 + 1.1)
    assert zero["oscillation_mm[passage 1]"] == pytest.approx(40.0)  # 10 pairs x |+-2 mm| swings
    assert ol["oscillation_mm[passage 1]"] == pytest.approx(0.0, abs=1e-9)
    assert zero["peak_penetration_max_mm"] == pytest.approx(17.0)


def test_computed_lateral_matches_logged(tmp_path):
    exp = report.load(write_experiment(tmp_path, ["grc-zero-step"], runs=1, lateral=False, frames=False))
    assert "lateral" not in exp.steps
    lat = report.lateral_offset(exp.steps, "reached", exp.plans).to_numpy()
    expected = [synthetic_lateral("zigzag", n) for n in exp.steps["n"]]
    np.testing.assert_allclose(lat, expected, atol=1e-9)


def test_frames_matched_to_passage_states(experiment):
    exp = report.load(experiment)
    frames = report.passage_frames(exp, report.all_passages(exp))
    image, caption, state = frames[("open-loop", "passage 1")]
    s = scenario_from_data(exp.scenario_data)
    assert image.shape == (round(s.real.height * 1e3), round(s.real.width * 1e3), 3)
    assert caption == "run 1, camera at state 15 (worst 10)" and state == 15  # the median run


# ---------------------------------------------------------------- end to end
def test_report_end_to_end(experiment, tmp_path):
    out = tmp_path / "rep"
    result = CliRunner().invoke(cli(), ["report", str(experiment), "--out", str(out), "--format", "png,svg"])
    assert result.exit_code == 0, result.output
    names = {p.name for p in out.iterdir()}
    for stem, _ in report.FIGURES:
        assert {f"{stem}.png", f"{stem}.svg"} <= names
    assert {"summary.csv", "summary.md", "index.html"} <= names
    index = (out / "index.html").read_text()
    for stem, _ in report.FIGURES:
        assert f'src="{stem}.png"' in index and f'href="{stem}.svg"' in index
    assert 'href="summary.csv"' in index and "oscillation" in index and "total variation" in index
    csv = pd.read_csv(out / "summary.csv")
    assert list(csv["controller"]) == ["open-loop", "grc-zero-step", "grc-one-step"]
    assert "| open-loop |" in (out / "summary.md").read_text()
    assert any(line.startswith("open-loop ") for line in result.stdout.splitlines())  # the terminal table


def test_report_single_controller_single_run_no_frames(tmp_path):
    exp_dir = write_experiment(tmp_path, ["grc-one-step"], runs=1, frames=False)
    result = CliRunner().invoke(cli(), ["report", str(exp_dir)])
    assert result.exit_code == 0, result.output
    assert (exp_dir / "report" / "fig2_passages.png").exists()
    assert "no camera frames logged" in result.stderr
    assert "no open-loop controller: ratio column left blank" in result.stderr
    row = pd.read_csv(exp_dir / "report" / "summary.csv").iloc[0]
    assert row["runs"] == 1 and np.isnan(row["ratio_open_loop"])


def test_bare_report_takes_newest_experiment(tmp_path, monkeypatch):
    old = write_experiment(tmp_path / "logs", ["open-loop"], runs=1, frames=False, name="old")
    new = write_experiment(tmp_path / "logs", ["open-loop"], runs=1, frames=False, name="new")
    for f in old.rglob("*.mcap"):
        os.utime(f, (1e9, 1e9))
    monkeypatch.chdir(tmp_path)
    assert report.find_experiment(None) == Path("logs") / "new"
    result = CliRunner().invoke(cli(), ["report"])
    assert result.exit_code == 0, result.output
    assert (new / "report" / "index.html").exists() and not (old / "report").exists()


def test_mixed_scenarios_are_refused(tmp_path):
    write_experiment(tmp_path, ["open-loop"], runs=1, frames=False, name="a")
    write_experiment(tmp_path, ["open-loop"], runs=1, frames=False, name="b")
    result = CliRunner().invoke(cli(), ["report", str(tmp_path)])
    assert result.exit_code == 2 and "2 scenarios" in result.stderr
    assert not (tmp_path / "report").exists()


@pytest.mark.parametrize("make", ["empty", "missing", "file"])
def test_report_without_logs_exits_2(tmp_path, make):
    target = tmp_path / "x"
    if make == "empty":
        target.mkdir()
    elif make == "file":
        target.write_text("not a folder")
    result = CliRunner().invoke(cli(), ["report", str(target)])
    assert result.exit_code == 2
    assert "error" in result.stderr and ("no run logs" in result.stderr or "no such folder" in result.stderr
                                         or "not a folder" in result.stderr)
    assert "Traceback" not in result.output
    assert not (target / "report").exists()


def test_bare_report_without_logs_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = CliRunner().invoke(cli(), ["report"])
    assert result.exit_code == 2 and "no run logs under logs/" in result.stderr


def test_bad_format_is_usage_error(experiment):
    result = CliRunner().invoke(cli(), ["report", str(experiment), "--format", "png,gif"])
    assert result.exit_code == 2 and "gif" in result.output


def test_damaged_log_is_skipped_with_a_note(tmp_path):
    exp_dir = write_experiment(tmp_path, ["open-loop"], runs=2, frames=False)
    bad = exp_dir / "open-loop" / "run-001.mcap"
    bad.write_bytes(b"garbage")
    exp = report.load(exp_dir)
    assert len(exp.runs) == 1 and any("skipped" in n and "run-001" in n for n in exp.notes)
    assert exp.warnings and "run-001" in exp.warnings[0]


# ---------------------------------------------------------------- hostile folders
@pytest.mark.parametrize("damage", ["garbage", "truncated", "fifo", "empty"])
def test_unreadable_log_is_listed_the_rest_reported_exit_1(tmp_path, damage):
    exp_dir = write_experiment(tmp_path, ["open-loop", "grc-zero-step"], runs=3, frames=False)
    bad = exp_dir / "grc-zero-step" / "run-001.mcap"
    data = bad.read_bytes()
    bad.unlink()
    if damage == "fifo":
        os.mkfifo(bad)  # must not be opened: it would block the report forever
    else:
        bad.write_bytes({"garbage": b"garbage" * 100, "truncated": data[: len(data) // 3], "empty": b""}[damage])
    result = CliRunner().invoke(cli(), ["report", str(exp_dir)])
    assert result.exit_code == 1, result.output
    expected = "log without its summary" if damage == "truncated" else "warning: skipped"
    assert expected in result.stderr and "run-001.mcap" in result.stderr
    assert "Traceback" not in result.output
    table = pd.read_csv(exp_dir / "report" / "summary.csv").set_index("controller")
    if damage in ("garbage", "fifo", "empty"):
        assert table.at["grc-zero-step", "runs"] == 2 and table.at["open-loop", "runs"] == 3
        assert "unequal run counts" in result.stderr  # 3 vs 2: flagged too
    assert "run-001.mcap" in (exp_dir / "report" / "index.html").read_text()  # listed in the report too


def test_two_versions_of_one_scenario_are_refused(tmp_path):
    exp_dir = write_experiment(tmp_path, ["open-loop", "grc-zero-step"], runs=2, frames=False,
                               sha={"grc-zero-step": "f" * 64})
    result = CliRunner().invoke(cli(), ["report", str(exp_dir)])
    assert result.exit_code == 2 and "2 versions of the scenario" in result.stderr
    assert "ffffffffffff" in result.stderr and "Traceback" not in result.output
    assert not (exp_dir / "report").exists()


def test_unequal_run_counts_are_flagged_exit_1(tmp_path):
    exp_dir = write_experiment(tmp_path, ["open-loop", "grc-zero-step"], runs=3, frames=False)
    (exp_dir / "grc-zero-step" / "run-000.mcap").unlink()  # as after a Ctrl-C and a partial resume
    result = CliRunner().invoke(cli(), ["report", str(exp_dir)])
    assert result.exit_code == 1
    assert "unequal run counts per controller (open-loop 3, grc-zero-step 2)" in result.stderr
    claims = pd.read_csv(exp_dir / "report" / "claims.csv", dtype={"claim": str}).set_index("claim")
    assert claims.at["1a", "n"] == 2  # pairs only where both ran
    assert "unequal run counts" in (exp_dir / "report" / "index.html").read_text()


def test_same_counts_different_run_indices_are_flagged(tmp_path):
    exp_dir = write_experiment(tmp_path, ["open-loop", "grc-zero-step"], runs=2, frames=False)
    src = exp_dir / "grc-zero-step" / "run-001.mcap"
    src.rename(exp_dir / "grc-zero-step" / "run-005.mcap")  # the meta still says run 1: rewrite it properly
    exp = report.load(exp_dir)
    assert not exp.warnings  # the meta's run index wins; renaming a file changes nothing
    runs = exp.runs.copy()
    runs.loc[runs["controller"] == "grc-zero-step", "run"] = [4, 5]
    assert "different run indices (0 in common of 2)" in report.experiment.run_count_problems(runs, exp.order)[0]


@pytest.mark.parametrize("patch, message", [
    ({"total_cost": None}, "total_cost is null on a complete run"),
    ({"total_cost": 1.0}, "is not the sum of the step costs"),
    ({"steps": 40}, "summary says 40 steps"),
])
def test_summary_checked_against_its_steps(tmp_path, patch, message):
    exp_dir = write_experiment(tmp_path, ["open-loop"], runs=2, frames=False, summary_patch={("open-loop", 1): patch})
    result = CliRunner().invoke(cli(), ["report", str(exp_dir)])
    assert result.exit_code == 1 and message in result.stderr and "run-001.mcap" in result.stderr


def test_verify_totals_cases():
    steps = pd.DataFrame({"n": [1, 2, 2, 4], "cost": [1.0, 2.0, 2.0, np.nan]})
    problems = report.verify_totals(steps, {"status": "complete", "total_cost": 5.0, "steps": 4})
    assert any("duplicated: [2]" in p for p in problems) and any("missing: [3]" in p for p in problems)
    assert any("null" in p for p in problems)
    ok = pd.DataFrame({"n": [1, 2], "cost": [1e6, 2e6]})
    assert report.verify_totals(ok, {"status": "complete", "total_cost": 3e6 * (1 + 1e-8), "steps": 2}) == []
    assert report.verify_totals(ok, {"status": "aborted", "total_cost": None, "steps": 2}) == []
    assert report.verify_totals(ok, None) == [logs.reader.SUMMARY_MISSING]


def test_passages_from_step_rows_without_a_plan():
    steps, runs = frames_for({("c", 0): [1, 2, 3, 4, 5, 6]})
    steps["passage"] = [None, "p1", "p1", None, "p2", "p2"]
    assert report.passage_spans(None, "c", steps) == [("p1", 2, 3), ("p2", 5, 6)]
    row = report.summary_table(steps, runs, None).iloc[0]
    assert row["cost_mm2[p1]"] == 5.0 and row["cost_mm2[p2]"] == 11.0


def test_report_with_runs_that_logged_no_steps(tmp_path):
    exp_dir = write_experiment(tmp_path, ["open-loop", "grc-zero-step"], runs=2, frames=False,
                               abort={"grc-zero-step": (0, 0)})
    result = CliRunner().invoke(cli(), ["report", str(exp_dir)])
    assert result.exit_code == 0, result.output
    row = pd.read_csv(exp_dir / "report" / "summary.csv").set_index("controller").loc["grc-zero-step"]
    assert (row["runs"], row["complete"], row["aborted"]) == (2, 1, 1)


def test_run_table_from_summaries_only(experiment):
    """What ``grc run`` prints: summary_table without steps, through terminal_table."""
    runs = logs.summaries(experiment)
    table = report.summary_table(None, runs, order=["open-loop", "grc-zero-step", "grc-one-step"])
    assert set(report.RUN_COLUMNS) <= set(table.columns)
    assert not any(c.startswith(("cost_mm2[", "oscillation_mm")) for c in table.columns)
    one = table.set_index("controller").loc["grc-one-step"]
    assert (one["runs"], one["aborted"]) == (3, 1)
    full = report.summary_table(*(lambda e: (e.steps, e.runs, e.plans, e.order))(report.load(experiment)))
    pd.testing.assert_series_equal(table["ratio_open_loop"], full["ratio_open_loop"])
    text = report.terminal_table(table, report.RUN_COLUMNS).splitlines()
    assert text[0].split()[:3] == ["controller", "runs", "aborted"] and len(text) == 4
    assert text[3].startswith("grc-one-step") and text[3].split()[1:3] == ["3", "1"]


# ---------------------------------------------------------------- paired statistics and claims
from grc.report import stats  # noqa: E402


def metrics_frame(values: dict, column: str = "total_cost", kinds: dict | None = None) -> pd.DataFrame:
    """run_metrics-like rows from {controller: [value per run index]}."""
    default = {"ol": ("open_loop", None), "z": ("grc", 0), "o": ("grc", 1), "d": ("grc_damped", 0)}
    rows = []
    for c, vals in values.items():
        kind, la = (kinds or default)[c]
        for r, v in enumerate(vals):
            rows.append({"controller": c, "kind": kind, "lookahead": la, "run": r, column: v})
    return pd.DataFrame(rows)


def test_bootstrap_is_seeded_and_brackets_the_estimate():
    values = np.random.default_rng(3).normal(100, 10, size=12)
    a, b = stats.mean_interval(values), stats.mean_interval(values)
    assert a == b  # same seed, same interval
    assert a.low < a.estimate < a.high and a.estimate == pytest.approx(values.mean()) and a.n == 12
    other = stats.mean_interval(values, stats.Bootstrap(seed=1))
    assert other.low != a.low and abs(other.low - a.low) < 2  # another seed moves it, a little
    wider = stats.mean_interval(values, stats.Bootstrap(level=0.99))
    assert wider.low < a.low and wider.high > a.high
    one = stats.mean_interval([5.0])
    assert one.estimate == 5.0 and np.isnan(one.low) and one.verdict("<", 10.0) == stats.INCONCLUSIVE


def test_pairing_by_run_index_sees_what_unpaired_means_hide():
    # Run-to-run spread (x1 .. x10) dwarfs the 5% effect, but each pair shares its seed.
    base = np.array([100.0, 1000, 200, 800, 300, 50, 900, 400, 600, 700])
    m = metrics_frame({"ol": list(base), "z": list(base * 0.95)})
    ratio = stats.ratio_interval(m, "total_cost", "z", "ol")
    assert ratio.estimate == pytest.approx(0.95) and ratio.high < 1.0  # paired: clearly below 1
    assert ratio.verdict("<", 1.0) == stats.HOLDS
    unpaired = stats.mean_interval(base * 0.95)
    assert unpaired.low < base.mean() < unpaired.high  # unpaired intervals would overlap
    # shuffling one controller's run indices breaks the pairs: the interval widens past 1
    shuffled = metrics_frame({"ol": list(base), "z": list(np.roll(base, 3) * 0.95)})
    assert stats.ratio_interval(shuffled, "total_cost", "z", "ol").high > 1.0


def test_pairs_drop_runs_missing_on_either_side():
    m = metrics_frame({"ol": [10.0, 20.0, np.nan, 40.0], "z": [5.0, np.nan, 15.0, 20.0, 99.0]})
    a, b = stats.pairs(m, "total_cost", "z", "ol")
    assert a.tolist() == [5.0, 20.0] and b.tolist() == [10.0, 40.0]


def claim_metrics(zero_osc, one_osc, damped_cost=None):
    rng = np.random.default_rng(0)
    ol = rng.uniform(900, 1100, 8)
    rows = metrics_frame({"ol": list(ol), "z": list(ol * 0.7), "o": list(ol * 0.5),
                          "d": list(ol * (damped_cost or 0.8))})
    osc = {"ol": 0.0, "z": zero_osc, "o": one_osc, "d": zero_osc / 2}
    spread = np.tile(np.linspace(-1, 1, 8), 4)
    rows["commanded_oscillation_mm[path]"] = rows["controller"].map(osc) + spread
    rows["oscillation_mm[path]"] = rows["controller"].map(osc) + 3.0 + spread
    for p, share in (("passage 1", 0.2), ("passage 2", 0.3), ("passage 3", 0.5)):
        rows[f"cost_mm2[{p}]"] = rows["total_cost"] * share
    return rows


def test_claims_verdicts_hold_fail_inconclusive():
    passages = ["passage 1", "passage 2", "passage 3"]
    m = claim_metrics(zero_osc=40.0, one_osc=10.0)
    found = stats.roles(m, ["ol", "z", "o", "d"])
    assert found == {"open_loop": "ol", "zero": "z", "one": "o", "damped": "d", "undamped": "z"}
    table = stats.claims_table(stats.claim_parts(m, found, passages)).set_index("claim")
    assert table.loc[["1", "2", "3", "4"], "verdict"].tolist() == [stats.HOLDS] * 4
    assert table.at["1a", "estimate"] == pytest.approx(0.7) and table.at["2a", "estimate"] == pytest.approx(5 / 7)
    # 2b: reductions 0.2 x {0.2, 0.3, 0.5} x cost: passage 3 beats passage 2 by 0.2 x 0.2 x mean(ol)
    assert table.at["2b", "estimate"] == pytest.approx(0.2 * 0.2 * m.loc[m["controller"] == "ol", "total_cost"].mean())
    # one-step oscillating more: claim 3 does not hold; equal: inconclusive
    worse = stats.claims_table(stats.claim_parts(claim_metrics(10.0, 40.0), found, passages)).set_index("claim")
    assert worse.at["3", "verdict"] == stats.FAILS and worse.at["3a", "verdict"] == stats.FAILS
    same = stats.claims_table(stats.claim_parts(claim_metrics(20.0, 20.0), found, passages)).set_index("claim")
    assert same.at["3", "verdict"] == stats.INCONCLUSIVE
    # damping for free (cheaper than undamped): 4b does not hold, so claim 4 does not
    cheap = stats.claims_table(stats.claim_parts(claim_metrics(40.0, 10.0, damped_cost=0.6), found, passages))
    assert cheap.set_index("claim").at["4", "verdict"] == stats.FAILS


def test_roles_come_from_kind_and_lookahead_not_names():
    m = claim_metrics(40.0, 10.0).replace({"controller": {"ol": "grc-one-step", "o": "open-loop"}})
    found = stats.roles(m, ["grc-one-step", "z", "open-loop", "d"])
    assert found["open_loop"] == "grc-one-step" and found["one"] == "open-loop"
    no_damped = stats.roles(m[m["controller"] != "d"], ["grc-one-step", "z", "open-loop"])
    parts = {p.label: p for p in stats.claim_parts(m, no_damped, ["passage 1", "passage 2", "passage 3"])}
    assert parts["4a"].verdict == stats.INCONCLUSIVE and "no grc_damped" in parts["4a"].note
    two = {p.label: p for p in stats.claim_parts(m, found, ["passage 1", "passage 2"])}
    assert two["2b"].verdict == stats.INCONCLUSIVE and "fewer than 3 passages" in two["2b"].note


def test_report_writes_claims_and_intervals(experiment, tmp_path):
    out = tmp_path / "rep"
    result = CliRunner().invoke(cli(), ["report", str(experiment), "--out", str(out)])
    assert result.exit_code == 0, result.output
    claims = pd.read_csv(out / "claims.csv", dtype={"claim": str}).set_index("claim")
    assert claims.at["1", "verdict"] == "holds" and claims.at["1a", "estimate"] == pytest.approx(0.504, abs=1e-3)
    intervals = pd.read_csv(out / "intervals.csv")
    row = intervals[(intervals["controller"] == "grc-one-step") & (intervals["quantity"] == "mean total cost")]
    assert row["n"].item() == 2 and row["low"].item() < row["estimate"].item() < row["high"].item()
    index = (out / "index.html").read_text()
    assert "The paper&#x27;s claims" in index and "10,000 resamples" in index and 'class="scroll"' in index
    assert "1a  zero-step / open-loop mean total cost < 1" in result.stdout
    assert "percentile bootstrap" in (out / "intervals.md").read_text()


# ---------------------------------------------------------------- sweeps
from grc.report import sweep as grc_sweep  # noqa: E402


def write_sweep(root: Path, grid: dict, runs: int = 2) -> Path:
    """A sweep folder like ``grc sweep`` makes: a point per grid combination, zero-step's
    cost scaled by the product of the point's values (open loop's scale is 3)."""
    import itertools
    import json

    keys = list(grid)
    points = []
    for combo in itertools.product(*grid.values()):
        values = dict(zip(keys, combo))
        name = ",".join(f"{k}={v}" for k, v in values.items())
        factor = float(np.prod(combo))
        write_experiment(root / name, ["open-loop", "grc-zero-step"], runs=runs, frames=False,
                         scale={"grc-zero-step": factor})
        points.append({"name": name, "values": values, "experiment": f"{name}/quick"})
    (root / "sweep.json").write_text(json.dumps({"scenario": "quick", "keys": keys, "runs": runs, "points": points}))
    return root


def test_sweep_report_one_key(tmp_path):
    root = write_sweep(tmp_path / "sw", {"perception.influence": [0.5, 1.0, 2.0]})
    result = CliRunner().invoke(cli(), ["report", str(root)])
    assert result.exit_code == 0, result.output
    table = pd.read_csv(root / "report" / "sweep.csv")
    assert len(table) == 6 and set(table["controller"]) == {"open-loop", "grc-zero-step"}
    zero = table[table["controller"] == "grc-zero-step"].set_index("perception.influence")
    # zero-step's per-state cost is 1.5 x factor against open loop's 3 (plus the same +0.1 x run)
    base = 10 * 11 + 19
    for f in (0.5, 1.0, 2.0):
        expected = (1.5 * f * base + 1.5) / (3 * base + 1.5)
        assert zero.at[f, "ratio_open_loop"] == pytest.approx(expected, rel=1e-6)
        assert zero.at[f, "ratio_low"] <= zero.at[f, "ratio_open_loop"] <= zero.at[f, "ratio_high"]
    assert (table["pairs"] == 2).all()
    names = {p.name for p in (root / "report").iterdir()}
    assert {"ratio_vs_perception_influence.png", "sweep.md", "index.html"} <= names
    assert "ratio_heatmap.png" not in names
    assert "grc-zero-step" in result.stdout and "perception.influence" in result.stdout


def test_sweep_report_two_keys_heatmap_and_a_broken_point(tmp_path):
    root = write_sweep(tmp_path / "sw", {"a": [1, 2], "b": [0.5, 1]}, runs=2)
    for f in (root / "a=2,b=1" / "quick").rglob("*.mcap"):
        f.write_bytes(b"garbage")
    result = CliRunner().invoke(cli(), ["report", str(root), "--format", "png,svg"])
    assert result.exit_code == 1, result.output  # a point skipped: report written, exit 1
    assert "point a=2,b=1: skipped" in result.stderr
    names = {p.name for p in (root / "report").iterdir()}
    assert {"ratio_vs_a.png", "ratio_vs_b.png", "ratio_heatmap.png", "ratio_heatmap.svg"} <= names
    table = pd.read_csv(root / "report" / "sweep.csv")
    assert len(table) == 6  # 3 readable points x 2 controllers


@pytest.mark.parametrize("content, message", [
    ("{not json", "not valid JSON"), ('{"keys": []}', "not a sweep file"),
    ('{"points": [{"name": "x", "values": {}, "experiment": "../../etc"}]}', "inside the sweep folder"),
    ('{"points": []}', "no points"),
])
def test_bad_sweep_file_is_exit_2(tmp_path, content, message):
    (tmp_path / "sweep.json").write_text(content)
    result = CliRunner().invoke(cli(), ["report", str(tmp_path)])
    assert result.exit_code == 2 and message in result.stderr and "Traceback" not in result.output
    assert not (tmp_path / "report").exists()


def test_sweep_file_fifo_is_refused(tmp_path):
    os.mkfifo(tmp_path / "sweep.json")
    result = CliRunner().invoke(cli(), ["report", str(tmp_path)])
    assert result.exit_code == 2 and "not a regular file" in result.stderr



# ---------------------------------------------------------------- re-plans and figure 2
def test_replans_counted_and_marked(tmp_path):
    exp_dir = write_experiment(tmp_path, ["open-loop", "grc-one-step"], runs=2, frames=False,
                               replans={("grc-one-step", 0): [12, 18], ("grc-one-step", 1): [15]})
    exp = report.load(exp_dir)
    assert len(exp.replans) == 3 and sorted(exp.replans["n"]) == [12, 15, 18]
    assert set(exp.replans.columns) >= {"file", "n", "reason", "predicted_cost", "planned_cost", "planning_s"}
    result = CliRunner().invoke(cli(), ["report", str(exp_dir)])
    assert result.exit_code == 0, result.output
    table = pd.read_csv(exp_dir / "report" / "summary.csv").set_index("controller")
    assert table.at["grc-one-step", "replans"] == 3 and table.at["grc-one-step", "replans_per_run"] == 1.5
    assert table.at["open-loop", "replans"] == 0
    assert "re-plans" in (exp_dir / "report" / "index.html").read_text()
    fig = report.figures.incremental_cost_figure(exp, report.experiment_colors(exp))
    labels = fig.axes[0].get_legend_handles_labels()[1]
    assert "re-plan, grc-one-step (3)" in labels
    no_replans = report.load(write_experiment(tmp_path / "b", ["open-loop"], runs=1, frames=False))
    assert "replans" not in report.summary_table(no_replans.steps, no_replans.runs, no_replans.plans)


def test_fig2_draws_the_median_run_at_the_worst_state(experiment):
    exp = report.load(experiment)
    # open loop's costs rise with the run index (+0.1 x run per state): run 1 is the median of 0, 1, 2
    assert report.median_run(exp.runs, "open-loop").endswith("run-001.mcap")
    frames = report.passage_frames(exp, report.all_passages(exp))
    image, caption, state = frames[("grc-zero-step", "passage 1")]
    assert caption.startswith("run 1, camera at state 15") and state == 15  # frames at 5, 15, 25
    fig = report.figures.passages_figure(exp, report.experiment_colors(exp), scenario_from_data(exp.scenario_data),
                                         frames)
    ax = fig.axes[0]
    filled = [p for p in ax.patches if p.get_fill()]
    assert len(filled) == 1  # the footprint at the frame's state
    assert 5 <= len(ax.patches) <= 9  # one run, every few states: not every run at every state


# ---------------------------------------------------------------- invariants
from hypothesis import given, settings as hsettings, strategies as st  # noqa: E402

_costs = st.lists(st.floats(0.0, 1e5, allow_nan=False), min_size=1, max_size=30)


@given(_costs)
@hsettings(max_examples=60, deadline=None)
def test_verify_totals_accepts_consistent_and_flags_wrong_totals(costs):
    steps = pd.DataFrame({"n": np.arange(1, len(costs) + 1), "cost": costs})
    total = float(np.sum(costs))
    assert report.verify_totals(steps, {"status": "complete", "total_cost": total, "steps": len(costs)}) == []
    wrong = total * 1.01 + 1.0
    problems = report.verify_totals(steps, {"status": "complete", "total_cost": wrong, "steps": len(costs)})
    assert len(problems) == 1 and "is not the sum of the step costs" in problems[0]


@given(st.lists(st.tuples(st.floats(1.0, 1e4), st.floats(1.0, 1e4)), min_size=2, max_size=12),
       st.floats(1e-3, 1e3))
@hsettings(max_examples=40, deadline=None)
def test_paired_ratio_is_scale_free_and_bounded(pairs_, scale):
    fast = stats.Bootstrap(resamples=400)
    a, b = zip(*pairs_)
    m = metrics_frame({"z": list(a), "ol": list(b)})
    scaled = metrics_frame({"z": [v * scale for v in a], "ol": [v * scale for v in b]})
    iv, sv = (stats.ratio_interval(x, "total_cost", "z", "ol", fast) for x in (m, scaled))
    np.testing.assert_allclose([iv.estimate, iv.low, iv.high], [sv.estimate, sv.low, sv.high], rtol=1e-9)
    ratios = np.array(a) / np.array(b)
    assert ratios.min() - 1e-9 <= iv.low <= iv.high <= ratios.max() + 1e-9  # a ratio of means lies between


@given(st.lists(st.floats(-1e4, 1e4), min_size=2, max_size=20))
@hsettings(max_examples=40, deadline=None)
def test_mean_interval_lies_within_the_data(values):
    iv = stats.mean_interval(values, stats.Bootstrap(resamples=300))
    assert min(values) - 1e-6 <= iv.low <= iv.high <= max(values) + 1e-6


def test_report_reads_logs_only_through_grc_logs():
    """No module of grc.report imports mcap (or opens logs another way than grc.logs)."""
    import ast

    for path in Path(report.__file__).parent.glob("*.py"):
        tree = ast.parse(path.read_text())
        names = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        names |= {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
        assert not {m for m in names if m.split(".")[0] in ("mcap", "zstandard", "struct")}, path.name
