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
        if self.operator_token and self.operator_token == self.supervisor_token:
            raise ValueError("operator and supervisor tokens must differ")
        return self

    def with_generated_tokens(self) -> tuple[Settings, bool]:
        """Fill in missing tokens; returns (settings, whether any were generated)."""
        updates: dict[str, str] = {}
        if not self.operator_token:
            updates["operator_token"] = secrets.token_urlsafe(24)
        if not self.supervisor_token:
            updates["supervisor_token"] = secrets.token_urlsafe(24)
        return self.model_copy(update=updates), bool(updates)
