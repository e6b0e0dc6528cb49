"""What a scenario may cost, checked before anything is read into memory or allocated.

A scenario file is untrusted input: a typo (``cell: 0.0001``) or a hostile file (an
alias bomb, a FIFO, ``/dev/zero``) must end in one clear line, not a 74 GiB allocation,
a hang or a traceback. Three gates, each in one place:

1. ``read_bounded``: only a regular file, at most ``MAX_FILE_BYTES``, opened without
   blocking (a FIFO never hangs the open).
2. ``check_yaml``: the YAML event stream, before any object is built: nesting depth and
   the size of the document *with aliases expanded* are bounded.
3. ``check_budget``: the parsed spec, before the worlds, the cost volume or a camera
   frame exist: grid cells x headings, camera pixels, executions, polygon vertices after
   the perturbations, and the names that become folder names.

The limits are generous: the paper scenario uses well under 1% of each (see each
constant). Raising one is safe as far as the machine allows; they exist to turn
impossible requests into an error message.
"""

from __future__ import annotations

import math
import os
import re
import stat
from pathlib import Path
from typing import Any

import yaml

from grc.core.settings import require

# A scenario is a few kB of YAML (paper.yaml: 3 kB); 1 MiB leaves room for long
# polygon lists without letting /dev/zero or a log file be read as a scenario.
MAX_FILE_BYTES = 1 << 20
# Nesting in a scenario is at most ~5 deep (perturbations[i].between[j]); PyYAML
# composes recursively, so a 100k-deep list would exhaust the Python stack.
MAX_DEPTH = 32
# YAML nodes after alias expansion: the paper scenario has ~400; an alias bomb has
# billions. 200k nodes is a scenario of ~50k polygon vertices.
MAX_NODES = 200_000
# Cells x headings of the planner's cost volume (float64 layers and per-heading
# footprint kernels): paper = 84 x 116 x 16 = 156k. 20M is ~160 MB per float layer.
MAX_COST_VOLUME = 20_000_000
# Headings per turn: the paper uses 16; above a degree's resolution nothing changes.
MAX_HEADINGS = 360
# Camera pixels of one frame (map area x px_per_mm^2): paper = 420 x 580 = 244k.
# 16M pixels (a 4k x 4k BGR frame, 48 MB) keeps the sim's frames in memory.
MAX_CAMERA_PIXELS = 16_000_000
# Frames of the undeformed scene taken before each execution (default 5).
MAX_NOISE_FLOOR_FRAMES = 100
# Executions of one experiment (runs x controllers): the paper runs 4 x 10 = 40.
MAX_RUNS = 10_000
MAX_EXECUTIONS = 100_000
MAX_CONTROLLERS = 100
# Points of one sweep's grid: each is a scenario validated (25-45 ms) and a folder before
# anything runs, so 10,000 take minutes to start; a grid's size is checked before it is built.
MAX_SWEEP_POINTS = 10_000
# Vertices of one block polygon after every perturbation (jitter subdivides each edge;
# the sim meshes each polygon, and validation tests every pair of edges for crossings):
# paper = 4 x 3 = 12 per block.
MAX_VERTICES = 2_000
# Names: scenario and controller names become folder names, block, material and
# passage names appear in messages and logs.
MAX_NAME = 64
FOLDER_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+-]*")
LABEL = re.compile(r"[^\x00-\x1f\x7f/\\]+")


# ---------------------------------------------------------------- 1. reading


def read_bounded(path: str | Path, limit: int = MAX_FILE_BYTES) -> bytes:
    """The bytes of the regular file at ``path``, refusing anything else or anything larger.

    Raises ``OSError`` if the file cannot be opened, ``ValueError`` with a message for a
    file that is not regular or is larger than ``limit`` bytes. A FIFO is opened without
    blocking and refused; a device or directory is never read.
    """
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            kind = "a directory" if stat.S_ISDIR(st.st_mode) else "not a regular file"
            raise ValueError(f"{kind}; a scenario must be a regular YAML file")
        if st.st_size > limit:
            raise ValueError(f"{st.st_size} bytes; a scenario may have at most {limit} (limits.MAX_FILE_BYTES)")
        chunks, size = [], 0
        while True:
            chunk = os.read(fd, 1 << 16)
            if not chunk:
                break
            size += len(chunk)
            if size > limit:  # grew while we read it
                raise ValueError(f"more than {limit} bytes; a scenario may have at most {limit}")
            chunks.append(chunk)
        return b"".join(chunks)
    finally:
        os.close(fd)


# ---------------------------------------------------------------- 2. YAML structure


def check_yaml(text: str, loader: type = yaml.SafeLoader, max_depth: int = MAX_DEPTH,
               max_nodes: int = MAX_NODES) -> None:
    """Refuse YAML nested deeper than ``max_depth`` or with more than ``max_nodes`` nodes
    once aliases are expanded; reads only the event stream (no recursion, no objects).

    >>> check_yaml("a: &x [1, 2]\\nb: *x\\n")
    >>> check_yaml("[[[[1]]]]", max_depth=3)
    Traceback (most recent call last):
    ...
    ValueError: nested deeper than 3 levels (limits.MAX_DEPTH)
    """
    sizes: dict[str, int] = {}  # anchor -> expanded size of its node
    stack: list[tuple[str | None, int]] = []  # open collections: (anchor, nodes so far)
    total = 0

    def add(n: int) -> None:
        nonlocal total
        total += n
        if total > max_nodes:
            raise ValueError(f"more than {max_nodes} values once aliases are expanded (limits.MAX_NODES)")
        if stack:
            anchor, count = stack[-1]
            stack[-1] = (anchor, count + n)

    for event in yaml.parse(text, Loader=loader):
        if isinstance(event, (yaml.MappingStartEvent, yaml.SequenceStartEvent)):
            if len(stack) >= max_depth:
                raise ValueError(f"nested deeper than {max_depth} levels (limits.MAX_DEPTH)")
            stack.append((event.anchor, 1))
        elif isinstance(event, (yaml.MappingEndEvent, yaml.SequenceEndEvent)):
            anchor, count = stack.pop()
            if anchor is not None:
                sizes[anchor] = count
            total -= count  # re-added to the parent (and the total) below
            add(count)
        elif isinstance(event, yaml.ScalarEvent):
            if event.anchor is not None:
                sizes[event.anchor] = 1
            add(1)
        elif isinstance(event, yaml.AliasEvent):
            add(sizes.get(event.anchor, 1))


# ---------------------------------------------------------------- 3. the budget


def check_name(value: Any, field: str, folder: bool) -> None:
    """Names are short; ``folder`` names (scenario, controller) are safe folder names."""
    require(isinstance(value, str), field, f"must be a string, got {type(value).__name__}")
    require(0 < len(value) <= MAX_NAME, field, f"must have 1 to {MAX_NAME} characters, got {len(value)} (limits.MAX_NAME)")
    if folder:
        require(FOLDER_NAME.fullmatch(value) is not None, field,
                f"{value!r} must be letters, digits and . _ + - (it names a folder), starting with a letter or digit")
    else:
        require(LABEL.fullmatch(value) is not None, field, f"{value!r} may not hold control characters or slashes")


def _at_most(value: float, limit: float, field: str, what: str, constant: str) -> None:
    try:
        value = float(value)
    except OverflowError:  # an integer past float's range (runs: 1 and 400 zeros): was a traceback
        value = math.inf
    require(math.isfinite(value) and value <= limit, field,
            f"{what} would be {value:.3g}, more than the limit {limit:.3g} (limits.{constant})")


def check_budget(spec: Any) -> None:
    """Refuse a parsed ``ScenarioSpec`` whose execution would cost more than the limits.

    Raises ``FieldError`` naming the field. Only arithmetic on the spec: nothing is built.
    """
    from grc.core import perturb  # the op table, to count jitter's vertices

    check_name(spec.name, "name", folder=True)
    m = spec.map
    cells = (m.width / m.cell) * (m.height / m.cell)
    _at_most(cells * spec.planner.headings, MAX_COST_VOLUME, "map.cell", "the cost volume (cells x headings)",
             "MAX_COST_VOLUME")
    _at_most(spec.planner.headings, MAX_HEADINGS, "planner.headings", "headings", "MAX_HEADINGS")
    # The cost is measured in camera pixels and planned in map cells: a camera that does
    # not resolve one cell measures a different quantity (0.05 px/mm read 3.6x the cost).
    require(spec.camera.px_per_mm * m.cell * 1000 >= 1.0 - 1e-9, "camera.px_per_mm",
            f"must resolve the map's {m.cell * 1000:g} mm cells: at least {1 / (m.cell * 1000):g} px/mm, "
            f"got {spec.camera.px_per_mm:g}")
    c = spec.camera
    pixels = (m.width * 1000 * c.px_per_mm) * (m.height * 1000 * c.px_per_mm)
    _at_most(pixels, MAX_CAMERA_PIXELS, "camera.px_per_mm", "a camera frame's pixels", "MAX_CAMERA_PIXELS")
    # The margin adds pixels on every side (a 1e6 m margin was a 10^18-pixel frame).
    pad = 2 * c.view_margin * 1000 * c.px_per_mm
    pixels = (m.width * 1000 * c.px_per_mm + pad) * (m.height * 1000 * c.px_per_mm + pad)
    _at_most(pixels, MAX_CAMERA_PIXELS, "camera.margin", "a camera frame's pixels with the margin",
             "MAX_CAMERA_PIXELS")
    _at_most(spec.camera.noise_floor_frames, MAX_NOISE_FLOOR_FRAMES, "camera.noise_floor_frames", "frames",
             "MAX_NOISE_FLOOR_FRAMES")
    e = spec.experiment
    _at_most(e.runs, MAX_RUNS, "experiment.runs", "runs", "MAX_RUNS")
    _at_most(len(e.controllers), MAX_CONTROLLERS, "experiment.controllers", "controllers", "MAX_CONTROLLERS")
    _at_most(e.runs * len(e.controllers), MAX_EXECUTIONS, "experiment.runs", "executions (runs x controllers)",
             "MAX_EXECUTIONS")
    for i, c in enumerate(e.controllers):
        if isinstance(c, dict) and "name" in c:
            check_name(c["name"], f"experiment.controllers[{i}].name", folder=True)
    for name in spec.materials:
        check_name(name, "materials", folder=False)
    for i, p in enumerate(spec.passages):
        check_name(p.name, f"passages[{i}].name", folder=False)
    vertices = {}
    for i, b in enumerate(spec.blocks):
        check_name(b.name, f"blocks[{i}].name", folder=False)
        vertices[b.name] = 4 if b.rect is not None else len(b.polygon)
        _at_most(vertices[b.name], MAX_VERTICES, f"blocks[{i}].polygon", "vertices", "MAX_VERTICES")
    _at_most(len(spec.robot.footprint), MAX_VERTICES, "robot.footprint", "vertices", "MAX_VERTICES")
    for i, raw in enumerate(spec.perturbations):
        if not (isinstance(raw, dict) and raw.get("op") == "jitter"):
            continue
        per_edge = raw.get("vertices_per_edge", perturb.Jitter.vertices_per_edge)
        require(isinstance(per_edge, int) and not isinstance(per_edge, bool), f"perturbations[{i}].vertices_per_edge",
                f"expected an integer, got {per_edge!r}")
        blocks = raw.get("blocks", ())
        for name in blocks if isinstance(blocks, (list, tuple)) else ():
            if name in vertices:
                vertices[name] *= max(per_edge, 1)
                _at_most(vertices[name], MAX_VERTICES, f"perturbations[{i}].vertices_per_edge",
                         f"block {name}'s vertices", "MAX_VERTICES")
