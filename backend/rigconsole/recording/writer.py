"""MCAP files that rotate by size and age, flush their chunk in progress on a period (so a
process killed with -9 leaves a file readable up to its last written chunk), and keep to a
retention budget (count, total size, age; the oldest go first). Single-threaded: the
recorder's writer thread is its only caller."""

from __future__ import annotations

import io
import logging
import time
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path

from mcap.writer import CompressionType, Writer

from rigconsole.recorder_config import RecorderConfig
from rigconsole.recording.channels import BY_TOPIC, Channel

log = logging.getLogger(__name__)
SUFFIX = ".mcap"
LIBRARY = "rigconsole"

NewFile = Callable[["RotatingMcap"], None]


def recording_files(directory: Path) -> list[Path]:
    """The recordings in ``directory``, oldest first (names sort by their start time)."""
    if not directory.is_dir():
        return []
    return sorted(p for p in directory.iterdir() if p.suffix == SUFFIX and p.is_file())


def prune(
    directory: Path, cfg: RecorderConfig, now_unix_s: float, keep: Path | None = None
) -> list[Path]:
    """Delete the oldest recordings beyond ``max_files``, ``max_total_bytes`` or older than
    ``max_age_s`` (never ``keep``, the file being written). Returns what was deleted."""
    files = [p for p in recording_files(directory) if p != keep]
    sizes = {p: p.stat().st_size for p in files}
    total = sum(sizes.values()) + (keep.stat().st_size if keep and keep.exists() else 0)
    count = len(files) + (1 if keep else 0)
    deleted = []
    for p in files:  # oldest first
        too_old = now_unix_s - p.stat().st_mtime > cfg.max_age_s
        if count > cfg.max_files or total > cfg.max_total_bytes or too_old:
            p.unlink(missing_ok=True)
            deleted.append(p)
            count -= 1
            total -= sizes[p]
    return deleted


class RotatingMcap:
    def __init__(
        self,
        directory: Path,
        cfg: RecorderConfig,
        *,
        clock: Callable[[], float] = time.monotonic,
        wall: Callable[[], float] = time.time,
        on_new_file: NewFile | None = None,
    ) -> None:
        self.directory = directory
        self.cfg = cfg
        self.clock = clock
        self.wall = wall
        self.on_new_file = on_new_file
        self.path: Path | None = None
        self._writer: Writer | None = None
        self._raw: io.BufferedWriter | None = None
        self._channels: dict[str, int] = {}
        self._opened_s = 0.0
        self._flushed_s = 0.0
        self._serial = 0
        self.files_written = 0
        self.messages = 0

    # ---- files -----------------------------------------------------------------------------
    def _open(self) -> Writer:
        self.directory.mkdir(parents=True, exist_ok=True)
        stamp = datetime.fromtimestamp(self.wall(), UTC).strftime("%Y%m%d-%H%M%S")
        self._serial += 1
        path = self.directory / f"rec-{stamp}-{self._serial:03d}{SUFFIX}"
        while path.exists():
            self._serial += 1
            path = self.directory / f"rec-{stamp}-{self._serial:03d}{SUFFIX}"
        # buffered; Writer.flush() (every flush_interval_s) writes the chunk and the buffer out
        raw = self._raw = open(path, "wb")  # noqa: SIM115 (closed in close())
        writer = Writer(raw, chunk_size=self.cfg.chunk_bytes, compression=CompressionType.ZSTD)
        writer.start(profile="", library=LIBRARY)
        self._writer, self.path, self._channels = writer, path, {}
        self._opened_s = self._flushed_s = self.clock()
        self.files_written += 1
        prune(self.directory, self.cfg, self.wall(), keep=path)
        if self.on_new_file is not None:
            self.on_new_file(self)
        return writer

    def close(self) -> None:
        """Finish the file (summary and footer): ``rigconsole record info`` reads it at once."""
        if self._writer is not None:
            try:
                self._writer.finish()  # type: ignore[no-untyped-call]
            finally:
                if self._raw is not None:
                    self._raw.close()
                self._writer = self._raw = None

    @property
    def open(self) -> bool:
        return self._writer is not None

    def size_bytes(self) -> int:
        raw = self._raw  # the writer thread may close the file meanwhile (status from the API)
        if raw is None:
            return 0
        try:
            return raw.tell()
        except (OSError, ValueError):  # closed under us: no file now
            return 0

    # ---- messages --------------------------------------------------------------------------
    def _channel_id(self, writer: Writer, channel: Channel) -> int:
        got = self._channels.get(channel.topic)
        if got is None:
            schema = writer.register_schema(
                channel.schema_name, channel.schema_encoding, channel.schema_data
            )
            got = writer.register_channel(channel.topic, channel.message_encoding, schema)
            self._channels[channel.topic] = got
        return got

    def write(self, topic: str, log_time_ns: int, data: bytes) -> None:
        writer = self._writer or self._open()
        cid = self._channel_id(writer, BY_TOPIC[topic])
        writer.add_message(cid, log_time_ns, data, log_time_ns)
        self.messages += 1

    def attach(self, name: str, media_type: str, data: bytes, metadata: dict[str, str]) -> None:
        writer = self._writer or self._open()
        t_ns = int(self.wall() * 1e9)
        writer.add_attachment(t_ns, t_ns, name, media_type, data)
        writer.add_metadata("rigconsole", metadata)

    def tick(self) -> bool:
        """Flush the chunk in progress if it is ``flush_interval_s`` old; rotate past the size
        or age limit. True when a new file must start (the next write opens it)."""
        if self._writer is None:
            return False
        now = self.clock()
        if now - self._flushed_s >= self.cfg.flush_interval_s:
            self._writer.flush()  # type: ignore[no-untyped-call]
            self._flushed_s = now
            if self.size_bytes() >= self.cfg.max_file_bytes:
                self.close()
                return True
        if now - self._opened_s >= self.cfg.max_file_s:
            self.close()
            return True
        return False
