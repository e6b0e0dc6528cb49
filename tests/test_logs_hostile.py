"""Hostile logs (issue 12): recover never loses or overwrites data, a FIFO or device is
refused without being opened, ``verify`` names a log's contradictions. Every test here
fails on the code before the fix."""

from __future__ import annotations

import dataclasses
import io
import os
import struct
import threading

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_logs import _messages, run_file, small_run, write_run  # noqa: F401 - fixtures

from grc import logs
from grc.core.errors import LogError
from grc.logs import channels as ch


# ---------------------------------------------------------------- hostile logs
def _records(data):
    """(offset, opcode) of every record of a finished MCAP, in file order, to its footer."""
    from mcap.opcode import Opcode

    pos, found = 8, []
    while pos + 9 <= len(data):
        opcode, length = struct.unpack_from("<BQ", data, pos)
        found.append((pos, opcode))
        if opcode == Opcode.FOOTER:
            break
        pos += 9 + length
    return found


def _chunk_offsets(data):
    """File offsets of the chunk records of a finished MCAP."""
    from mcap.opcode import Opcode

    return [pos for pos, opcode in _records(data) if opcode == Opcode.CHUNK]


@pytest.fixture(scope="module")
def long_run(tmp_path_factory):
    path = tmp_path_factory.mktemp("long") / "run-000.mcap"
    written = write_run(path, n_steps=33)
    return path.read_bytes(), written


def _leftovers(folder, *keep):
    return sorted(p.name for p in folder.iterdir() if p.name not in keep)


def test_recover_rebuilds_a_corrupted_chunk_length_from_the_index(long_run, tmp_path):
    data, written = long_run
    bad = bytearray(data)
    chunk = _chunk_offsets(data)[len(_chunk_offsets(data)) // 2]
    struct.pack_into("<Q", bad, chunk + 1, struct.unpack_from("<Q", data, chunk + 1)[0] + 7)
    src = tmp_path / "run-000.mcap"
    src.write_bytes(bytes(bad))
    out = logs.recover(src)
    assert src.read_bytes() == bytes(bad)  # the input is untouched
    log = logs.read_run(out)  # every step and the summary, not a 13-of-33 "recovery"
    assert log.steps == written["steps"] and log.summary == written["summary"]
    assert _messages(open(out, "rb")) == _messages(io.BytesIO(data))
    assert _leftovers(tmp_path) == ["recovered-run-000.mcap", "run-000.mcap"]


def test_recover_refuses_to_lose_messages_it_cannot_read(long_run, tmp_path):
    """Damaged data section and an unusable index: refused, nothing written."""
    data, _ = long_run
    bad = bytearray(data)
    chunk = _chunk_offsets(data)[5]
    struct.pack_into("<Q", bad, chunk + 1, 2**40)  # the stream stops at chunk 5...
    size = len(bad)
    summary_start = struct.unpack_from("<Q", bad, size - 8 - 20)[0]
    bad[summary_start: size - 40] = b"\xff" * (size - 40 - summary_start)  # ...and the index is gone
    src = tmp_path / "run-000.mcap"
    src.write_bytes(bytes(bad))
    with pytest.raises(LogError, match="refused"):
        logs.recover(src)
    assert src.read_bytes() == bytes(bad) and _leftovers(tmp_path) == ["run-000.mcap"]


def test_recover_never_replaces_a_complete_log_from_a_stray_part(small_run, tmp_path):
    data, written = small_run
    final = tmp_path / "run-000.mcap"
    other = write_run(final, n_steps=3)  # a complete log of another execution
    before = final.read_bytes()
    part = logs.part_path(final)
    part.write_bytes(data[:-100])  # holds its summary: its default target is run-000.mcap
    with pytest.raises(LogError, match="exists; not overwritten"):
        logs.recover(part)
    assert final.read_bytes() == before and logs.read_run(final).steps == other["steps"]
    assert part.read_bytes() == data[:-100] and _leftovers(tmp_path) == ["run-000.mcap", "run-000.mcap.part"]
    # --out onto an existing file: refused too; with force it is replaced
    dst = tmp_path / "mine.mcap"
    dst.write_bytes(b"precious")
    with pytest.raises(LogError, match="exists"):
        logs.recover(part, dst)
    assert dst.read_bytes() == b"precious"
    assert logs.recover(part, dst, force=True) == dst and logs.read_run(dst).steps == written["steps"]
    assert logs.recover(part, force=True) == final and logs.read_run(final).steps == written["steps"]
    assert part.exists()


def test_recover_never_writes_onto_its_input(small_run, tmp_path):
    data, _ = small_run
    src = tmp_path / "run-000.mcap.part"
    src.write_bytes(data[:-100])
    for out in (src, tmp_path / "." / src.name):
        with pytest.raises(LogError, match="is the input"):
            logs.recover(src, out, force=True)
    link = tmp_path / "link.mcap"
    link.symlink_to(src)
    with pytest.raises(LogError, match="is the input"):
        logs.recover(src, link, force=True)
    assert src.read_bytes() == data[:-100]


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_a_flipped_byte_never_recovers_into_a_bad_file(long_run, tmp_path_factory, data):
    raw, written = long_run
    truncated = data.draw(st.booleans())  # a killed writer's prefix, or a finished file
    base = raw[: len(raw) * 2 // 3] if truncated else raw
    pos = data.draw(st.integers(8, len(base) - 1))
    bad = bytearray(base)
    bad[pos] ^= 1 << data.draw(st.integers(0, 7))
    folder = tmp_path_factory.mktemp("flip")
    src = folder / "run-000.mcap.part"
    src.write_bytes(bytes(bad))
    try:
        out = logs.recover(src)
    except LogError:
        assert _leftovers(folder) == ["run-000.mcap.part"]  # refused: nothing written
    else:
        log = logs.read_run(out)  # it reads back, and holds only what was written
        assert log.steps == written["steps"][: len(log.steps)]
        if not truncated:
            assert log.steps == written["steps"] and log.summary == written["summary"]
    assert src.read_bytes() == bytes(bad)


@pytest.fixture
def fifo(tmp_path):
    path = tmp_path / "run-000.mcap"
    os.mkfifo(path)
    return path


def _returns_without_blocking(fn, path):
    """Run ``fn(path)`` in a thread; if it blocks in open(), release it and fail."""
    result = {}

    def target():
        try:
            result["value"] = fn(path)
        except BaseException as err:  # noqa: BLE001 - handed to the test
            result["error"] = err

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(30)
    if thread.is_alive():
        fd = os.open(path, os.O_WRONLY | os.O_NONBLOCK)  # a writer lets the blocked open return
        os.close(fd)
        thread.join(5)
        pytest.fail(f"{fn.__name__} opened the FIFO for reading")
    return result


@pytest.mark.parametrize("fn", [logs.read_run, logs.read_meta, logs.read_plan, logs.read_summary, logs.describe,
                                logs.read, logs.summaries, logs.recover, lambda p: logs.read_topic(p, ch.STEP)])
def test_a_fifo_is_refused_never_opened(fifo, fn):
    result = _returns_without_blocking(fn, fifo)
    assert isinstance(result.get("error"), LogError), result
    assert "not a regular file (a FIFO)" in str(result["error"]) and "\n" not in str(result["error"])


def test_a_fifo_in_a_log_folder_is_not_complete_and_not_opened(fifo):
    assert _returns_without_blocking(logs.is_complete, fifo) == {"value": False}
    assert _returns_without_blocking(logs.completed_runs, fifo.parent) == {"value": set()}
    assert isinstance(_returns_without_blocking(logs.read, fifo.parent).get("error"), LogError)


def test_devices_and_folders_are_refused(tmp_path):
    for path in ("/dev/null", "/dev/zero", tmp_path):
        with pytest.raises(LogError, match="not a regular file"):
            logs.read_run(path)
    with pytest.raises(LogError, match="not a regular file"):
        logs.recover("/dev/zero")


def test_cli_refuses_a_fifo_and_an_existing_target_in_one_line(fifo, small_run, tmp_path):
    from click.testing import CliRunner

    from grc.cli.main import main

    runner = CliRunner()
    for args in (["logs", "show", str(fifo)], ["logs", "recover", str(fifo)]):
        result = _returns_without_blocking(lambda a: runner.invoke(main, a), args)["value"]
        assert result.exit_code == 2 and "not a regular file" in result.output, result.output
        assert result.output.count("\n") == 1 and "Traceback" not in result.output
    data, _ = small_run
    part = tmp_path / "x" / "run-000.mcap.part"
    part.parent.mkdir()
    part.write_bytes(data[:-100])
    (tmp_path / "x" / "run-000.mcap").write_bytes(b"kept")
    result = runner.invoke(main, ["logs", "recover", str(part)])
    assert result.exit_code == 2 and "--force" in result.output and result.output.count("\n") == 1
    assert (tmp_path / "x" / "run-000.mcap").read_bytes() == b"kept"
    result = runner.invoke(main, ["logs", "recover", str(part), "--force"])
    assert result.exit_code == 0 and logs.is_complete(tmp_path / "x" / "run-000.mcap")


# ---------------------------------------------------------------- verify
def test_verify_accepts_a_consistent_log(run_file):
    assert logs.verify(logs.read_run(run_file[0])) == []


def _with(log, **changes):
    return dataclasses.replace(log, **changes)


def test_verify_names_each_contradiction(run_file):
    log = logs.read_run(run_file[0])
    summary, steps = log.summary, log.steps
    cases = {
        "not the sum of the step costs": _with(log, summary={**summary, "total_cost": summary["total_cost"] * 1.001}),
        "total_cost is null on a complete run": _with(log, summary={**summary, "total_cost": None}),
        "duplicated: [2]": _with(log, steps=steps[:2] + [steps[1]] + steps[2:]),
        "missing: [3]": _with(log, steps=steps[:2] + steps[3:]),
        "summary says 5 steps, the log holds 4": _with(log, steps=steps[:4]),
        "step cost(s) are null": _with(log, steps=[{**steps[0], "cost": None}] + steps[1:]),
        "did not finish": _with(log, summary=None),
        "/grc/meta is missing": _with(log, meta=None),
        "complete, but 5 of 6 planned": _with(log, plan={**log.plan, "states": log.plan["states"] + [[0, 0, 0]]},
                                              replans=[]),
    }
    for expected, broken in cases.items():
        problems = logs.verify(broken)
        assert any(expected in p for p in problems), (expected, problems)
        assert all(p.startswith(str(run_file[0])) for p in problems)
    # within the relative tolerance: fine; an aborted run may stop early and have no total
    assert logs.verify(_with(log, summary={**summary, "total_cost": summary["total_cost"] * (1 + 1e-9)})) == []
    aborted = {**summary, "status": "aborted", "steps": 4, "total_cost": None}
    assert logs.verify(_with(log, summary=aborted, steps=steps[:4])) == []


def test_describe_lists_the_contradictions(small_run, tmp_path):
    data, written = small_run
    path = tmp_path / "run-000.mcap"
    summary = {**written["summary"], "total_cost": 1e6}
    with logs.RunWriter(path) as w:
        w.meta(written["meta"])
        w.plan(written["plan"])
        for step in written["steps"]:
            w.step(step)
        w.summary(summary)
    text = logs.describe(path)
    assert "problem     total_cost 1e+06 mm^2 is not the sum of the step costs 15 mm^2" in text
    assert "problem" not in logs.describe(io.BytesIO(data))


@settings(max_examples=80, deadline=None)
@given(st.data())
def test_a_flipped_byte_is_never_read_as_different_data(long_run, data):
    """Chunk CRCs are checked on reading: a damaged log raises LogError or reads as written."""
    raw, written = long_run
    pos = data.draw(st.integers(8, len(raw) - 1))
    bad = bytearray(raw)
    bad[pos] ^= 1 << data.draw(st.integers(0, 7))
    try:
        log = logs.read_run(io.BytesIO(bytes(bad)))
    except LogError:
        return
    assert log.steps == written["steps"][: len(log.steps)]
    assert log.summary in (None, written["summary"]) and log.meta in (None, {**written["meta"], "grc_version": logs.__version__})


# ---------------------------------------------------------------- a damaged summary section


def _read_or_refuse(data, written):
    """A damaged log reads as written (every step) or raises LogError; nothing else."""
    try:
        log = logs.read_run(io.BytesIO(bytes(data)))
    except LogError:
        return "refused"
    assert log.steps == written["steps"][: len(log.steps)]
    if log.summary is not None:  # a log that reads to its summary lost nothing on the way
        assert log.steps == written["steps"] and log.summary == written["summary"]
        assert log.meta == {**written["meta"], "grc_version": logs.__version__}
    return "read"


def test_a_chunk_index_whose_opcode_flipped_does_not_lose_its_chunk(long_run):
    from mcap.opcode import Opcode

    raw, written = long_run
    indexes = [pos for pos, op in _records(raw) if op == Opcode.CHUNK_INDEX]
    assert len(indexes) > 3
    for pos in indexes:
        bad = bytearray(raw)
        bad[pos] ^= 0x10  # an unknown opcode, which readers skip: the index now misses a chunk
        assert _read_or_refuse(bad, written) == "read"


def test_a_summary_naming_an_unknown_channel_is_not_a_key_error(long_run):
    from mcap.opcode import Opcode

    raw, written = long_run
    stats = next(pos for pos, op in _records(raw) if op == Opcode.STATISTICS)
    # Statistics: message_count u64, schema_count u16, channel_count u32, attachment_count
    # u32, metadata_count u32, chunk_count u32, times 2 x u64, then the map's byte length
    # u32 and its first channel id u16.
    first_id = stats + 9 + 8 + 2 + 4 + 4 + 4 + 4 + 16 + 4
    bad = bytearray(raw)
    struct.pack_into("<H", bad, first_id, 999)
    assert _read_or_refuse(bad, written) == "read"


def test_a_damaged_zstd_frame_header_is_a_damaged_log_not_a_memory_error(long_run):
    """A flipped bit in a chunk's zstd frame header can claim an impossible content size;
    the decompressor's allocation then fails (MemoryError), which is a damaged log."""
    from mcap.opcode import Opcode

    raw, written = long_run
    data_end = next(pos for pos, op in _records(raw) if op == Opcode.DATA_END)
    chunk = _chunk_offsets(raw)[1]
    (name_len,) = struct.unpack_from("<I", raw, chunk + 9 + 28)
    frame = chunk + 9 + 32 + name_len + 8  # the compressed records, after their u64 length
    assert raw[frame : frame + 4] == b"\x28\xb5\x2f\xfd"  # the zstd magic
    for pos in range(frame + 4, frame + 14):
        for bit in range(8):
            bad = bytearray(raw)
            bad[pos] ^= 1 << bit
            _read_or_refuse(bad, written)  # through the index
            _read_or_refuse(bad[:data_end], written)  # and read in order, as a killed run's log is


def test_seeded_flips_in_the_summary_section_read_as_written_or_refuse(long_run):
    import random

    from mcap.opcode import Opcode

    raw, written = long_run
    start = next(pos for pos, op in _records(raw) if op == Opcode.DATA_END)
    rng = random.Random(7)
    for _ in range(300):
        bad = bytearray(raw)
        bad[rng.randrange(start, len(raw))] ^= 1 << rng.randrange(8)
        _read_or_refuse(bad, written)
