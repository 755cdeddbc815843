"""HTTPS set-up (tls.py, serving.py): the self-signed certificate, its fingerprint, the
redirect-only HTTP listener, the settings that go together, and forwarded headers believed
only from configured proxies."""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Any

import pytest
import uvicorn
from cryptography import x509
from cryptography.hazmat.primitives import hashes

from rigconsole.serving import data_dir_of, tls_files, uvicorn_options
from rigconsole.settings import Settings
from rigconsole.tls import (
    cert_fingerprint_sha256,
    ensure_self_signed,
    redirect_app,
    self_signed_pem,
    spki_sha256_base64,
)


def test_self_signed_certificate_names_the_host_and_is_a_server_leaf() -> None:
    cert_pem, key_pem = self_signed_pem("rig.test")
    cert = x509.load_pem_x509_certificate(cert_pem)
    san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert san.get_values_for_type(x509.DNSName) == ["rig.test"]
    assert cert.extensions.get_extension_for_class(x509.BasicConstraints).value.ca is False
    assert b"PRIVATE KEY" in key_pem


def test_self_signed_certificate_for_an_ip_address_carries_an_ip_san() -> None:
    cert = x509.load_pem_x509_certificate(self_signed_pem("10.1.2.3")[0])
    san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert [str(a) for a in san.get_values_for_type(x509.IPAddress)] == ["10.1.2.3"]


def test_a_host_name_with_a_path_is_refused() -> None:
    with pytest.raises(ValueError):
        self_signed_pem("../etc")


def test_fingerprint_is_the_sha256_of_the_der_certificate() -> None:
    cert_pem, _ = self_signed_pem("rig.test")
    reference = x509.load_pem_x509_certificate(cert_pem).fingerprint(hashes.SHA256())
    assert cert_fingerprint_sha256(cert_pem) == ":".join(f"{b:02X}" for b in reference)
    assert len(spki_sha256_base64(cert_pem)) == 44  # base64 of 32 bytes


def test_the_self_signed_pair_is_made_once_and_reused_with_the_same_fingerprint(
    tmp_path: Path,
) -> None:
    first = ensure_self_signed(tmp_path / "data", "rig.test")
    again = ensure_self_signed(tmp_path / "data", "rig.test")
    assert first.generated and not again.generated
    assert first.fingerprint_sha256() == again.fingerprint_sha256()
    assert (first.keyfile.stat().st_mode & 0o077) == 0  # the key is the owner's only


def test_the_data_dir_defaults_to_the_database_directory(tmp_path: Path) -> None:
    s = Settings(tls_self_signed_host="rig.test")
    assert data_dir_of(s, str(tmp_path / "db" / "x.db")) == (tmp_path / "db").resolve()
    files = tls_files(s, str(tmp_path / "db" / "x.db"))
    assert files is not None and files.certfile.parent == (tmp_path / "db").resolve()


@pytest.mark.parametrize(
    "fields",
    [
        {"certfile": "a.crt"},  # no key
        {"keyfile": "a.key"},
        {"certfile": "a.crt", "keyfile": "a.key", "tls_self_signed_host": "rig.test"},
        {"http_redirect_port": 8080},  # redirect to an HTTPS that is not there
    ],
)
def test_tls_settings_that_do_not_go_together_are_refused(fields: dict[str, Any]) -> None:
    with pytest.raises(ValueError):
        Settings(**fields)


def test_a_missing_certificate_file_is_refused(tmp_path: Path) -> None:
    s = Settings(certfile=tmp_path / "none.crt", keyfile=tmp_path / "none.key")
    with pytest.raises(ValueError, match="does not exist"):
        tls_files(s, str(tmp_path / "x.db"))


def _call(app: Any, scope: dict[str, Any]) -> list[dict[str, Any]]:
    sent: list[dict[str, Any]] = []

    async def receive() -> dict[str, Any]:
        return {"type": "http.request", "body": b"", "more_body": False}

    async def send(msg: dict[str, Any]) -> None:
        sent.append(msg)

    asyncio.run(app(scope, receive, send))
    return sent


def _http_scope(path: str, headers: list[tuple[bytes, bytes]], client: str = "127.0.0.1") -> Any:
    return {
        "type": "http",
        "asgi": {"version": "3.0"},
        "http_version": "1.1",
        "method": "GET",
        "scheme": "http",
        "path": path,
        "raw_path": path.encode(),
        "query_string": b"label=a",
        "headers": headers,
        "client": (client, 5000),
        "server": ("127.0.0.1", 8001),
    }


def test_plain_http_only_redirects_to_https_on_the_same_name() -> None:
    sent = _call(redirect_app(8443), _http_scope("/api/state", [(b"host", b"rig.test:8001")]))
    start = sent[0]
    assert start["status"] == 308
    assert dict(start["headers"])[b"location"] == b"https://rig.test:8443/api/state?label=a"
    assert sent[1]["body"] == b""  # nothing of the console over HTTP


def test_a_forged_host_header_cannot_redirect_elsewhere() -> None:
    sent = _call(redirect_app(443), _http_scope("/", [(b"host", b"evil.test/@x")]))
    assert dict(sent[0]["headers"])[b"location"] == b"https://localhost/?label=a"


def _scheme_seen(trusted: list[str], client: str) -> tuple[str, str]:
    """Through uvicorn's own proxy-header handling as ``serve`` configures it: the scheme and
    client address the console would see for a request claiming X-Forwarded-Proto https."""
    seen: dict[str, Any] = {}

    async def app(scope: Any, receive: Any, send: Any) -> None:
        seen.update(scheme=scope["scheme"], client=scope["client"][0])

    opts = uvicorn_options(Settings(trusted_proxies=trusted), None)
    config = uvicorn.Config(app, **opts)
    config.load()
    headers = [
        (b"host", b"rig.test"),
        (b"x-forwarded-proto", b"https"),
        (b"x-forwarded-for", b"203.0.113.7"),
    ]
    _call(config.loaded_app, _http_scope("/", headers, client=client))
    return seen["scheme"], seen["client"]


def test_forwarded_headers_are_ignored_unless_the_proxy_is_configured() -> None:
    assert _scheme_seen([], "127.0.0.1") == ("http", "127.0.0.1")
    assert _scheme_seen(["10.0.0.5"], "127.0.0.1") == ("http", "127.0.0.1")


def test_forwarded_headers_from_the_configured_proxy_are_believed() -> None:
    assert _scheme_seen(["10.0.0.5"], "10.0.0.5") == ("https", "203.0.113.7")
