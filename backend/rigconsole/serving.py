"""How ``rigconsole serve`` listens: HTTP, or HTTPS (tls.py) with plain HTTP off or only
redirecting, and forwarded headers believed only from configured reverse proxies."""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Any

import uvicorn

from rigconsole.settings import Settings
from rigconsole.tls import TlsFiles, ensure_self_signed, given_files, redirect_app


def data_dir_of(settings: Settings, db_path: str) -> Path:
    """Where generated files go: ``settings.data_dir``, else the database's directory."""
    if settings.data_dir is not None:
        return settings.data_dir
    return Path(db_path).expanduser().resolve().parent


def tls_files(settings: Settings, db_path: str) -> TlsFiles | None:
    """The certificate and key to serve with, generating a self-signed pair if asked."""
    if settings.certfile is not None and settings.keyfile is not None:
        return given_files(settings.certfile, settings.keyfile)
    if settings.tls_self_signed_host:
        return ensure_self_signed(data_dir_of(settings, db_path), settings.tls_self_signed_host)
    return None


def uvicorn_options(settings: Settings, tls: TlsFiles | None) -> dict[str, Any]:
    """Keyword arguments for ``uvicorn.Config`` for the console itself."""
    opts: dict[str, Any] = {
        "host": settings.host,
        "port": settings.port,
        "log_level": "info",
        # uvicorn believes X-Forwarded-* from 127.0.0.1 by default: only configured proxies
        "proxy_headers": bool(settings.trusted_proxies),
        "forwarded_allow_ips": list(settings.trusted_proxies) or None,
    }
    if tls is not None:
        opts["ssl_certfile"] = str(tls.certfile)
        opts["ssl_keyfile"] = str(tls.keyfile)
    return opts


def start_lines(settings: Settings, tls: TlsFiles | None) -> list[str]:
    """What ``serve`` prints about TLS (the fingerprint lets a user verify the certificate)."""
    if tls is None:
        return [
            "  TLS off: gamepad, headset and phone orientation work only on this machine "
            "(localhost); see README 'Remote operation'"
        ]
    made = "generated now" if tls.generated else "existing"
    lines = [
        f"  TLS certificate {tls.certfile} ({made})",
        f"  SHA-256 fingerprint {tls.fingerprint_sha256()}",
    ]
    if settings.http_redirect_port is not None:
        lines.append(f"  http://{settings.host}:{settings.http_redirect_port}/ redirects to HTTPS")
    return lines


async def serve(app: Any, settings: Settings, tls: TlsFiles | None) -> None:
    """Run the console (and the redirect-only HTTP listener, if configured) until stopped."""
    main = uvicorn.Server(uvicorn.Config(app, **uvicorn_options(settings, tls)))
    servers = [main]
    if tls is not None and settings.http_redirect_port is not None:
        redirect = uvicorn.Config(
            redirect_app(settings.port),
            host=settings.host,
            port=settings.http_redirect_port,
            log_level="warning",
            proxy_headers=False,
        )
        servers.append(uvicorn.Server(redirect))
    tasks = [asyncio.create_task(s.serve()) for s in servers]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for s in servers:  # one ended (Ctrl-C, or a port in use): end the other too
            s.should_exit = True
        await asyncio.gather(*tasks, return_exceptions=True)
