"""Headless Debian Chromium through Playwright (WEBSTACK.md R5): the flags that work here,
a fresh profile per launch, and a live console server on loopback for the page to talk to."""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from rigconsole.bench.live import free_port, live_server

__all__ = ["CHROMIUM", "FLAGS", "artifacts_dir", "chromium", "free_port", "live_server"]

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--allow-loopback-in-peer-connection",  # WebRTC over loopback
    "--disable-features=WebRtcHideLocalIpsWithMdns",  # no mDNS host candidates
    "--autoplay-policy=no-user-gesture-required",
]


@contextmanager
def chromium(extra_args: tuple[str, ...] = ()) -> Iterator[Any]:
    """A Playwright persistent context in headless Chromium with a fresh profile;
    ``extra_args`` go after FLAGS (e.g. ``--host-resolver-rules``)."""
    from playwright.sync_api import sync_playwright

    profile = tempfile.mkdtemp(prefix="rigconsole-chromium-")
    try:
        with sync_playwright() as pw:
            ctx = pw.chromium.launch_persistent_context(
                profile, executable_path=CHROMIUM, headless=True, args=[*FLAGS, *extra_args]
            )
            try:
                yield ctx
            finally:
                ctx.close()
    finally:
        shutil.rmtree(profile, ignore_errors=True)


def artifacts_dir() -> Path:
    """Where screenshots for the record go (ignored by git)."""
    out = Path(__file__).resolve().parents[2] / "artifacts"
    out.mkdir(exist_ok=True)
    return out
