"""Settings for CLI verbs: the HILSTAB_* environment, with errors as CliError (exit 2)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from app.cli.common import CliError

if TYPE_CHECKING:  # pydantic-settings is imported by the verbs that read settings (serve, db, seed)
    from app.config import Settings


def load_settings(**updates: Any) -> Settings:
    from pydantic import ValidationError

    from app.config import Settings

    try:
        settings = Settings(**updates)
    except ValidationError as exc:
        err = exc.errors()[0]
        where = ".".join(str(p) for p in err.get("loc", ())) or "settings"
        raise CliError(f"invalid configuration: {where}: {err.get('msg')} (check the HILSTAB_* variables)") from None
    return settings
