"""The control core's process: its entry point and the channel to the web process.

The channel is a ``multiprocessing`` pipe plus a shared-memory seqlock:

- web -> core, on the pipe: ``("req", id, method, kwargs)`` requests, ``("hb",)`` heartbeats;
- core -> web, on the pipe: ``("hello", shm_name, pid, scheduling)`` once, ``("rep", id, ok,
  payload, tick)`` replies (``tick``: the first tick whose published state shows the effect),
  ``("evt", kind, message, data, role)`` events;
- core -> web, in shared memory: the newest :class:`~rigconsole.core.state.CoreState`, written
  by the servo thread after every tick (newest wins; readers never block it).

Only the core's reader and writer threads touch the pipe; the servo thread touches only the
seqlock and a bounded queue, so a frozen or dead web process can never stall a tick. When the
pipe closes (the web process died) the core stops the arm and exits.
"""

from __future__ import annotations

import contextlib
import logging
import os
import queue
import threading
from concurrent.futures import ThreadPoolExecutor
from multiprocessing.connection import Connection
from typing import Any

from rigconsole.clock import MonotonicClock, ScaledClock
from rigconsole.config import ConsoleConfig
from rigconsole.core.registry import build_devices
from rigconsole.core.seqlock import SeqlockWriter
from rigconsole.core.service import CoreService
from rigconsole.core.state import CoreState
from rigconsole.errors import BadRequest, Conflict, Refused
from rigconsole.hardware.errors import DeviceError

log = logging.getLogger(__name__)

SNAPSHOT_BYTES = 1 << 16
OUTBOX_SIZE = 2000
# answered on the reader thread at once; the rest (serial I/O) on the device workers
FAST = frozenset({"heartbeat", "velocity", "stop", "set_mode", "set_speed_level",
                  "set_override", "begin_scan", "end_scan", "execute", "initialize", "home",
                  "sim", "set_map"})  # fmt: skip


def error_payload(exc: BaseException) -> tuple[Any, ...]:
    """A typed error as plain data (rebuilt by core/client.py)."""
    if isinstance(exc, Refused):
        return ("refused", exc.code, str(exc))
    if isinstance(exc, BadRequest):
        return ("bad_request", str(exc), exc.field)
    if isinstance(exc, DeviceError):
        fault = getattr(exc, "fault", None)  # hardware.errors.ArmFault
        return ("device", exc.device, str(exc).removeprefix(f"{exc.device}: "), fault)
    if isinstance(exc, Conflict):
        return ("conflict", str(exc))
    return ("error", f"{type(exc).__name__}: {exc}")


def raise_priority() -> str:
    """Ask the OS for more CPU than the web process gets; report what was granted."""
    granted = []
    try:
        os.setpriority(os.PRIO_PROCESS, 0, -10)
        granted.append("nice -10")
    except OSError:
        granted.append(f"nice {os.getpriority(os.PRIO_PROCESS, 0)}")
    return ", ".join(granted)


def servo_thread_priority() -> str:
    """Run in the servo thread: real-time FIFO scheduling where the OS allows it."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
        return "servo thread SCHED_FIFO 10"
    except (OSError, AttributeError) as exc:
        return f"servo thread SCHED_OTHER ({exc.__class__.__name__})"


def core_main(cfg: ConsoleConfig, conn: Connection) -> None:
    """The core process's entry point (started by core/client.py)."""
    logging.basicConfig(level=logging.INFO, format="core %(levelname)s %(name)s: %(message)s")
    scheduling = raise_priority()
    outbox: queue.Queue[tuple[Any, ...]] = queue.Queue(maxsize=OUTBOX_SIZE)

    def post(msg: tuple[Any, ...]) -> None:
        with contextlib.suppress(queue.Full):  # the web side is gone or frozen: drop
            outbox.put_nowait(msg)

    writer = SeqlockWriter(SNAPSHOT_BYTES)

    def publish(state: CoreState) -> None:
        writer.write(state.encode())

    # always a ScaledClock: a scenario may change the time scale while it runs
    sim_clock = ScaledClock(cfg.sim.time_scale)
    devices = build_devices(cfg, sim_clock)
    core = CoreService(
        cfg,
        devices,
        MonotonicClock(),
        post_event=lambda kind, msg, data, role: post(("evt", kind, msg, data, role)),
        publish=publish,
        scheduling=scheduling,
    )

    def setup_servo_thread() -> None:
        core.scheduling = f"{scheduling}, {servo_thread_priority()}"

    core.loop.thread_setup = setup_servo_thread
    conn.send(("hello", writer.name, os.getpid(), scheduling))
    done = threading.Event()
    sender = threading.Thread(target=_send_loop, args=(conn, outbox, done), daemon=True)
    sender.start()
    core.start()
    workers = ThreadPoolExecutor(max_workers=4, thread_name_prefix="core-device")
    try:
        _serve(core, conn, post, workers)
    finally:
        core.loop.command_stop("core_exit")
        done.set()
        workers.shutdown(wait=False, cancel_futures=True)
        core.close()
        writer.close()


def _serve(core: CoreService, conn: Connection, post: Any, workers: ThreadPoolExecutor) -> None:
    def run(req_id: int, method: str, kwargs: dict[str, Any]) -> None:
        try:
            result = core.handle(method, kwargs)
            # the first tick whose published state shows the effect
            post(("rep", req_id, True, result, core.loop.snapshot().tick + 1))
        except Exception as exc:
            post(("rep", req_id, False, error_payload(exc), 0))

    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            log.warning("the web process is gone: stopping the arm")
            return
        if msg[0] == "hb":
            core.heartbeat()
        elif msg[0] == "close":
            return
        elif msg[0] == "req":
            _, req_id, method, kwargs = msg
            if method in FAST:
                run(req_id, method, kwargs)
            else:
                workers.submit(run, req_id, method, kwargs)


def _send_loop(
    conn: Connection, outbox: queue.Queue[tuple[Any, ...]], done: threading.Event
) -> None:
    while not done.is_set():
        try:
            msg = outbox.get(timeout=0.2)
        except queue.Empty:
            continue
        try:
            conn.send(msg)
        except (OSError, ValueError):
            return
