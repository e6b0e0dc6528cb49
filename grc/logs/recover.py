"""``recover``: rebuild a truncated or damaged run log as a new, valid indexed MCAP.

What it promises, because a user runs it on the only copy of an execution:

- The input is never modified, renamed or removed.
- An existing file is never overwritten unless ``force`` (and never the input itself).
- The output never holds fewer messages than the input: a finished file (it has a
  footer) must give back every message its index counts, read through the index when
  its data section is damaged (a corrupted chunk length); a truncated file (a killed
  writer's ``.part``) gives back every whole record, dropping only the cut-off last one.
- The output is written to a temporary name in the target folder, read back (indexed,
  every message there, every JSON message decodes) and only then given its name.

- A file that is not an MCAP file, or holds no message (a ``.part`` cut after its
  header, or inside its first chunk: ``_why_empty``), is refused as bad input
  (``LogInputError``, exit 2): there is nothing to recover.

Anything else is refused with ``LogError`` and nothing is left behind.
"""

from __future__ import annotations

import errno
import io
import os
import stat
import struct
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, DataEnd, Message, Metadata, Schema
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from grc import __version__
from grc.core.errors import LogError, LogInputError
from grc.logs import channels as ch
from grc.logs import mcapio
from grc.logs.layout import PART_SUFFIX

RECOVERED_PREFIX = "recovered-"


@dataclass
class _Content:
    """What could be read back from a damaged file, ready to be rewritten."""

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    items: list[Message | Attachment | Metadata] = field(default_factory=list)

    @property
    def messages(self) -> int:
        return sum(isinstance(r, Message) for r in self.items)

    def has_topic(self, topic: str) -> bool:
        ids = {cid for cid, c in self.channels.items() if c.topic == topic}
        return any(isinstance(r, Message) and r.channel_id in ids for r in self.items)


def _from_stream(data: bytes, name: str) -> tuple[_Content, bool]:
    """The records of the data section in file order, and whether it was read to its end
    (a ``DataEnd`` record: every message the file holds is in the content). A damaged
    record after the data section (in the summary) does not matter."""
    content = _Content()
    data_end = False
    try:
        for record in mcapio.stream_records(io.BytesIO(data), name, validate_crcs=True):
            if isinstance(record, Schema):
                content.schemas.setdefault(record.id, record)
            elif isinstance(record, Channel):
                content.channels.setdefault(record.id, record)
            elif isinstance(record, Message):
                if record.channel_id not in content.channels:
                    raise LogError(f"{name}: message on unknown channel id {record.channel_id}")
                content.items.append(record)
            elif isinstance(record, (Attachment, Metadata)):
                content.items.append(record)
            elif isinstance(record, DataEnd):
                data_end = True
    except LogError:
        if not data_end:
            raise
    return content, data_end


def _from_index(data: bytes) -> tuple[_Content | None, int | None]:
    """The content read through the summary section, and the message count it states."""
    try:
        reader = make_reader(io.BytesIO(data), validate_crcs=True)
        summary = reader.get_summary()
    except mcapio.CORRUPT:
        return None, None
    if summary is None or summary.statistics is None:
        return None, None
    expected = summary.statistics.message_count
    try:
        content = _Content(dict(summary.schemas), dict(summary.channels))
        content.items = [m for _, _, m in reader.iter_messages(log_time_order=False)]
        content.items += list(reader.iter_attachments()) + list(reader.iter_metadata())
    except mcapio.CORRUPT:
        return None, expected
    return content, expected


def _salvage(data: bytes, name: str) -> _Content:
    """The most complete readable content of ``data``; ``LogError`` if it would lose messages."""
    finished = mcapio.has_footer(io.BytesIO(data))
    try:
        streamed, whole = _from_stream(data, name)
        candidates, stream_error = [streamed], ""
    except LogError as err:
        streamed, whole, candidates, stream_error = None, False, [], str(err)
    indexed, expected = _from_index(data) if finished else (None, None)
    if indexed is not None:
        candidates.append(indexed)
    if not candidates:
        raise LogError(stream_error or f"{name}: no readable records")
    best = max(candidates, key=lambda c: c.messages)  # ties: the stream (file order)
    if expected is not None and best.messages < expected:
        raise LogError(f"{name}: recovery would keep {best.messages} of the {expected} messages the file's "
                       "index counts; refused (the input is unchanged)")
    if finished and expected is None and not (best is streamed and whole):
        raise LogError(f"{name}: the file was finished but its data ends early and its index is unreadable; "
                       "recovery would drop messages; refused (the input is unchanged)")
    return best


def _why_empty(data: bytes) -> str:
    """Why a file holds no message: it ended before one was written, or inside the chunk
    that holds the first ones.

    The first chunk (schemas, channels and ``/grc/meta``: 7-9 kB) is written whole when
    ``meta`` flushes it, so a killed writer leaves it whole or absent; a file cut inside
    it (a copy cut short, a full disk) cannot give its messages back: a zstd block
    decodes only whole (the first 7,895 of a chunk's 8,391 bytes decode to nothing), and
    the message it would give first, ``/grc/meta``, is the one that is cut.
    """
    end = mcapio.complete_prefix(data)
    if end + 9 <= len(data) and data[end] == Opcode.CHUNK:
        (length,) = struct.unpack_from("<Q", data, end + 1)
        return (f"it ends {len(data) - end} bytes into the {9 + length}-byte chunk that holds its first messages, "
                "and a cut chunk cannot be decoded")
    return "no message was written before it ended"


def default_target(src: Path, has_summary: bool) -> Path:
    """Where ``recover`` writes without ``out``.

    A ``run-NNN.mcap.part`` holding its summary (the writer died between the summary and
    the rename) becomes ``run-NNN.mcap``; anything else becomes ``recovered-<name>.mcap``
    beside it, a name the experiment layout (``run-*.mcap``) does not pick up.

    Parameters
    ----------
    src : Path
        The log being recovered.
    has_summary : bool
        Whether it holds ``/grc/summary``.

    >>> default_target(Path("d/run-003.mcap"), True).as_posix()
    'd/recovered-run-003.mcap'
    >>> default_target(Path("d/run-003.mcap.part"), True).as_posix()
    'd/run-003.mcap'
    """
    name = src.name
    if name.endswith(PART_SUFFIX):
        name = name[: -len(PART_SUFFIX)]
        if has_summary:
            return src.with_name(name)
    if not name.endswith(".mcap"):
        name += ".mcap"
    return src.with_name(RECOVERED_PREFIX + name)


def _check_target(src: Path, target: Path, force: bool) -> None:
    if os.path.lexists(target):
        if target.exists() and os.path.samefile(target, src):
            raise LogInputError(f"{target}: is the input; recover never modifies its input (use another --out)")
        if not target.is_file():
            raise LogInputError(f"{target}: exists and is not a regular file; not replaced")
        if not force:
            raise LogInputError(f"{target}: exists; not overwritten (pass --force to replace it, or --out elsewhere)")


def _write(content: _Content, f) -> None:
    writer = Writer(f, chunk_size=64 * 1024, compression=CompressionType.ZSTD)
    writer.start(profile="", library=f"grc/{__version__} recover {LIBRARY_IDENTIFIER}")
    schema_ids = {0: 0}
    for sid in sorted(content.schemas):
        s = content.schemas[sid]
        schema_ids[sid] = writer.register_schema(s.name, s.encoding, s.data)
    channel_ids = {}
    for cid in sorted(content.channels):
        c = content.channels[cid]
        channel_ids[cid] = writer.register_channel(c.topic, c.message_encoding, schema_ids.get(c.schema_id, 0),
                                                   dict(c.metadata))
    for record in content.items:
        if isinstance(record, Message):
            image = content.channels[record.channel_id].topic == ch.CAMERA
            if image:
                writer.flush()  # frames in chunks of their own, as the RunWriter does
            writer.add_message(channel_ids[record.channel_id], record.log_time, record.data,
                               record.publish_time, record.sequence)
            if image:
                writer.flush()
        elif isinstance(record, Attachment):
            writer.add_attachment(record.create_time, record.log_time, record.name, record.media_type, record.data)
        elif isinstance(record, Metadata):
            writer.add_metadata(record.name, dict(record.metadata))
    writer.finish()


def _read_back(path: Path, content: _Content, name: str) -> None:
    """The written file reads through its index with every message, each JSON one decoding."""
    json_topics = {c.topic for c in content.channels.values() if c.message_encoding == ch.JSON}
    try:
        with mcapio.opened(path) as (stream, tmp_name):
            raw = mcapio.raw(stream, tmp_name, None)
        for topic, message in raw.messages:
            if topic in json_topics:
                mcapio.decode(message, topic, name)
    except LogError as err:
        raise LogError(f"{name}: the rebuilt log would still fail to read ({err}); refused") from None
    if len(raw.messages) != content.messages or (content.messages and not raw.indexed):
        raise LogError(f"{name}: the rebuilt log reads back {len(raw.messages)} of {content.messages} messages; refused")


def recover(src: str | os.PathLike[str], out: str | os.PathLike[str] | None = None, *, force: bool = False) -> Path:
    """Rebuild a truncated or damaged log as a new valid indexed MCAP; never touch the input.

    Every whole record is kept (schemas, channels, messages, attachments, metadata); a
    truncated last record is dropped. A finished file whose data section is damaged is
    rebuilt from its index. Refused (``LogError``, nothing written) when the result would
    hold fewer messages than the input, would still fail to read, or would replace an
    existing file without ``force``.

    Parameters
    ----------
    src : path
        The damaged or truncated log (a regular file; never modified).
    out : path, optional
        Where to write (default: ``default_target``: ``run-NNN.mcap`` for a ``.part``
        holding its summary, else ``recovered-<name>.mcap`` beside the input).
    force : bool
        Replace ``out`` if it exists (never the input itself).

    Returns
    -------
    Path
        The file written.
    """
    src = Path(src)
    with mcapio.opened(src) as (stream, name):
        data = stream.read()
        mode = stat.S_IMODE(os.fstat(stream.fileno()).st_mode)
    if not data.startswith(mcapio.MAGIC):  # bad input, not a damaged log: exit 2
        raise LogInputError(f"{name}: not an MCAP file (it does not start with the MCAP magic); nothing recovered")
    content = _salvage(data, name)
    if not content.items:  # a killed writer's header, schemas, channels: an empty log helps no one
        raise LogInputError(f"{name}: nothing to recover ({_why_empty(data)}); nothing written")
    target = Path(out) if out is not None else default_target(src, content.has_topic(ch.SUMMARY))
    _check_target(src, target, force)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".recovering", dir=target.parent)
    except OSError as err:  # a name too long or a file in the way is bad input (exit 2), a full disk a failure
        bad = err.errno in (errno.ENOTDIR, errno.ENAMETOOLONG, errno.EEXIST)
        raise (LogInputError if bad else LogError)(f"{target}: cannot write recovered log: "
                                                   f"{err.strerror or err}") from None
    tmp = Path(tmp_name)
    try:
        with os.fdopen(fd, "wb") as f:
            _write(content, f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, mode)
        _read_back(tmp, content, name)
        _place(tmp, target, force)
        mcapio.fsync_dir(target.parent)
    except OSError as err:
        raise LogError(f"{target}: cannot write recovered log: {err.strerror or err}") from None
    finally:
        tmp.unlink(missing_ok=True)
    return target


def _place(tmp: Path, target: Path, force: bool) -> None:
    """Give ``tmp`` the name ``target``: replacing it only with ``force``, atomically."""
    if force:
        os.replace(tmp, target)
        return
    try:
        os.link(tmp, target)  # fails if target appeared meanwhile: no overwrite, even in a race
    except FileExistsError:
        raise LogInputError(f"{target}: exists; not overwritten (pass --force to replace it, or --out elsewhere)") from None
    except OSError:  # a filesystem without hard links
        if os.path.lexists(target):
            raise LogInputError(f"{target}: exists; not overwritten (pass --force)") from None
        os.replace(tmp, target)
