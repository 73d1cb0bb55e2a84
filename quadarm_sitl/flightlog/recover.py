"""`quadarm-sitl recover`: a flight log cut short by a kill, rewritten as a complete MCAP.

A SIGKILL leaves the log without its summary section (indexes, statistics) and with a
partial last chunk: stream readers read it up to the cut, indexed readers (mcap's
`make_reader`, Foxglove) refuse it. The copy holds every record before the cut (schemas,
channels, messages with their log time, publish time, sequence and data, metadata,
attachments), written through the mcap library with chunks, indexes and a summary section,
compressed with zstd as the recorder writes. A metadata record `recovered` says where it
comes from and how much it kept.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from mcap.records import Attachment, Channel, Footer, Header, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer

from quadarm_sitl.flightlog.reader import RECOVERED, check_is_mcap, records_before_the_cut

CHUNK_SIZE = 64 * 1024             # as the recorder writes (docs/log-format.md)
LIBRARY = "quadarm-sitl recover"   # the copy's header, when the cut file has none


class RecoverError(ValueError):
    """The copy cannot be written (the message names the path)."""


@dataclass
class Recovered:
    """What the copy holds."""
    path: Path
    messages: int = 0
    channels: int = 0
    schemas: int = 0
    metadata: int = 0
    attachments: int = 0
    orphan_messages: int = 0       # on a channel the cut file never declared: not copied
    first_log_time_ns: int | None = None
    last_log_time_ns: int | None = None
    was_complete: bool = False     # the input had its footer: nothing was cut


def default_output(log: str | Path) -> Path:
    """`<name>-recovered.mcap` beside the cut log."""
    log = Path(log)
    return log.with_name(f"{log.stem}-recovered.mcap")


class _Copier:
    """Writes the records of the cut file into a new MCAP, with ids renumbered by the
    writer (schemas and channels repeated in the cut file are written once)."""

    def __init__(self, out, result: Recovered):
        self.writer = Writer(out, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
        self.result = result
        self.started = False
        self.schema_ids: dict[int, int] = {0: 0}      # id in the cut file -> id in the copy
        self.channel_ids: dict[int, int] = {}

    def start(self, profile: str, library: str) -> None:
        self.writer.start(profile=profile, library=library)
        self.started = True

    def copy(self, record) -> None:
        if isinstance(record, Header):
            self.start(record.profile, record.library)
            return
        if not self.started:
            self.start("", LIBRARY)
        if isinstance(record, Schema):
            self._schema(record)
        elif isinstance(record, Channel):
            self._channel(record)
        elif isinstance(record, Message):
            self._message(record)
        elif isinstance(record, Metadata):
            self.writer.add_metadata(record.name, dict(record.metadata))
            self.result.metadata += 1
        elif isinstance(record, Attachment):
            self.writer.add_attachment(record.create_time, record.log_time, record.name,
                                       record.media_type, record.data)
            self.result.attachments += 1
        # the rest (indexes, statistics, summary offsets, data end, footer) is rebuilt
        # by the writer

    def _schema(self, schema: Schema) -> None:
        if schema.id in self.schema_ids:
            return
        self.schema_ids[schema.id] = self.writer.register_schema(
            schema.name, schema.encoding, schema.data)
        self.result.schemas += 1

    def _channel(self, channel: Channel) -> None:
        if channel.id in self.channel_ids or channel.schema_id not in self.schema_ids:
            return
        self.channel_ids[channel.id] = self.writer.register_channel(
            channel.topic, channel.message_encoding, self.schema_ids[channel.schema_id],
            dict(channel.metadata))
        self.result.channels += 1

    def _message(self, message: Message) -> None:
        channel_id = self.channel_ids.get(message.channel_id)
        if channel_id is None:
            self.result.orphan_messages += 1
            return
        self.writer.add_message(channel_id, log_time=message.log_time, data=message.data,
                                publish_time=message.publish_time, sequence=message.sequence)
        r = self.result
        r.messages += 1
        if r.first_log_time_ns is None or message.log_time < r.first_log_time_ns:
            r.first_log_time_ns = message.log_time
        if r.last_log_time_ns is None or message.log_time > r.last_log_time_ns:
            r.last_log_time_ns = message.log_time

    def finish(self, source: Path) -> None:
        if not self.started:
            self.start("", LIBRARY)
        self.writer.add_metadata(RECOVERED, {
            "from": source.name, "messages": str(self.result.messages),
            "was_complete": str(self.result.was_complete).lower()})
        self.writer.finish()


def recover_log(log: str | Path, out: str | Path) -> Recovered:
    """Copy the records of `log` before its cut into `out`, a complete, indexed MCAP.
    Raises reader.NotAFlightLog for an input that is not MCAP, RecoverError when the
    copy cannot be written. The copy is written beside `out` and renamed when whole."""
    log, out = Path(log), Path(out)
    check_is_mcap(log)
    if out.exists() and out.resolve() == log.resolve():
        raise RecoverError(f"{out}: is the cut log itself; give another output (-o)")
    result = Recovered(out)
    partial = out.with_name(out.name + ".part")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        with log.open("rb") as src, partial.open("wb") as dst:
            copier = _Copier(dst, result)
            for record in records_before_the_cut(src):
                if isinstance(record, Footer):
                    result.was_complete = True
                copier.copy(record)
            copier.finish(log)
        os.replace(partial, out)
    except OSError as exc:
        raise RecoverError(f"{out}: cannot be written ({exc.strerror})") from None
    finally:
        if partial.exists():                   # gone already when the copy is whole
            partial.unlink()
    return result
