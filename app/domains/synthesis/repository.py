"""SQL for controllers."""

from __future__ import annotations

from app.db.tables import Controller
from app.domains.kit.repository import Repository

#: Stored controllers (nothing is derived from a controller, so a delete is never refused).
CONTROLLERS: Repository[Controller] = Repository(Controller, "controller")
