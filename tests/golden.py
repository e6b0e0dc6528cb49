"""Digests of run logs with wall-clock fields masked: equal digests mean equal behaviour.

A log holds a few wall-clock values (Foxglove timestamps, timings, planner seconds); every
other byte is a function of the scenario and the seed. ``digest`` hashes every message
(topic and payload, in file order) with those values masked, using only the plain mcap
reader, so a restructuring can be checked to leave the logs as they were.
Regenerate ``tests/data/golden_quick.json`` only for a deliberate change of behaviour:
``python tests/golden.py LOGDIR > tests/data/golden_quick.json`` (and say why in the commit).
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path
from typing import Any

from mcap.reader import make_reader

# Keys whose values come from the wall clock, not from the scenario and seed.
WALL_CLOCK_KEYS = frozenset({"timestamp", "timing", "wall_s", "search_s", "cost_volume_s", "planning_s"})


def _masked(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: ("<wall>" if k in WALL_CLOCK_KEYS else _masked(v)) for k, v in value.items()}
    if isinstance(value, list):
        return [_masked(v) for v in value]
    return value


def digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
            h.update(channel.topic.encode() + b"\0")
            if channel.message_encoding == "json":
                payload = json.dumps(_masked(json.loads(message.data)), sort_keys=True).encode()
            else:
                payload = message.data
            h.update(hashlib.sha256(payload).digest())
    return h.hexdigest()


def digests(logdir: Path) -> dict[str, str]:
    """``controller/run-NNN.mcap`` -> digest, for every log under ``logdir``."""
    return {p.relative_to(logdir).as_posix(): digest(p) for p in sorted(logdir.rglob("run-*.mcap"))}


if __name__ == "__main__":
    print(json.dumps(digests(Path(sys.argv[1])), indent=1, sort_keys=True))
