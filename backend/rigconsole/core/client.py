"""The web process's side of the control core: starts and supervises the core process, reads
its newest state from shared memory, sends it requests and heartbeats, and turns its replies
back into the typed errors the API maps (core/process.py describes the channel).

If the core dies, every pending and new request fails with :class:`CoreUnavailable` (503) and
the state says why; the supervisor starts a new core after ``restart_delay_s``. A new core
starts with the arm stopped and not initialized: the operator initializes again.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import multiprocessing
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from concurrent.futures import TimeoutError as FutureTimeout
from typing import Any

from rigconsole.config import ConsoleConfig
from rigconsole.core.seqlock import SeqlockReader
from rigconsole.core.state import CoreState
from rigconsole.errors import BadRequest, Conflict, CoreUnavailable, Refused
from rigconsole.hardware.errors import ArmFault, DeviceError

log = logging.getLogger(__name__)

EventSink = Callable[[str, str, dict[str, Any], str], None]  # kind, message, data, role
_PRELOAD = ["rigconsole.core.process"]
_STARTUP_TIMEOUT_S = 120.0


def rebuild_error(payload: tuple[Any, ...]) -> Exception:
    kind = payload[0]
    if kind == "refused":
        return Refused(payload[1], payload[2])
    if kind == "bad_request":
        return BadRequest(payload[1], field=payload[2])
    if kind == "device":
        if len(payload) > 3 and payload[3]:  # a latched arm fault keeps its type
            return ArmFault(payload[3], payload[2].removeprefix(f"{payload[3]}: "))
        return DeviceError(payload[1], payload[2])
    if kind == "conflict":
        return Conflict(payload[1])
    return CoreUnavailable(f"the control core failed: {payload[1]}")


class _Link:
    """One running core process and its channel."""

    def __init__(self, cfg: ConsoleConfig) -> None:
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(_PRELOAD)
        self.conn, child = ctx.Pipe(duplex=True)
        from rigconsole.core.process import core_main  # the child's entry point

        self.process = ctx.Process(target=core_main, args=(cfg, child), name="rigconsole-core",
                                   daemon=True)  # fmt: skip
        self.process.start()
        child.close()
        if not self.conn.poll(_STARTUP_TIMEOUT_S):
            self.process.kill()
            raise CoreUnavailable("the control core did not start")
        hello = self.conn.recv()
        self.pid: int = hello[2]
        self.scheduling: str = hello[3]
        self.shm_name: str = hello[1]
        self.reader = SeqlockReader(hello[1])
        self.send_lock = threading.Lock()

    def send(self, msg: tuple[Any, ...]) -> None:
        with self.send_lock:
            self.conn.send(msg)

    def close(self) -> None:
        with contextlib.suppress(OSError, ValueError):  # the core may be gone already
            self.send(("close",))
        self.process.join(timeout=5.0)
        if self.process.is_alive():
            self.process.kill()
            self.process.join(timeout=2.0)
        self.conn.close()
        self.reader.close()


class CoreClient:
    def __init__(
        self,
        cfg: ConsoleConfig,
        on_event: EventSink,
        *,
        restart_delay_s: float = 1.0,
        request_timeout_s: float = 5.0,
    ) -> None:
        self.cfg = cfg
        self.on_event = on_event
        self.restart_delay_s = restart_delay_s
        self.request_timeout_s = request_timeout_s
        self._link: _Link | None = None
        self._ids = itertools.count(1)
        self._pending: dict[int, Future[Any]] = {}
        self._lock = threading.Lock()
        self._closing = threading.Event()
        self._last: CoreState | None = None
        self._last_seq = -1
        self.down_reason: str | None = "starting"
        self.restarts = 0
        self.on_restart: list[Callable[[], object]] = []  # after a new core is up
        self._supervisor: threading.Thread | None = None

    # ---- lifecycle -----------------------------------------------------------------------
    def start(self) -> None:
        """Start the core and wait until it publishes its first state."""
        self._connect()
        self._supervisor = threading.Thread(target=self._supervise, name="core-supervisor",
                                            daemon=True)  # fmt: skip
        self._supervisor.start()
        threading.Thread(target=self._heartbeat, name="core-heartbeat", daemon=True).start()

    def _connect(self) -> None:
        link = _Link(self.cfg)
        deadline = time.monotonic() + _STARTUP_TIMEOUT_S
        while link.reader.read() is None:
            if time.monotonic() > deadline or not link.process.is_alive():
                link.close()
                raise CoreUnavailable("the control core published no state")
            time.sleep(0.01)
        self._link = link
        self.down_reason = None
        threading.Thread(target=self._receive, args=(link,), name="core-receiver",
                         daemon=True).start()  # fmt: skip

    def close(self) -> None:
        self._closing.set()
        link, self._link = self._link, None
        if link is not None:
            link.close()
        self._fail_pending("the console is shutting down")

    @property
    def pid(self) -> int | None:
        link = self._link
        return link.pid if link is not None else None

    @property
    def shm_name(self) -> str | None:
        """The core's state segment (core/seqlock.py), readable by any local process."""
        link = self._link
        return link.shm_name if link is not None else None

    @property
    def scheduling(self) -> str:
        link = self._link
        return link.scheduling if link is not None else "none"

    # ---- supervision ---------------------------------------------------------------------
    def _supervise(self) -> None:
        while not self._closing.wait(0.1):
            link = self._link
            if link is None or link.process.is_alive():
                continue
            code = link.process.exitcode
            self._down(link, f"the control core exited (code {code})")
            if self._closing.wait(self.restart_delay_s):
                return
            try:
                self._connect()
                self.restarts += 1
                self.on_event("core_restarted", "control core restarted: initialize the arm",
                              {"restarts": self.restarts}, "")  # fmt: skip
                for hook in self.on_restart:
                    try:
                        hook()
                    except Exception:  # a hook failing must not stop the supervisor
                        log.exception("core restart hook failed")
            except CoreUnavailable as exc:
                self.down_reason = str(exc)

    def _down(self, link: _Link, reason: str) -> None:
        if self._link is link:
            self._link = None
        self.down_reason = reason
        log.error("%s", reason)
        self.on_event("core_down", reason, {"pid": link.pid}, "")
        self._fail_pending(reason)
        link.reader.close()

    def _fail_pending(self, reason: str) -> None:
        with self._lock:
            pending, self._pending = self._pending, {}
        for fut in pending.values():
            if not fut.done():
                fut.set_exception(CoreUnavailable(reason))

    def _heartbeat(self) -> None:
        period = self.cfg.servo.heartbeat_period_s
        while not self._closing.wait(period):
            link = self._link
            if link is None:
                continue
            try:
                link.send(("hb",))
            except (OSError, ValueError):
                continue

    def _receive(self, link: _Link) -> None:
        while True:
            try:
                msg = link.conn.recv()
            except (EOFError, OSError):
                return
            if msg[0] == "rep":
                _, req_id, ok, payload, tick = msg
                with self._lock:
                    fut = self._pending.pop(req_id, None)
                if fut is not None and not fut.done():
                    if ok:
                        fut.set_result((payload, tick))
                    else:
                        fut.set_exception(rebuild_error(payload))
            elif msg[0] == "evt":
                _, kind, text, data, role = msg
                self.on_event(kind, text, data, role)

    # ---- state ---------------------------------------------------------------------------
    def state(self) -> CoreState:
        """The newest state the core published (the last one seen, if the core is down)."""
        link = self._link
        if link is not None and link.reader.sequence() != self._last_seq:  # else: held already
            got = link.reader.read()
            if got is not None and got[0] != self._last_seq:
                self._last_seq = got[0]
                self._last = CoreState.decode(got[1])
        if self._last is None:
            raise CoreUnavailable(self.down_reason or "the control core has published nothing")
        return self._last

    @property
    def up(self) -> bool:
        return self._link is not None

    # ---- requests ------------------------------------------------------------------------
    def call(
        self,
        method: str,
        *,
        reply_timeout_s: float | None = None,
        sync_state: bool = False,
        **kwargs: Any,
    ) -> Any:
        """Ask the core and wait for its answer; typed errors come back as raised. With
        ``sync_state`` also wait (a tick at most) until the published state shows the effect,
        so a caller that reads the state next sees what it just changed."""
        link = self._link
        if link is None:
            raise CoreUnavailable(self.down_reason or "the control core is not running")
        req_id = next(self._ids)
        fut: Future[Any] = Future()
        with self._lock:
            self._pending[req_id] = fut
        try:
            link.send(("req", req_id, method, kwargs))
        except (OSError, ValueError) as exc:
            with self._lock:
                self._pending.pop(req_id, None)
            raise CoreUnavailable(f"the control core is not reachable: {exc}") from None
        try:
            result, tick = fut.result(timeout=reply_timeout_s or self.request_timeout_s)
        except FutureTimeout:
            with self._lock:
                self._pending.pop(req_id, None)
            raise CoreUnavailable(f"the control core did not answer {method!r}") from None
        if sync_state:
            self._await_tick(int(tick))
        return result

    def _await_tick(self, tick: int, timeout_s: float = 0.1) -> None:
        deadline = time.monotonic() + timeout_s
        while self.up and self.state().loop.tick < tick and time.monotonic() < deadline:
            time.sleep(0.001)
