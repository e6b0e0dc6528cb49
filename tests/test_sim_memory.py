"""The pymunk foam's C memory: batch buffers are freed with their owner.

pymunk 7.4's ``pymunk.batch.Buffer`` never frees its C arrays; ``batch_buffer`` hands
them to ``ffi.gc``. The growth checks run in a fresh interpreter (RSS after
``gc.collect`` and ``malloc_trim``) with bounds far from both outcomes: a leaking loop
here grows by ~50 MB, a freeing one by well under 1 MB.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

GROWTH = textwrap.dedent("""
    import ctypes, gc, sys
    import pymunk, pymunk.batch
    from grc.backends.sim.pymunk_foam import Speeds, batch_buffer

    libc = ctypes.CDLL("libc.so.6")

    def rss_mb():
        gc.collect()
        libc.malloc_trim(0)
        return int(open("/proc/self/statm").read().split()[1]) * 4096 / 2**20

    space = pymunk.Space()
    for i in range(2000):
        body = pymunk.Body(1.0, float("inf"))
        body.position = (float(i), 0.0)
        body.velocity = (1.0, float(i))
        space.add(body)
    fields = pymunk.batch.BodyFields.BODY_ID | pymunk.batch.BodyFields.POSITION

    def ours():  # what a reset makes: a position buffer and a speed reader, each read
        buf = batch_buffer()
        pymunk.batch.get_space_bodies(space, fields, buf)
        Speeds(space).fastest()

    def upstream():
        pymunk.batch.get_space_bodies(space, fields, pymunk.batch.Buffer())

    make = {"ours": ours, "upstream": upstream}[sys.argv[1]]
    for _ in range(50):  # warm the allocator
        make()
    before = rss_mb()
    for _ in range(600):
        make()
    print(rss_mb() - before)
""")


def _growth_mb(which: str) -> float:
    out = subprocess.run([sys.executable, "-c", GROWTH, which], capture_output=True, text=True, check=True,
                         timeout=120)
    return float(out.stdout.split()[-1])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc and glibc's malloc_trim")
def test_batch_buffers_and_speed_readers_free_their_arrays():
    assert _growth_mb("ours") < 8.0


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc and glibc's malloc_trim")
def test_upstream_batch_buffers_still_leak():
    # Why batch_buffer exists. If this fails, pymunk frees its arrays itself now, and
    # batch_buffer's ffi.gc would free them twice: drop the workaround.
    assert _growth_mb("upstream") > 8.0


def test_a_reset_reads_through_freeing_buffers(monkeypatch):
    from grc import scenario
    from grc.backends import load_scenario, make_backend
    from grc.backends.sim import pymunk_foam

    made, original = [], pymunk_foam.batch_buffer

    def counting():
        made.append(original())
        return made[-1]

    monkeypatch.setattr(pymunk_foam, "batch_buffer", counting)
    backend = make_backend("sim", load_scenario(scenario.resolve_path("quick")))
    backend.reset(0)
    engine = backend._engine
    assert any(b is engine.buffer for b in made) and any(b is engine.speeds._buffer for b in made)
    backend.close()
