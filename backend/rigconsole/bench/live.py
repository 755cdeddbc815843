"""The console on loopback, in this process: for benchmarks and tests that need a real server."""

from __future__ import annotations

import contextlib
import logging
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import uvicorn

from rigconsole.app import create_app
from rigconsole.settings import Settings


def free_port() -> int:
    """A free TCP port on 127.0.0.1 (there is a small race until it is bound again)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def live_server(
    settings: Settings,
    *,
    timeout_s: float = 180.0,
    log_file: Path | None = None,
    tls: tuple[Path, Path] | None = None,
    url_host: str = "127.0.0.1",
) -> Iterator[tuple[str, Any]]:
    """Run the console with uvicorn on 127.0.0.1 in a thread; yields (base_url, app).

    ``settings.port`` 0 picks a free port. ``tls`` (certfile, keyfile): serve HTTPS; the URL
    then starts ``https://``. ``url_host``: the host name in the yielded URL (a browser that maps
    it to 127.0.0.1 reaches a "remote" origin). ``log_file``: also write uvicorn's access and
    server logs and the console's own log, at INFO, to this file (tests read it)."""
    port = settings.port or free_port()
    app = create_app(settings.model_copy(update={"port": port}))
    level = "info" if log_file is not None else "warning"
    ssl = {"ssl_certfile": str(tls[0]), "ssl_keyfile": str(tls[1])} if tls else {}
    server = uvicorn.Server(
        uvicorn.Config(app, host="127.0.0.1", port=port, log_level=level, **ssl)  # type: ignore[arg-type]
    )
    with _logging_to(log_file):
        thread = threading.Thread(target=server.run, name="live-console", daemon=True)
        thread.start()
        deadline = time.monotonic() + timeout_s
        while not server.started:
            if time.monotonic() > deadline or not thread.is_alive():
                raise RuntimeError("console server did not start")
            time.sleep(0.05)
        try:
            yield f"{'https' if tls else 'http'}://{url_host}:{port}", app
        finally:
            server.should_exit = True
            thread.join(timeout=15)


LOGGERS = ("uvicorn.access", "uvicorn.error", "rigconsole")


@contextlib.contextmanager
def _logging_to(path: Path | None) -> Iterator[None]:
    if path is None:
        yield
        return
    handler = logging.FileHandler(path, encoding="utf-8")
    handler.setFormatter(logging.Formatter("%(asctime)s %(name)s %(levelname)s %(message)s"))
    console = logging.getLogger("rigconsole")
    old_level = console.level
    console.setLevel(logging.INFO)
    for name in LOGGERS:
        logging.getLogger(name).addHandler(handler)
    try:
        yield
    finally:
        for name in LOGGERS:
            logging.getLogger(name).removeHandler(handler)
        console.setLevel(old_level)
        handler.close()
