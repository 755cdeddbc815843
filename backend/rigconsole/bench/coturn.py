"""A real coturn relay on 127.0.0.1 for tests and benchmarks (WEBSTACK.md R10): its own
config, database and log in a temporary directory, ``use-auth-secret`` (TURN REST credentials)
and ``allow-loopback-peers`` (without it every CHANNEL_BIND on loopback is refused)."""

from __future__ import annotations

import contextlib
import random
import shutil
import socket
import subprocess
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

TURNSERVER = shutil.which("turnserver") or "/usr/bin/turnserver"


@dataclass(frozen=True)
class Coturn:
    url: str  # turn:127.0.0.1:PORT?transport=udp
    secret: str
    log_file: Path

    def log(self) -> str:
        return self.log_file.read_text(errors="replace")


def available() -> bool:
    return Path(TURNSERVER).is_file()


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _config(tmp: Path, port: int, secret: str, relay_ports: tuple[int, int]) -> str:
    lines = [
        "listening-ip=127.0.0.1",
        "relay-ip=127.0.0.1",
        f"listening-port={port}",
        f"min-port={relay_ports[0]}",
        f"max-port={relay_ports[1]}",
        "realm=rigconsole.test",
        "use-auth-secret",
        f"static-auth-secret={secret}",
        "fingerprint",
        "no-tls",
        "no-dtls",
        "no-tcp-relay",
        "no-cli",
        "no-multicast-peers",
        "allow-loopback-peers",
        f"userdb={tmp / 'turndb'}",
        f"pidfile={tmp / 'turnserver.pid'}",
        "simple-log",
        f"log-file={tmp / 'turn.log'}",
        "verbose",
    ]
    return "\n".join(lines) + "\n"


@contextlib.contextmanager
def coturn(
    secret: str = "test-turn-secret-0123456789", timeout_s: float = 10.0
) -> Iterator[Coturn]:
    """Run ``turnserver`` as a child process on a free loopback port until the block ends."""
    tmp = Path(tempfile.mkdtemp(prefix="rigconsole-coturn-"))
    port = _free_udp_port()
    low = random.SystemRandom().randrange(40000, 60000, 200)
    (tmp / "turnserver.conf").write_text(_config(tmp, port, secret, (low, low + 199)))
    proc = subprocess.Popen(
        [TURNSERVER, "-c", str(tmp / "turnserver.conf")],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        log_file = tmp / "turn.log"
        deadline = time.monotonic() + timeout_s
        while not (log_file.is_file() and "UDP listener opened" in log_file.read_text("latin-1")):
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"turnserver did not start (exit {proc.poll()})")
            time.sleep(0.05)
        yield Coturn(f"turn:127.0.0.1:{port}?transport=udp", secret, log_file)
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        shutil.rmtree(tmp, ignore_errors=True)
