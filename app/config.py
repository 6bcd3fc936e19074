"""The one settings object: every knob of the service, read from ``HILSTAB_*`` variables.

Examples
--------
``HILSTAB_DATABASE_URL=postgresql+psycopg://user@127.0.0.1:5432/hilstab hilstab serve``
``HILSTAB_DATA_DIR=/srv/hilstab HILSTAB_AUTH_MODE=token HILSTAB_API_TOKEN=... hilstab serve``
"""

from __future__ import annotations

import os
import sys
from functools import lru_cache
from pathlib import Path
from typing import Literal

from pydantic import Field, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict


def default_data_dir() -> Path:
    """Per-user data directory: ``$XDG_DATA_HOME/hilstab`` or ``~/.local/share/hilstab``."""
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / "hilstab"


class Settings(BaseSettings):
    """Service configuration, validated at start-up.

    Every field is read from the environment variable ``HILSTAB_<FIELD>`` (case-insensitive)
    or from a ``.env`` file in the working directory.
    """

    model_config = SettingsConfigDict(
        env_prefix="HILSTAB_", env_file=".env", extra="ignore", case_sensitive=False
    )

    DATA_DIR: Path = Field(default_factory=default_data_dir, description="Where the embedded database and files live.")
    DATABASE_URL: str = Field(
        default="",
        description="SQLAlchemy URL; empty means the SQLite file hilstab.sqlite3 in DATA_DIR. "
        "PostgreSQL: postgresql+psycopg://user:pass@host:5432/db",
    )
    AUTO_UPGRADE: bool = Field(default=False, description="Run pending migrations at start-up instead of refusing.")
    SEED_ON_START: bool = Field(default=True, description="Import the published reference models on first start.")

    AUTH_MODE: Literal["none", "token"] = Field(default="none", description="'token' requires Authorization: Bearer <API_TOKEN>.")
    API_TOKEN: str = Field(default="", description="The bearer token when AUTH_MODE=token (at least 16 characters).")

    MAX_STATES: int = Field(default=1000, ge=1, description="Largest model (states) accepted.")
    MAX_FREQUENCY_POINTS: int = Field(default=100_000, ge=1, description="Most frequency points per request or measurement.")
    MAX_UPLOAD_BYTES: int = Field(
        default=64 * 1024 * 1024, ge=1024, description="Largest request body, bytes (a 1000-state model is about 20 MB of JSON)."
    )
    MAX_IDENTIFY_ORDER: int = Field(default=60, ge=1, description="Highest model order identification may fit.")
    MAX_PAGE_SIZE: int = Field(default=500, ge=1, description="Largest page of a list endpoint.")

    BLAS_THREADS: int = Field(
        default=1, ge=0,
        description="BLAS threads per process while serving (0: the library default). Requests already run in "
        "parallel in the thread pool; on a shared 2-core machine a 2-thread BLAS made a 200-state frequency "
        "response 10x slower (docs/frequency.md).",
    )
    CORS_ORIGINS: list[str] = Field(
        default_factory=list, description="Origins allowed by CORS (dashboards); also the only other sites whose "
        "browser pages may send unsafe requests (POST, PUT, PATCH, DELETE)."
    )
    ALLOWED_HOSTS: list[str] = Field(
        default_factory=lambda: ["localhost", "127.0.0.1", "::1"],
        description="Host header values accepted (names, without port); '*' accepts any. A server reachable "
        "on a network lists its own names here (protects against DNS rebinding).",
    )
    MAX_REQUEST_MEMORY_MB: int = Field(
        default=2048, ge=16, description="Memory one analysis may use, estimated from its sizes before it "
        "runs; a larger one is refused with 413 naming the field (or can be submitted as a job).",
    )
    MAX_REQUEST_SECONDS: float = Field(
        default=120.0, gt=0, description="Wall-clock budget of one analysis: refused with 413 when its estimate "
        "exceeds it; a request running past it is answered 503 with Retry-After.",
    )
    MAX_HEAVY_REQUESTS: int = Field(
        default=2, ge=1, description="Heavy analyses computed at once; beyond it 503 with Retry-After (light "
        "requests are not counted and stay fast).",
    )
    ISOLATE: bool = Field(
        default_factory=lambda: sys.platform.startswith("linux"), description="Run each heavy analysis in a "
        "forked worker process (Linux): the time limit and a disconnect kill it, its memory is limited to "
        "MAX_REQUEST_MEMORY_MB (+256 MB), and light requests stay fast; false computes in the server's threads.",
    )
    LOG_LEVEL: Literal["debug", "info", "warning", "error"] = "info"
    DASK_SCHEDULER: str = Field(
        default="", description="Dask scheduler for jobs, e.g. tcp://host:8786; empty: an in-process cluster "
        "(worker threads in the server process, nothing to start)."
    )

    @model_validator(mode="after")
    def _check(self) -> Settings:
        if self.AUTH_MODE == "token" and len(self.API_TOKEN) < 16:
            raise ValueError("HILSTAB_AUTH_MODE=token needs HILSTAB_API_TOKEN of at least 16 characters")
        url = self.DATABASE_URL.strip()
        if url and not (url.startswith("sqlite") or url.startswith("postgresql")):
            raise ValueError(
                f"HILSTAB_DATABASE_URL must be a sqlite:/// or postgresql+psycopg:// URL, got {url.split(':')[0]!r}"
            )
        if url.startswith("postgresql://") or url.startswith("postgres://"):
            # psycopg 3 is the driver we ship; SQLAlchemy's bare postgresql:// means psycopg2
            self.DATABASE_URL = "postgresql+psycopg://" + url.split("://", 1)[1]
        return self

    @property
    def database_url(self) -> str:
        """The effective URL (the SQLite file in DATA_DIR when DATABASE_URL is empty)."""
        if self.DATABASE_URL.strip():
            return self.DATABASE_URL.strip()
        return f"sqlite:///{self.DATA_DIR / 'hilstab.sqlite3'}"

    @property
    def is_sqlite(self) -> bool:
        return self.database_url.startswith("sqlite")


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    """The process-wide settings (read once). Tests build their own ``Settings(...)``."""
    return Settings()
