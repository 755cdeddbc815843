"""Deployment settings from the environment (host, ports, tokens, config file).

Tokens come from RIGCONSOLE_OPERATOR_TOKEN and RIGCONSOLE_SUPERVISOR_TOKEN; if unset they are
generated at start and printed with ready-to-click URLs.
"""

from __future__ import annotations

import secrets
from pathlib import Path

from pydantic import Field, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

MIN_TOKEN_CHARS = 16


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="RIGCONSOLE_", extra="ignore")

    host: str = "127.0.0.1"
    port: int = Field(8000, ge=0, le=65535)
    viser_port: int = Field(8080, ge=0, le=65535)
    config_file: Path | None = None
    operator_token: str = ""
    supervisor_token: str = ""
    # refuse to start with generated tokens (the Dockerfile sets this: it binds 0.0.0.0)
    require_tokens: bool = False
    # override the SQLite path from config (tests use a temporary directory)
    db_path: str | None = None
    # override sim.time_scale from config
    time_scale: float | None = Field(None, gt=0, le=1000)
    # stereo video over WebRTC (RIGCONSOLE_VIDEO=0 turns it off: no cameras, no encoding)
    video: bool = True
    # the live 3D view at /viz/ (RIGCONSOLE_VIZ=0 turns it off; viser binds 127.0.0.1 only)
    viz: bool = True
    # HTTPS (tls.py, serving.py): a certificate and key, or a self-signed certificate for
    # ``tls_self_signed_host`` made on first start in ``data_dir`` (default: the database's
    # directory). With HTTPS, plain HTTP is off unless ``http_redirect_port`` is set: that
    # port then only redirects to HTTPS.
    certfile: Path | None = None
    keyfile: Path | None = None
    tls_self_signed_host: str | None = None
    data_dir: Path | None = None
    http_redirect_port: int | None = Field(None, ge=0, le=65535)
    # X-Forwarded-For / -Proto are believed only from these addresses (a reverse proxy's);
    # empty: never (uvicorn's default would trust 127.0.0.1)
    trusted_proxies: list[str] = []
    # the TURN shared secret (coturn static-auth-secret) for video.turn; kept out of files
    turn_secret: str = ""

    @model_validator(mode="after")
    def _tokens(self) -> Settings:
        for name in ("operator_token", "supervisor_token"):
            value = getattr(self, name)
            if value and len(value) < MIN_TOKEN_CHARS:
                raise ValueError(f"{name} must be at least {MIN_TOKEN_CHARS} characters")
        if self.require_tokens and not (self.operator_token and self.supervisor_token):
            raise ValueError(
                "RIGCONSOLE_OPERATOR_TOKEN and RIGCONSOLE_SUPERVISOR_TOKEN are required"
            )
        if (self.certfile is None) != (self.keyfile is None):
            raise ValueError("certfile and keyfile go together")
        if self.certfile is not None and self.tls_self_signed_host:
            raise ValueError("give a certificate or ask for a self-signed one, not both")
        if self.http_redirect_port is not None and not self.tls_enabled:
            raise ValueError("http_redirect_port needs HTTPS (certfile/keyfile or self-signed)")
        if self.operator_token and self.operator_token == self.supervisor_token:
            raise ValueError("operator and supervisor tokens must differ")
        return self

    @property
    def tls_enabled(self) -> bool:
        return self.certfile is not None or bool(self.tls_self_signed_host)

    def with_generated_tokens(self) -> tuple[Settings, bool]:
        """Fill in missing tokens; returns (settings, whether any were generated)."""
        updates: dict[str, str] = {}
        if not self.operator_token:
            updates["operator_token"] = secrets.token_urlsafe(24)
        if not self.supervisor_token:
            updates["supervisor_token"] = secrets.token_urlsafe(24)
        return self.model_copy(update=updates), bool(updates)
