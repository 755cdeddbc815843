"""The console as ``rigconsole serve`` in a subprocess, driven only from the outside (HTTP, WS,
WebRTC on 127.0.0.1), for the load and soak benches.

The server runs from whatever code its command and ``PYTHONPATH`` pick (``--server-cmd``,
``--cwd``, ``--server-pythonpath``), so one bench file measures an old checkout and a new one
alike. It runs in its own session (process group): ``stop()`` ends the whole tree it started,
TERM first, then KILL.
"""

from __future__ import annotations

import contextlib
import os
import shlex
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx

from rigconsole.bench import proctree
from rigconsole.bench.live import free_port

OPERATOR = "bench-operator-token-0123456789"
SUPERVISOR = "bench-supervisor-token-0123456789"
# homing takes the arm's 20 s in real time; a faster sim clock would distort the servo figures
# (the simulated devices integrate on it), so the bench layers a short homing time instead
FAST_HOMING_TOML = "[arm]\nhoming_time_s = 1.0\ninitialize_time_s = 0.5\n"


def auth(token: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {token}"}


@dataclass
class ServerOptions:
    """How to start the server under test."""

    server_cmd: str = ""  # default: this interpreter, ``-m rigconsole.cli serve``
    cwd: str | None = None
    pythonpath: str | None = None  # None: inherit this process's PYTHONPATH
    time_scale: float = 1.0
    fast_homing: bool = True
    video: bool = True
    viz: bool = True
    extra_env: dict[str, str] = field(default_factory=dict)
    extra_toml: str = ""  # layered config (e.g. bench audience's Janus server)


@dataclass
class Served:
    url: str
    pid: int
    tmp: Path
    proc: subprocess.Popen[bytes]
    viser_port: int

    @property
    def host(self) -> str:
        return self.url.removeprefix("http://")

    @property
    def log_path(self) -> Path:
        return self.tmp / "server.log"

    def log_size(self) -> int:
        with contextlib.suppress(OSError):
            return self.log_path.stat().st_size
        return 0

    def log_since(self, offset: int) -> str:
        """The server's output (stdout + stderr) from byte ``offset`` on."""
        with contextlib.suppress(OSError), self.log_path.open("rb") as f:
            f.seek(offset)
            return f.read().decode(errors="replace")
        return ""

    @property
    def db_path(self) -> Path:
        return self.tmp / "bench.db"


def _command(opts: ServerOptions, port: int, config: Path | None) -> list[str]:
    base = shlex.split(opts.server_cmd) or [sys.executable, "-m", "rigconsole.cli", "serve"]
    cmd = [*base, "--port", str(port)]
    return [*cmd, "--config", str(config)] if config is not None else cmd


def _env(opts: ServerOptions, port: int, viser_port: int, tmp: Path) -> dict[str, str]:
    env = {
        **os.environ,
        "RIGCONSOLE_OPERATOR_TOKEN": OPERATOR,
        "RIGCONSOLE_SUPERVISOR_TOKEN": SUPERVISOR,
        "RIGCONSOLE_PORT": str(port),
        "RIGCONSOLE_VISER_PORT": str(viser_port),
        "RIGCONSOLE_DB_PATH": str(tmp / "bench.db"),
        "RIGCONSOLE_TIME_SCALE": repr(opts.time_scale),
        "RIGCONSOLE_VIDEO": "1" if opts.video else "0",
        "RIGCONSOLE_VIZ": "1" if opts.viz else "0",
        **opts.extra_env,
    }
    if opts.pythonpath is not None:
        env["PYTHONPATH"] = opts.pythonpath
    return env


def wait_ready(url: str, proc: subprocess.Popen[bytes], timeout_s: float = 120.0) -> None:
    """Until ``GET /api/state`` answers with the operator token (the lifespan has run)."""
    deadline = time.monotonic() + timeout_s
    while True:
        with contextlib.suppress(httpx.HTTPError):
            if httpx.get(f"{url}/api/state", headers=auth(OPERATOR), timeout=3).is_success:
                return
        if proc.poll() is not None:
            raise RuntimeError(f"the server exited with code {proc.returncode} before it served")
        if time.monotonic() > deadline:
            raise RuntimeError(f"the server did not answer within {timeout_s} s")
        time.sleep(0.25)


def stop(proc: subprocess.Popen[bytes], timeout_s: float = 15.0) -> None:
    """End the server's whole tree: TERM to its process group, KILL after ``timeout_s``; then
    KILL any descendant seen before that left the group and is still the same process."""
    tree = [(pid, proctree.start_ticks(pid)) for pid in proctree.tree_pids(proc.pid)]
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGTERM)
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(timeout=timeout_s)
    with contextlib.suppress(ProcessLookupError):  # children that outlived the parent too
        os.killpg(proc.pid, signal.SIGKILL)
    for pid, started in tree:
        if started is not None and proctree.start_ticks(pid) == started:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.kill(pid, signal.SIGKILL)
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(timeout=5)


@contextlib.contextmanager
def serve(opts: ServerOptions) -> Iterator[Served]:
    """Start the server on free loopback ports in a temporary directory; always stop it."""
    with tempfile.TemporaryDirectory(prefix="rigconsole-bench-") as tmp_dir:
        tmp = Path(tmp_dir)
        port, viser_port = free_port(), free_port()
        config = None
        if opts.fast_homing or opts.extra_toml:
            config = tmp / "bench.toml"
            config.write_text((FAST_HOMING_TOML if opts.fast_homing else "") + opts.extra_toml)
        with (tmp / "server.log").open("wb") as log:
            proc = subprocess.Popen(
                _command(opts, port, config),
                cwd=opts.cwd,
                env=_env(opts, port, viser_port, tmp),
                stdout=log,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
            try:
                url = f"http://127.0.0.1:{port}"
                served = Served(url, proc.pid, tmp, proc, viser_port)
                try:
                    wait_ready(url, proc)
                except RuntimeError as exc:
                    tail = " | ".join(log_tail(served, 8))
                    raise RuntimeError(f"{exc}; the server's last lines: {tail}") from None
                yield served
            finally:
                stop(proc)


def log_tail(served: Served, lines: int = 20) -> list[str]:
    return served.log_since(max(0, served.log_size() - 20_000)).splitlines()[-lines:]


def home(url: str, timeout_s: float = 90.0) -> None:
    """Initialize and home through REST, then wait until the state says homed and idle."""
    with httpx.Client(base_url=url, headers=auth(OPERATOR), timeout=10) as http:
        for step in ("initialize", "home"):
            deadline = time.monotonic() + timeout_s
            while True:
                r = http.post(f"/api/robot/{step}")
                if r.status_code == 202:
                    break
                if time.monotonic() > deadline:
                    raise RuntimeError(f"{step}: {r.status_code} {r.text[:200]}")
                time.sleep(0.5)  # 409 while the previous step still runs
            deadline = time.monotonic() + timeout_s
            while True:
                robot = http.get("/api/state").json()["robot"]
                if not robot.get("busy") and (step != "home" or robot.get("homed")):
                    break
                if time.monotonic() > deadline:
                    raise RuntimeError(f"{step} did not finish: {robot}")
                time.sleep(0.2)


async def ws_connect(url: str, token: str, **kwargs: Any) -> Any:
    """A websockets client connection with the token in the handshake's Authorization header;
    ``?token=`` only if the server refuses the header."""
    import websockets

    try:
        return await websockets.connect(url, additional_headers=auth(token), **kwargs)
    except websockets.InvalidStatus:
        sep = "&" if "?" in url else "?"
        return await websockets.connect(f"{url}{sep}token={token}", **kwargs)
