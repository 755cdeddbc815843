"""A newest-wins snapshot in shared memory, guarded by a sequence lock.

One writer (the core's servo thread) and any number of readers (the web process). The writer
never waits: it bumps the sequence to odd, writes the payload, bumps it to even. A reader copies
the payload between two reads of the sequence and retries if the sequence changed or was odd,
so it never sees a torn snapshot and never blocks the writer. Layout: ``seq`` (u64), ``length``
(u32), the payload's CRC-32 (u32), then the payload. The writer stores length and CRC before the
even sequence; the reader loads the sequence first and accepts a copy only if the sequence is
unchanged and the CRC matches, so a torn copy is never accepted whatever the CPU's memory order.
"""

from __future__ import annotations

import struct
import time
import zlib
from multiprocessing import shared_memory

_HEADER = struct.Struct("<QII")  # seq, length, crc32 of the payload
_SEQ = struct.Struct("<Q")
_BODY = struct.Struct("<II")


class SnapshotTooLarge(ValueError):
    pass


def _buffer(shm: shared_memory.SharedMemory) -> memoryview:
    buf = shm.buf
    if buf is None:
        raise RuntimeError("the shared memory segment is closed")
    return buf


class SeqlockWriter:
    def __init__(self, size_bytes: int) -> None:
        self._shm = shared_memory.SharedMemory(create=True, size=size_bytes + _HEADER.size)
        self._seq = 0
        self.capacity = size_bytes
        self._buf = _buffer(self._shm)
        _HEADER.pack_into(self._buf, 0, 0, 0, 0)

    @property
    def name(self) -> str:
        return self._shm.name

    def write(self, payload: bytes) -> None:
        n = len(payload)
        if n > self.capacity:
            raise SnapshotTooLarge(f"snapshot of {n} bytes exceeds {self.capacity}")
        buf = self._buf
        self._seq += 1  # odd: writing
        _SEQ.pack_into(buf, 0, self._seq)
        buf[_HEADER.size : _HEADER.size + n] = payload
        _BODY.pack_into(buf, 8, n, zlib.crc32(payload))  # before the sequence that publishes
        self._seq += 1  # even: consistent
        _SEQ.pack_into(buf, 0, self._seq)

    def close(self) -> None:
        self._buf.release()
        self._shm.close()
        self._shm.unlink()


class SeqlockReader:
    def __init__(self, name: str) -> None:
        # the writer owns (and unlinks) the segment; both processes share one resource
        # tracker, which removes it if the core is killed before it could
        self._shm = shared_memory.SharedMemory(name=name)
        self._capacity = self._shm.size - _HEADER.size
        self._buf = _buffer(self._shm)

    def sequence(self) -> int:
        """The current sequence (odd while the writer writes): a reader that already holds
        this snapshot need not copy it again."""
        seq: int = _SEQ.unpack_from(self._buf, 0)[0]
        return seq

    def read(self, *, retries: int = 200) -> tuple[int, bytes] | None:
        """(sequence, payload) of the newest complete snapshot; None before the first one."""
        buf = self._buf
        for attempt in range(retries):
            seq = _SEQ.unpack_from(buf, 0)[0]  # the sequence first, then the length
            if seq == 0:
                return None
            if seq % 2 == 0:
                n, crc = _BODY.unpack_from(buf, 8)
                payload = bytes(buf[_HEADER.size : _HEADER.size + min(n, self._capacity)])
                same = _SEQ.unpack_from(buf, 0)[0] == seq
                if same and zlib.crc32(payload) == crc:
                    return seq, payload
            if attempt > 20:
                time.sleep(0.0001)
        return None

    def close(self) -> None:
        self._buf.release()
        self._shm.close()
