"""HTTPS for ``rigconsole serve``: a given certificate and key, or a self-signed certificate
for a named host generated on first start and kept in the data directory.

Browsers expose the Gamepad API, WebXR and DeviceOrientation only in a secure context (HTTPS,
or localhost), so an operator on another machine needs HTTPS. A self-signed certificate is
verified by its SHA-256 fingerprint, which ``serve`` prints at start (compare it with what the
browser shows before accepting it). When HTTPS is on, plain HTTP is either off or a listener
that only redirects to HTTPS (:func:`redirect_app`).
"""

from __future__ import annotations

import base64
import datetime as dt
import hashlib
import ipaddress
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import NameOID
from starlette.types import Receive, Scope, Send

SELF_SIGNED_VALIDITY_DAYS = 825  # the longest a browser accepts for a leaf certificate
CERT_NAME = "rigconsole-{host}.crt"
KEY_NAME = "rigconsole-{host}.key"


@dataclass(frozen=True)
class TlsFiles:
    certfile: Path
    keyfile: Path
    generated: bool  # True when this start created them

    def fingerprint_sha256(self) -> str:
        return cert_fingerprint_sha256(self.certfile.read_bytes())


def cert_fingerprint_sha256(cert_pem: bytes) -> str:
    """``AB:CD:...``: the SHA-256 of the DER certificate, as browsers show it."""
    der = x509.load_pem_x509_certificate(cert_pem).public_bytes(serialization.Encoding.DER)
    return ":".join(f"{b:02X}" for b in hashlib.sha256(der).digest())


def spki_sha256_base64(cert_pem: bytes) -> str:
    """base64 SHA-256 of the certificate's public key (what Chromium's
    ``--ignore-certificate-errors-spki-list`` and HPKP-style pins take)."""
    key = x509.load_pem_x509_certificate(cert_pem).public_key()
    spki = key.public_bytes(
        serialization.Encoding.DER, serialization.PublicFormat.SubjectPublicKeyInfo
    )
    return base64.b64encode(hashlib.sha256(spki).digest()).decode("ascii")


def _subject_alt_names(host: str) -> list[x509.GeneralName]:
    names: list[x509.GeneralName] = []
    try:
        names.append(x509.IPAddress(ipaddress.ip_address(host)))
    except ValueError:
        names.append(x509.DNSName(host))
    return names


def self_signed_pem(host: str, *, now: dt.datetime | None = None) -> tuple[bytes, bytes]:
    """(certificate PEM, private key PEM) for ``host`` (a DNS name or an IP address)."""
    if not host or any(c.isspace() or c in "/\\" for c in host):
        raise ValueError(f"not a host name: {host!r}")
    key = ec.generate_private_key(ec.SECP256R1())
    start = (now or dt.datetime.now(dt.UTC)) - dt.timedelta(minutes=5)
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, host)])
    cert = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(start)
        .not_valid_after(start + dt.timedelta(days=SELF_SIGNED_VALIDITY_DAYS))
        .add_extension(x509.SubjectAlternativeName(_subject_alt_names(host)), critical=False)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(
            x509.ExtendedKeyUsage([x509.oid.ExtendedKeyUsageOID.SERVER_AUTH]), critical=False
        )
        .sign(key, hashes.SHA256())
    )
    key_pem = key.private_bytes(
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),
    )
    return cert.public_bytes(serialization.Encoding.PEM), key_pem


def ensure_self_signed(data_dir: Path, host: str) -> TlsFiles:
    """The self-signed certificate for ``host`` in ``data_dir``: made on first start, reused
    afterwards (so its fingerprint stays the one the operator verified)."""
    safe = host.replace(":", "_")
    cert = data_dir / CERT_NAME.format(host=safe)
    key = data_dir / KEY_NAME.format(host=safe)
    if cert.is_file() and key.is_file():
        return TlsFiles(cert, key, generated=False)
    cert_pem, key_pem = self_signed_pem(host)
    data_dir.mkdir(parents=True, exist_ok=True)
    key.touch(mode=0o600)
    key.write_bytes(key_pem)
    cert.write_bytes(cert_pem)
    return TlsFiles(cert, key, generated=True)


def given_files(certfile: Path, keyfile: Path) -> TlsFiles:
    for label, path in (("certfile", certfile), ("keyfile", keyfile)):
        if not path.is_file():
            raise ValueError(f"{label} {path} does not exist")
    return TlsFiles(certfile, keyfile, generated=False)


def redirect_app(https_port: int):  # type: ignore[no-untyped-def]
    """An ASGI app that answers every HTTP request with 308 to the same path over HTTPS on
    ``https_port`` (the Host header's name, so it works for any name the server has). It
    serves nothing else: no page, no API, no WebSocket over plain HTTP."""

    async def app(scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "lifespan":
            await receive()  # startup
            await send({"type": "lifespan.startup.complete"})
            await receive()  # shutdown
            await send({"type": "lifespan.shutdown.complete"})
            return
        if scope["type"] != "http":  # a plain-HTTP WebSocket: refused
            await send({"type": "websocket.close", "code": 1008})
            return
        headers = dict(scope.get("headers") or [])
        host = headers.get(b"host", b"").decode("latin-1").rsplit(":", 1)[0].strip("[]")
        host = host if host and all(c.isalnum() or c in ".-_" for c in host) else "localhost"
        netloc = host if https_port == 443 else f"{host}:{https_port}"
        query = scope.get("query_string", b"").decode("latin-1")
        location = f"https://{netloc}{scope.get('path', '/')}" + (f"?{query}" if query else "")
        await send(
            {
                "type": "http.response.start",
                "status": 308,
                "headers": [(b"location", location.encode()), (b"content-length", b"0")],
            }
        )
        await send({"type": "http.response.body", "body": b""})

    return app
