"""Where an execution's time goes, and how two versions of grc compare side by side.

Runs the paper scenario's executions through the ``grc`` command of each given
environment (``--grc PATH`` may repeat: e.g. a venv of today's main and one of a
previous commit), alternating between them so both see the same machine load, and
reads the per-part timings every log's ``/grc/summary`` carries (``timing``: physics,
camera, perception, control, logging; seconds) with the plain mcap reader, so any
version's logs can be read. Prints the mean seconds per execution for each part, and
the ratio of the totals. Timings are reported, never asserted.

    python bench/bench_execution.py --grc /tmp/old/bin/grc --grc grc --runs 3 --controller grc-one-step
    python bench/bench_execution.py --grc grc --runs 3 --set backend.sim.model=xpbd
    python bench/bench_execution.py --grc grc --variant perception.observe_margin=0.04

``--variant KEY=VALUE`` (repeatable) also runs every version with that one override, in
the same alternation: a setting that changes results (a distribution-level speed-up)
timed side by side against the defaults.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import tempfile
from pathlib import Path

from mcap.reader import make_reader

PARTS = ("physics", "camera", "perception", "control", "logging")


def timings(logdir: Path) -> list[dict[str, float]]:
    """The ``timing`` mapping (plus ``wall_s``) of every complete log under ``logdir``."""
    out = []
    for path in sorted(logdir.rglob("run-*.mcap")):
        with open(path, "rb") as f:
            for _, _, message in make_reader(f).iter_messages(topics=["/grc/summary"]):
                summary = json.loads(message.data)
                out.append({**summary.get("timing", {}), "wall_s": summary.get("wall_s", float("nan")),
                            "status": summary.get("status")})
    return out


def run_once(grc: str, scenario: str, controller: str, runs: int, out: Path, overrides: list[str]) -> float:
    """Run one experiment; return the CPU seconds (user + system) its process used, all
    of it (start-up and planning too): on a shared machine CPU time moves less with the
    load than wall time does."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    sets = [arg for kv in overrides for arg in ("--set", kv)]
    chosen = [] if controller == "all" else ["--controller", controller]
    subprocess.run([grc, "run", scenario, "--runs", str(runs), *chosen, "--workers", "1",
                    "--out", str(out), "--quiet", *sets], check=True, capture_output=True)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grc", action="append", required=True, help="a grc executable (repeat to compare)")
    ap.add_argument("--scenario", default="paper")
    ap.add_argument("--controller", default="grc-one-step",
                    help="one controller, or 'all': the scenario's, as an experiment runs them")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--rounds", type=int, default=2, help="alternations between the versions")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a scenario override for every version (needs a grc with --set)")
    ap.add_argument("--variant", action="append", default=[], metavar="KEY=VALUE",
                    help="also run every version with this one override (repeatable)")
    args = ap.parse_args()
    configs = [(grc, extra) for grc in args.grc for extra in ([], *([v] for v in args.variant))]
    label = lambda grc, extra: grc[-40:] + "".join(f" [{e}]" for e in extra)  # noqa: E731
    results: dict[str, list[dict[str, float]]] = {label(*c): [] for c in configs}
    cpu: dict[str, float] = dict.fromkeys(results, 0.0)
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            for i, (grc, extra) in enumerate(configs):
                out = Path(tmp) / f"v{i}-r{r}"
                cpu[label(grc, extra)] += run_once(grc, args.scenario, args.controller, args.runs, out,
                                                   [*args.set, *extra])
                results[label(grc, extra)] += timings(out)
    totals = {}
    width = max(40, *map(len, results))
    print(f"{args.scenario} / {args.controller}: seconds per execution (mean of {args.runs} x {args.rounds})")
    print("(cpu: the whole grc process's CPU seconds per execution, start-up and planning included)")
    print(f"{'grc':<{width}}" + "".join(f"{p:>11}" for p in (*PARTS, "sum", "wall", "cpu")))
    for name, rows in results.items():
        mean = {p: sum(r.get(p, 0.0) for r in rows) / len(rows) for p in (*PARTS, "wall_s")}
        totals[name] = sum(mean[p] for p in PARTS)
        cpu[name] /= len(rows)
        print(f"{name:<{width}}" + "".join(f"{mean[p]:>11.3f}" for p in PARTS)
              + f"{totals[name]:>11.3f}{mean['wall_s']:>11.3f}{cpu[name]:>11.3f}")
    first, *others = results
    for name in others:
        print(f"speed-up of {name} over {first}: {totals[first] / totals[name]:.2f}x (sum of parts), "
              f"{cpu[first] / cpu[name]:.2f}x (cpu)")


if __name__ == "__main__":
    main()
