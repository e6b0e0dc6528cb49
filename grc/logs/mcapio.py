"""Low-level MCAP access shared by the reader and ``recover``: open regular files only,
find the footer, cut a truncated file to its whole records, list raw messages.

Nothing here decodes the contract beyond JSON; ``grc.logs.reader`` builds ``RunLog``
from these raw messages and ``grc.logs.recover`` rewrites them.
"""

from __future__ import annotations

import io
import json
import os
import stat
import struct
import zlib
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, Union

from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader

from grc.core.errors import LogError, LogInputError

Source = Union[str, "os.PathLike[str]", IO[bytes]]

MAGIC = bytes([137, 77, 67, 65, 80, 48, 13, 10])
FOOTER_LEN = 8 + 8 + 4  # summary_start, summary_offset_start, summary_crc

try:  # the errors a damaged (not merely truncated) record can raise while parsing
    from zstandard import ZstdError as _ZstdError
except ImportError:  # pragma: no cover - zstandard ships with mcap's default extras
    _ZstdError = McapError
# A flipped length or id also raises OverflowError (a length past ssize_t), MemoryError (a
# length that cannot be allocated), KeyError / IndexError (an id that names nothing).
CORRUPT = (McapError, struct.error, ValueError, RuntimeError, _ZstdError, OverflowError, MemoryError, KeyError,
           IndexError)


def regular_file(path: str | os.PathLike[str]) -> Path:
    """``path`` if it names a regular file (symlinks followed); ``LogError`` otherwise.

    Checked with ``os.stat`` before anything opens the path, so a FIFO, a device or a
    socket is refused without being opened (opening a FIFO for reading blocks until a
    writer appears; a device may never end).

    Parameters
    ----------
    path : path
        A log path.
    """
    path = Path(path)
    try:
        mode = os.stat(path).st_mode
    except OSError as err:
        raise LogError(f"{path}: cannot open log: {err.strerror or err}") from None
    if not stat.S_ISREG(mode):
        raise LogInputError(f"{path}: not a regular file ({_kind(mode)}); refusing to read it")
    return path


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a regular file"


def open_regular(path: str | os.PathLike[str]) -> IO[bytes]:
    """Open a regular file for binary reading; refuse anything else without blocking.

    ``O_NONBLOCK`` makes the open itself return at once even if the path was swapped
    for a FIFO after the ``stat``; the ``fstat`` of the opened descriptor then refuses it.

    Parameters
    ----------
    path : path
        A log path.
    """
    path = regular_file(path)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0))
    except OSError as err:
        raise LogError(f"{path}: cannot open log: {err.strerror or err}") from None
    mode = os.fstat(fd).st_mode
    if not stat.S_ISREG(mode):
        os.close(fd)
        raise LogInputError(f"{path}: not a regular file ({_kind(mode)}); refusing to read it")
    return os.fdopen(fd, "rb")


@contextmanager
def opened(source: Source) -> Iterator[tuple[IO[bytes], str]]:
    """``(seekable binary stream, name)`` over a log path (regular files only) or stream."""
    if isinstance(source, (str, os.PathLike)):
        path = Path(source)
        with open_regular(path) as f:
            yield f, str(path)
    else:
        name = getattr(source, "name", None)
        stream: IO[bytes] = source
        if not (hasattr(stream, "seekable") and stream.seekable()):
            stream = io.BytesIO(stream.read())
        yield stream, str(name) if isinstance(name, (str, os.PathLike)) else "<stream>"


def has_footer(stream: IO[bytes]) -> bool:
    """Whether the stream ends with an MCAP footer and magic (the writer finished it)."""
    start = stream.seek(0, io.SEEK_END)
    size = start
    tail_len = 1 + 8 + FOOTER_LEN + len(MAGIC)
    if size < len(MAGIC) + tail_len:
        stream.seek(0)
        return False
    stream.seek(size - tail_len)
    tail = stream.read(tail_len)
    stream.seek(0)
    return (
        tail[-8:] == MAGIC and tail[0] == Opcode.FOOTER
        and struct.unpack_from("<Q", tail, 1)[0] == FOOTER_LEN
    )


def summary_intact(stream: IO[bytes]) -> bool:
    """Whether the summary section (the index) of a stream with a footer matches the
    footer's ``summary_crc`` (True when the writer recorded none).

    The index is outside every chunk's CRC: one flipped byte in a chunk index or a
    channel record there made the indexed reader skip a chunk's messages, or file them
    under another topic, without an error. A damaged index is not used; the file is
    streamed (every chunk CRC-checked) instead.
    """
    size = stream.seek(0, io.SEEK_END)
    footer = size - len(MAGIC) - 9 - FOOTER_LEN
    stream.seek(footer + 9)
    summary_start, _, crc = struct.unpack("<QQI", stream.read(FOOTER_LEN))
    if crc == 0:
        stream.seek(0)
        return True
    if not len(MAGIC) <= summary_start <= footer:
        stream.seek(0)
        return False
    stream.seek(summary_start)
    covered = stream.read(footer + 9 + 16 - summary_start)  # through the footer's summary_offset_start
    stream.seek(0)
    return zlib.crc32(covered) == crc


def complete_prefix(data: bytes) -> int:
    """Byte length of the longest prefix made of whole records (stops after the footer)."""
    pos = len(MAGIC)
    size = len(data)
    while pos + 9 <= size:
        opcode, length = struct.unpack_from("<BQ", data, pos)
        end = pos + 9 + length
        if end > size:
            break
        pos = end
        if opcode == Opcode.FOOTER:
            break
    return pos


def stream_records(stream: IO[bytes], name: str, validate_crcs: bool = False) -> Iterator[Any]:
    """Every whole record of a possibly truncated MCAP, in file order.

    ``validate_crcs``: check each chunk's CRC, so a flipped byte inside a chunk is an
    error (``LogError``) rather than a silently different message.
    """
    data = stream.read()
    if data[: len(MAGIC)] != MAGIC:
        raise LogError(f"{name}: not an MCAP file (or truncated before its header)")
    end = complete_prefix(data)
    reader = StreamReader(io.BytesIO(data[:end]), validate_crcs=validate_crcs)
    try:
        yield from reader.records
    except EndOfFile:
        return  # the whole-record prefix ended (truncated file)
    except CORRUPT as err:
        raise LogError(f"{name}: damaged record in log: {err}") from None


@dataclass
class Raw:
    """Messages of one file: (topic, Message) for the asked topics, counts for all."""

    messages: list[tuple[str, Message]]
    counts: dict[str, int]
    schemas: dict[str, str]
    indexed: bool


def raw(stream: IO[bytes], name: str, topics: Iterable[str] | None) -> Raw:
    """The raw messages on ``topics`` (None: all), through the index if there is one."""
    wanted = None if topics is None else set(topics)
    if has_footer(stream) and summary_intact(stream):
        try:
            found = raw_indexed(stream, wanted)
        except CORRUPT as err:
            raise LogError(f"{name}: damaged log: {err}") from None
        if found is not None:
            return found
        stream.seek(0)
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    counts: dict[str, int] = {}
    messages: list[tuple[str, Message]] = []
    for record in stream_records(stream, name, validate_crcs=True):
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record
            counts.setdefault(record.topic, 0)
        elif isinstance(record, Message):
            channel = channels.get(record.channel_id)
            if channel is None:
                raise LogError(f"{name}: message on unknown channel id {record.channel_id}")
            counts[channel.topic] += 1
            if wanted is None or channel.topic in wanted:
                messages.append((channel.topic, record))
    names = {c.topic: (schemas[c.schema_id].name if c.schema_id in schemas else "") for c in channels.values()}
    return Raw(messages, counts, names, indexed=False)


def raw_indexed(stream: IO[bytes], wanted: set[str] | None) -> Raw | None:
    """The raw messages through the summary section's index; None if it has none."""
    reader = make_reader(stream, validate_crcs=True)
    summary = reader.get_summary()
    if summary is None or not summary.chunk_indexes or summary.statistics is None:
        return None
    counts = {c.topic: 0 for c in summary.channels.values()}
    for cid, count in summary.statistics.channel_message_counts.items():
        counts[summary.channels[cid].topic] = count
    names = {
        c.topic: (summary.schemas[c.schema_id].name if c.schema_id in summary.schemas else "")
        for c in summary.channels.values()
    }
    messages = [
        (channel.topic, message)
        for _, channel, message in reader.iter_messages(topics=wanted, log_time_order=False)
    ]
    expected = sum(n for topic, n in counts.items() if wanted is None or topic in wanted)
    if len(messages) != expected:
        # An index that lost a chunk in a file without a summary CRC (``summary_intact``
        # checks the rest): the data section, read in order, is the truth.
        return None
    return Raw(messages, counts, names, indexed=True)


def decode(message: Message, topic: str, name: str) -> Any:
    """One JSON message, decoded; ``LogError`` naming the file and topic if it is not JSON."""
    try:
        return json.loads(message.data)
    except (ValueError, UnicodeDecodeError, RecursionError) as err:
        raise LogError(f"{name}: {topic}: message is not valid JSON: {err}") from None


def fsync_dir(path: Path) -> None:
    """fsync a folder so a rename in it survives power loss (POSIX only)."""
    if os.name != "posix":
        return
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)
