"""A userspace network impairment proxy on 127.0.0.1 (this kernel has no netem): delay,
jitter and loss for a TCP service (the teleop WebSocket) and for UDP (media, or in front of
coturn), on its own asyncio loop in a daemon thread.

* **Delay and jitter**: each chunk (TCP) or datagram (UDP) leaves ``delay_ms`` plus a uniform
  draw in ``[-jitter_ms, +jitter_ms]`` after it arrived, per direction (RTT = 2 x delay_ms).
* **Loss**: UDP datagrams are dropped with probability ``loss``. TCP cannot lose bytes; a lost
  segment shows as a retransmission, so a chunk is held ``retransmit_ms`` longer (Linux's
  minimum RTO is 200 ms) and, as in TCP, everything behind it waits (order is kept).
* **Link down**: :meth:`TcpImpairProxy.down` cuts every connection and refuses new ones for a
  while, as a dropped link looks to both ends after their timeouts.

Seeded: the same seed gives the same draws. ``delivered_s``: when the last chunk towards the
server left the proxy (``time.perf_counter``), i.e. when the server last *received* a command.
"""

from __future__ import annotations

import asyncio
import random
import threading
import time
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Impairment:
    delay_ms: float = 75.0  # one way: 150 ms RTT
    jitter_ms: float = 30.0
    loss: float = 0.02
    retransmit_ms: float = 200.0
    seed: int = 14

    def draw_ms(self, rng: random.Random) -> float:
        return max(0.0, self.delay_ms + rng.uniform(-self.jitter_ms, self.jitter_ms))


class _LoopThread:
    def __init__(self, name: str) -> None:
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self.loop.run_forever, name=name, daemon=True)
        self.thread.start()

    def call(self, coro: Any, timeout_s: float = 10.0) -> Any:
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(timeout_s)

    def stop(self) -> None:
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(timeout=5)


class TcpImpairProxy:
    """127.0.0.1:port -> 127.0.0.1:upstream_port, impaired both ways."""

    def __init__(self, upstream_port: int, impairment: Impairment) -> None:
        self.upstream_port = upstream_port
        self.imp = impairment
        self.rng = random.Random(impairment.seed)
        self.delivered_s = 0.0  # last chunk towards the server
        self.up_until_s = 0.0  # refusing connections until (perf_counter)
        self._writers: set[asyncio.StreamWriter] = set()
        self._lt = _LoopThread("impair-tcp")
        self._server = self._lt.call(asyncio.start_server(self._accept, "127.0.0.1", 0))
        self.port = int(self._server.sockets[0].getsockname()[1])

    def down(self, seconds: float) -> None:
        """Cut every connection now and refuse new ones for ``seconds``."""
        self.up_until_s = time.perf_counter() + seconds

        async def cut() -> None:
            for w in list(self._writers):
                w.transport.abort()

        self._lt.call(cut())

    def close(self) -> None:
        self.down(0)
        self._server.close()
        self._lt.stop()

    async def _accept(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        if time.perf_counter() < self.up_until_s:
            writer.transport.abort()
            return
        try:
            up_r, up_w = await asyncio.open_connection("127.0.0.1", self.upstream_port)
        except OSError:
            writer.transport.abort()
            return
        self._writers |= {writer, up_w}
        await asyncio.gather(
            self._pump(reader, up_w, towards_server=True),
            self._pump(up_r, writer, towards_server=False),
            return_exceptions=True,
        )
        for w in (writer, up_w):
            self._writers.discard(w)
            w.transport.abort()

    async def _pump(
        self, src: asyncio.StreamReader, dst: asyncio.StreamWriter, *, towards_server: bool
    ) -> None:
        queue: asyncio.Queue[tuple[float, bytes]] = asyncio.Queue()
        sender = asyncio.ensure_future(self._send(queue, dst, towards_server))
        last_due = 0.0
        try:
            while data := await src.read(65536):
                hold_ms = self.imp.draw_ms(self.rng)
                if self.rng.random() < self.imp.loss:
                    hold_ms += self.imp.retransmit_ms
                last_due = max(last_due, time.perf_counter() + hold_ms / 1000)  # in order
                queue.put_nowait((last_due, data))
        finally:
            queue.put_nowait((0.0, b""))
            await sender
            dst.transport.abort()

    async def _send(
        self, queue: asyncio.Queue[tuple[float, bytes]], dst: asyncio.StreamWriter, up: bool
    ) -> None:
        while True:
            due, data = await queue.get()
            if not data:
                return
            await asyncio.sleep(max(0.0, due - time.perf_counter()))
            if dst.transport.is_closing():
                return
            dst.write(data)
            if up:
                self.delivered_s = time.perf_counter()


class _UdpSide(asyncio.DatagramProtocol):
    def __init__(self, on_datagram: Any) -> None:
        self.on_datagram = on_datagram
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.on_datagram(data, addr)


class UdpImpairProxy:
    """127.0.0.1:port -> 127.0.0.1:upstream_port for UDP (one upstream socket per client, as
    a NAT does), delay/jitter/loss per datagram both ways (jitter may reorder, as on a real
    network). Put it in front of coturn and give the clients the proxy's port."""

    def __init__(self, upstream_port: int, impairment: Impairment) -> None:
        self.upstream = ("127.0.0.1", upstream_port)
        self.imp = impairment
        self.rng = random.Random(impairment.seed)
        self.forwarded = self.dropped = 0
        self._clients: dict[tuple[str, int], _UdpSide] = {}
        self._tasks: set[asyncio.Future[None]] = set()
        self._lt = _LoopThread("impair-udp")
        self._front: _UdpSide = self._lt.call(self._open(self._from_client, ("127.0.0.1", 0)))
        assert self._front.transport is not None
        self.port = int(self._front.transport.get_extra_info("sockname")[1])

    async def _open(self, handler: Any, local: tuple[str, int]) -> _UdpSide:
        loop = asyncio.get_running_loop()
        _, proto = await loop.create_datagram_endpoint(lambda: _UdpSide(handler), local_addr=local)
        return proto

    def _later(self, side: _UdpSide, data: bytes, addr: tuple[str, int]) -> None:
        if self.rng.random() < self.imp.loss:
            self.dropped += 1
            return
        self.forwarded += 1
        delay_s = self.imp.draw_ms(self.rng) / 1000
        loop = asyncio.get_running_loop()
        loop.call_later(delay_s, self._send_now, side, data, addr)

    @staticmethod
    def _send_now(side: _UdpSide, data: bytes, addr: tuple[str, int]) -> None:
        if side.transport is not None and not side.transport.is_closing():
            side.transport.sendto(data, addr)

    def _from_client(self, data: bytes, addr: tuple[str, int]) -> None:
        side = self._clients.get(addr)
        if side is None:
            task = asyncio.ensure_future(self._new_client(addr, data))
            self._tasks.add(task)
            task.add_done_callback(self._tasks.discard)
            return
        self._later(side, data, self.upstream)

    async def _new_client(self, addr: tuple[str, int], first: bytes) -> None:
        if addr not in self._clients:

            def back(data: bytes, _src: tuple[str, int]) -> None:
                self._later(self._front, data, addr)

            self._clients[addr] = await self._open(back, ("127.0.0.1", 0))
        self._later(self._clients[addr], first, self.upstream)

    def close(self) -> None:
        async def shut() -> None:
            for side in [self._front, *self._clients.values()]:
                if side.transport is not None:
                    side.transport.close()

        self._lt.call(shut())
        self._lt.stop()
