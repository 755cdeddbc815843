"""Reading recordings back: channels, message counts and duration (``rigconsole record info``,
``GET /api/recordings``), and every message of a file, finished or not.

A finished file has a summary (statistics, chunk indexes) and is read from it through mcap's
seeking reader. A file whose writer was killed has none: it is read record by record from the
start (mcap's stream reader) up to the last complete chunk, and reported ``complete: false``.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import StreamReader, breakup_chunk


@dataclass(frozen=True)
class Read:
    schema: Schema | None
    channel: Channel
    message: Message


MAGIC = b"\x89MCAP0\r\n"


def _has_footer(f: BinaryIO) -> bool:
    """A finished file ends with the magic after its footer (a killed one does not)."""
    f.seek(0, 2)
    size = f.tell()
    if size < 2 * len(MAGIC):
        f.seek(0)
        return False
    f.seek(-len(MAGIC), 2)
    tail = f.read(len(MAGIC))
    f.seek(0)
    return tail == MAGIC


def _stream(f: BinaryIO) -> Iterator[Read]:
    """Every message in file order, tolerating a truncated tail (a killed writer)."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}

    def visit(record: Any) -> Iterator[Read]:
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record
        elif isinstance(record, Message) and record.channel_id in channels:
            channel = channels[record.channel_id]
            yield Read(schemas.get(channel.schema_id), channel, record)
        elif isinstance(record, Chunk):
            for inner in breakup_chunk(record, validate_crc=True):
                yield from visit(inner)

    try:
        for record in StreamReader(f, skip_magic=False).records:
            yield from visit(record)
    except (McapError, ValueError, EOFError, KeyError, IndexError):
        return  # the end of what was written: a record cut short


def read_messages(path: Path) -> Iterator[Read]:
    """Every message of a recording in log-time order (file order for an unfinished file)."""
    with open(path, "rb") as f:
        if _has_footer(f):
            for schema, channel, message in make_reader(f).iter_messages(log_time_order=True):
                yield Read(schema, channel, message)
        else:
            yield from _stream(f)


def complete(path: Path) -> bool:
    with open(path, "rb") as f:
        return _has_footer(f)


def _summary_info(path: Path) -> dict[str, Any] | None:
    """From a finished file's summary: no message is read but the markers."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        if summary is None or summary.statistics is None:
            return None
        stats = summary.statistics
        channels = [
            {"topic": c.topic, "schema": summary.schemas[c.schema_id].name
             if c.schema_id in summary.schemas else "", "encoding": c.message_encoding,
             "messages": stats.channel_message_counts.get(cid, 0)}
            for cid, c in summary.channels.items()
        ]  # fmt: skip
        markers = [{"t_unix_ns": m.log_time, **json.loads(m.data)}
                   for _, _, m in reader.iter_messages(topics=["/markers"])]  # fmt: skip
    start, end = stats.message_start_time, stats.message_end_time
    return _info(path, True, stats.message_count, start, end, channels, markers)


def _info(
    path: Path,
    done: bool,
    total: int,
    start: int | None,
    end: int | None,
    channels: list[dict[str, Any]],
    markers: list[dict[str, Any]],
) -> dict[str, Any]:
    return {
        "file": path.name,
        "bytes": path.stat().st_size,
        "complete": done,
        "messages": total,
        "start_unix_ns": start,
        "end_unix_ns": end,
        "duration_s": (end - start) / 1e9 if start is not None and end is not None else 0.0,
        "channels": sorted(channels, key=lambda c: str(c["topic"])),
        "markers": markers,
    }


def info(path: Path) -> dict[str, Any]:
    """Channels (topic, schema, encoding, message count), total messages, start, end,
    duration, whether the file was finished, its size and the markers in it."""
    if complete(path):
        got = _summary_info(path)
        if got is not None:
            return got
    counts: dict[str, dict[str, Any]] = {}
    start: int | None = None
    end: int | None = None
    total = 0
    markers: list[dict[str, Any]] = []
    for r in read_messages(path):
        topic = r.channel.topic
        entry = counts.setdefault(topic, {
            "topic": topic, "schema": r.schema.name if r.schema else "",
            "encoding": r.channel.message_encoding, "messages": 0})  # fmt: skip
        entry["messages"] += 1
        total += 1
        t = r.message.log_time
        start = t if start is None else min(start, t)
        end = t if end is None else max(end, t)
        if topic == "/markers":
            markers.append({"t_unix_ns": t, **json.loads(r.message.data)})
    return _info(path, False, total, start, end, list(counts.values()), markers)


def format_info(got: dict[str, Any]) -> str:
    """``rigconsole record info``'s text: one line per channel."""
    state = "finished" if got["complete"] else "not finished (read up to its last chunk)"
    lines = [
        f"{got['file']}: {got['bytes']} bytes, {state}",
        f"duration {got['duration_s']:.3f} s, {got['messages']} messages",
        f"{'topic':<24} {'schema':<30} {'encoding':<9} messages",
    ]
    for c in got["channels"]:
        lines.append(f"{c['topic']:<24} {c['schema']:<30} {c['encoding']:<9} {c['messages']}")
    for m in got["markers"]:
        lines.append(f"marker at {m['t_unix_ns'] / 1e9:.3f}: {m.get('label', '')}")
    return "\n".join(lines)
