"""A real Janus (Debian's ``janus`` 1.1.2) on loopback, for the tests and ``bench audience``.

Everything lives in a directory of the caller's: the config files are written there
(``janus.jcfg``, the HTTP transport, the VideoRoom plugin with an admin key), and Janus runs as a
child process in the foreground (``janus -C DIR/janus.jcfg -F DIR``, no ``-b``), so ``stop()``
ends it. WEBSTACK.md R9 pitfall: Janus drops interfaces flagged ``IFF_LOOPBACK`` before it reads
``ice_enforce_list``, so on loopback it would never offer 127.0.0.1; a ~15-line ``LD_PRELOAD``
library (compiled here with the machine's ``cc``) clears that flag on ``lo``.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx

from rigconsole.bench.live import free_port

LIB_DIR = Path("/usr/lib/x86_64-linux-gnu/janus")
KEEP_PLUGIN = "libjanus_videoroom.so"
KEEP_TRANSPORT = "libjanus_http.so"

LOOPBACK_SHIM_C = r"""
#define _GNU_SOURCE
#include <dlfcn.h>
#include <ifaddrs.h>
#include <net/if.h>
#include <string.h>
int getifaddrs(struct ifaddrs **ifap) {
  static int (*real)(struct ifaddrs **) = 0;
  if (!real) real = (int (*)(struct ifaddrs **))dlsym(RTLD_NEXT, "getifaddrs");
  int rc = real(ifap);
  if (rc == 0)
    for (struct ifaddrs *i = *ifap; i; i = i->ifa_next)
      if (i->ifa_name && strcmp(i->ifa_name, "lo") == 0) i->ifa_flags &= ~IFF_LOOPBACK;
  return rc;
}
"""


def janus_binary() -> str | None:
    """The installed ``janus`` (None if the Debian package is not installed)."""
    return shutil.which("janus") or ("/usr/bin/janus" if Path("/usr/bin/janus").exists() else None)


@dataclass(frozen=True)
class JanusSecrets:
    api_secret: str = "test-janus-api-secret-0123456789"
    admin_key: str = "test-janus-admin-key-0123456789"
    room_secret: str = "test-room-secret-0123456789"
    room_pin: str = "test-room-pin-0123456789"


@dataclass
class LocalJanus:
    url: str  # the HTTP API, e.g. http://127.0.0.1:PORT/janus
    proc: subprocess.Popen[bytes]
    folder: Path
    secrets: JanusSecrets

    @property
    def pid(self) -> int:
        return self.proc.pid

    def log_text(self) -> str:
        with contextlib.suppress(OSError):
            return (self.folder / "janus.log").read_text(errors="replace")
        return ""


def _others(folder: Path, keep: str) -> str:
    return ",".join(sorted(p.name for p in folder.glob("*.so") if p.name != keep))


def write_config(folder: Path, http_port: int, rtp_ports: tuple[int, int], s: JanusSecrets) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    events = ",".join(sorted(p.name for p in (LIB_DIR / "events").glob("*.so")))
    loggers = ",".join(sorted(p.name for p in (LIB_DIR / "loggers").glob("*.so")))
    (folder / "janus.jcfg").write_text(
        f"""general: {{
  configs_folder = "{folder}"
  plugins_folder = "{LIB_DIR}/plugins"
  transports_folder = "{LIB_DIR}/transports"
  events_folder = "{LIB_DIR}/events"
  loggers_folder = "{LIB_DIR}/loggers"
  debug_level = 4
  api_secret = "{s.api_secret}"
  interface = "127.0.0.1"
  session_timeout = 60
}}
media: {{
  ipv6 = false
  rtp_port_range = "{rtp_ports[0]}-{rtp_ports[1]}"
}}
nat: {{
  nice_debug = false
  ice_enforce_list = "lo"
  ignore_mdns = true
}}
plugins: {{ disable = "{_others(LIB_DIR / "plugins", KEEP_PLUGIN)}" }}
transports: {{ disable = "{_others(LIB_DIR / "transports", KEEP_TRANSPORT)}" }}
events: {{ disable = "{events}" }}
loggers: {{ disable = "{loggers}" }}
"""
    )
    (folder / "janus.transport.http.jcfg").write_text(
        f"""general: {{
  json = "plain"
  base_path = "/janus"
  http = true
  port = {http_port}
  ip = "127.0.0.1"
  https = false
}}
admin: {{ admin_http = false }}
"""
    )
    (folder / "janus.plugin.videoroom.jcfg").write_text(
        f'general: {{\n  admin_key = "{s.admin_key}"\n  string_ids = false\n}}\n'
    )
    return folder / "janus.jcfg"


def loopback_shim(folder: Path) -> Path:
    """Compile the LD_PRELOAD library that lets Janus offer 127.0.0.1."""
    src, lib = folder / "lo_shim.c", folder / "lo_shim.so"
    src.write_text(LOOPBACK_SHIM_C)
    subprocess.run(
        ["cc", "-shared", "-fPIC", "-O2", "-o", str(lib), str(src), "-ldl"],
        check=True,
        capture_output=True,
    )
    return lib


def wait_up(url: str, proc: subprocess.Popen[bytes], timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while True:
        with contextlib.suppress(httpx.HTTPError):
            if httpx.get(f"{url}/info", timeout=2).is_success:
                return
        if proc.poll() is not None:
            raise RuntimeError(f"janus exited with code {proc.returncode}")
        if time.monotonic() > deadline:
            raise RuntimeError(f"janus did not answer on {url} within {timeout_s} s")
        time.sleep(0.1)


@contextlib.contextmanager
def local_janus(folder: Path, secrets: JanusSecrets | None = None) -> Iterator[LocalJanus]:
    """Start Janus on 127.0.0.1 with config files written to ``folder``; always stop it."""
    binary = janus_binary()
    if binary is None:
        raise RuntimeError("janus is not installed (apt-get install janus)")
    s = secrets or JanusSecrets()
    port = free_port()
    base = 20000 + (port % 200) * 100  # a media port range of its own per instance
    config = write_config(folder, port, (base, base + 99), s)
    env = {**os.environ, "LD_PRELOAD": str(loopback_shim(folder))}
    with (folder / "janus.log").open("wb") as log:
        proc = subprocess.Popen(
            [binary, "-C", str(config), "-F", str(folder)],
            env=env,
            stdout=log,
            stderr=subprocess.STDOUT,
        )
    url = f"http://127.0.0.1:{port}/janus"
    try:
        wait_up(url, proc)
        yield LocalJanus(url, proc, folder, s)
    finally:
        proc.terminate()
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=10)
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5)
