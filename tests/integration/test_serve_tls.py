"""``rigconsole serve --self-signed HOST`` as a user starts it: HTTPS with a certificate made on
first start in the data directory, the printed fingerprint is the served certificate's, plain
HTTP only redirects, and a second start reuses the same certificate."""

from __future__ import annotations

import hashlib
import os
import re
import socket
import ssl
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import httpx

from support.app import OPERATOR, SUPERVISOR
from support.browser import free_port

BACKEND = Path(__file__).resolve().parents[2] / "backend"
FINGERPRINT = re.compile(r"SHA-256 fingerprint ([0-9A-F:]{95})")


@contextmanager
def serve(tmp: Path, port: int, redirect_port: int) -> Iterator[list[str]]:
    env = {
        **os.environ,
        "PYTHONPATH": str(BACKEND),
        "RIGCONSOLE_OPERATOR_TOKEN": OPERATOR,
        "RIGCONSOLE_SUPERVISOR_TOKEN": SUPERVISOR,
        "RIGCONSOLE_DB_PATH": str(tmp / "rigconsole.db"),
        "RIGCONSOLE_VIDEO": "0",
        "RIGCONSOLE_VIZ": "0",
    }
    args = ["--self-signed", "rig.test", "--port", str(port)]
    args += ["--redirect-http-port", str(redirect_port)]
    cmd = [sys.executable, "-m", "rigconsole.cli", "serve", *args]
    out = {"stdout": subprocess.PIPE, "stderr": subprocess.STDOUT, "text": True}
    proc = subprocess.Popen(cmd, env=env, **out)  # type: ignore[call-overload]
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stdout or []), daemon=True)
    reader.start()
    try:
        deadline = time.monotonic() + 180
        while not (listening(port) and listening(redirect_port)):
            assert proc.poll() is None, "serve ended:\n" + "".join(lines)
            assert time.monotonic() < deadline, "serve did not start"
            time.sleep(0.2)
        yield lines
    finally:
        proc.terminate()
        proc.wait(timeout=20)


def listening(port: int) -> bool:
    try:
        socket.create_connection(("127.0.0.1", port), timeout=1).close()
        return True
    except OSError:
        return False


def served_fingerprint(port: int) -> str:
    ctx = ssl.create_default_context()
    ctx.check_hostname = False
    ctx.verify_mode = ssl.CERT_NONE
    raw = socket.create_connection(("127.0.0.1", port), timeout=5)
    with ctx.wrap_socket(raw, server_hostname="rig.test") as tls:
        der = tls.getpeercert(binary_form=True)
    assert der is not None
    return ":".join(f"{b:02X}" for b in hashlib.sha256(der).digest())


def test_self_signed_https_prints_the_served_fingerprint_and_http_only_redirects(
    tmp_path: Path,
) -> None:
    port, redirect_port = free_port(), free_port()
    with serve(tmp_path, port, redirect_port) as lines:
        text = "".join(lines)
        printed = FINGERPRINT.search(text)
        assert printed is not None, text
        assert f"https://rig.test:{port}/#token=" in text
        assert printed.group(1) == served_fingerprint(port)
        cert = next(tmp_path.glob("rigconsole-rig.test.crt"))
        ctx = ssl.create_default_context(cafile=str(cert))
        with httpx.Client(verify=ctx, timeout=10) as https:
            # the certificate is for rig.test; reach 127.0.0.1 under that name
            r = https.get(
                f"https://127.0.0.1:{port}/api/health",
                extensions={"sni_hostname": "rig.test"},
            )
        assert r.status_code == 200
        r = httpx.get(f"http://127.0.0.1:{redirect_port}/api/state?x=1", timeout=10)
        assert r.status_code == 308
        assert r.headers["location"] == f"https://127.0.0.1:{port}/api/state?x=1"
        first = printed.group(1)
    with serve(tmp_path, free_port(), free_port()) as lines:  # second start: same certificate
        again = FINGERPRINT.search("".join(lines))
        assert again is not None and again.group(1) == first
        assert "(existing)" in "".join(lines)
