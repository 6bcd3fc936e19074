"""Page limits of list endpoints (``HILSTAB_MAX_PAGE_SIZE``)."""

from __future__ import annotations

from app.config import Settings
from app.domains.errors import InvalidRequestError


def check_limit(limit: int, settings: Settings) -> None:
    """422 naming ``limit`` when a page larger than ``HILSTAB_MAX_PAGE_SIZE`` is asked for."""
    if limit > settings.MAX_PAGE_SIZE:
        raise InvalidRequestError(f"limit must be at most {settings.MAX_PAGE_SIZE}", field="limit")
