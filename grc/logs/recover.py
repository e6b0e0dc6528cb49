"""``recover``: rebuild a truncated or damaged run log as a valid indexed MCAP."""

from __future__ import annotations

import os
from pathlib import Path

from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from grc import __version__
from grc.core.errors import LogError
from grc.logs import channels as ch
from grc.logs.layout import PART_SUFFIX
from grc.logs.mcapio import fsync_dir, stream_records


def recover(src: str | os.PathLike[str], dst: str | os.PathLike[str] | None = None) -> Path:
    """Rebuild a truncated log (e.g. a killed writer's ``.part``) as a valid indexed MCAP.

    Every whole record is kept (schemas, channels, messages, attachments, metadata); a
    truncated last record is dropped. With no ``dst``: a ``run-NNN.mcap.part`` that
    holds a ``/grc/summary`` (the crash came after the summary, before the rename)
    becomes ``run-NNN.mcap`` and the ``.part`` is removed; anything else is rebuilt in
    place, keeping its name, so a final name still means a complete run.

    Parameters
    ----------
    src : path
        The damaged or truncated log.
    dst : path, optional
        Where to write the rebuilt log (default: the rule above).

    Returns
    -------
    Path
        The file written.
    """
    src = Path(src)
    try:
        with open(src, "rb") as f:
            records = list(stream_records(f, str(src)))
    except OSError as err:
        raise LogError(f"{src}: cannot open log: {err.strerror or err}") from None
    channels: dict[int, Channel] = {}
    has_summary = False
    for record in records:
        if isinstance(record, Channel):
            channels.setdefault(record.id, record)
        elif isinstance(record, Message) and record.channel_id in channels:
            has_summary = has_summary or channels[record.channel_id].topic == ch.SUMMARY
    if dst is not None:
        target = Path(dst)
    elif src.name.endswith(PART_SUFFIX) and has_summary:
        target = src.with_name(src.name[: -len(PART_SUFFIX)])
    else:
        target = src
    tmp = target.with_name(target.name + ".recovering")
    schema_map: dict[int, int] = {0: 0}
    channel_map: dict[int, int] = {}
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        with open(tmp, "wb") as f:
            writer = Writer(f, chunk_size=64 * 1024, compression=CompressionType.ZSTD)
            writer.start(profile="", library=f"grc/{__version__} recover {LIBRARY_IDENTIFIER}")
            for record in records:
                if isinstance(record, Schema) and record.id not in schema_map:
                    schema_map[record.id] = writer.register_schema(record.name, record.encoding, record.data)
                elif isinstance(record, Channel) and record.id not in channel_map:
                    channel_map[record.id] = writer.register_channel(
                        record.topic, record.message_encoding, schema_map.get(record.schema_id, 0),
                        dict(record.metadata),
                    )
                elif isinstance(record, Message):
                    if record.channel_id not in channel_map:
                        raise LogError(f"{src}: message on unknown channel id {record.channel_id}")
                    image = channels[record.channel_id].topic == ch.CAMERA
                    if image:
                        writer.flush()
                    writer.add_message(channel_map[record.channel_id], record.log_time, record.data,
                                       record.publish_time, record.sequence)
                    if image:
                        writer.flush()
                elif isinstance(record, Attachment):
                    writer.add_attachment(record.create_time, record.log_time, record.name,
                                          record.media_type, record.data)
                elif isinstance(record, Metadata):
                    writer.add_metadata(record.name, dict(record.metadata))
            writer.finish()
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
        if dst is None and target != src:
            src.unlink()
        fsync_dir(target.parent)
    except (OSError, LogError) as err:
        tmp.unlink(missing_ok=True)
        if isinstance(err, LogError):
            raise
        raise LogError(f"{target}: cannot write recovered log: {err.strerror or err}") from None
    return target

