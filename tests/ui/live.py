"""A live hilstab server (uvicorn subprocess on SQLite) and Debian's Chromium for browser tests.

Used by ``tests/ui`` and ``benchmarks/bench_ui.py``. The server runs on a free
127.0.0.1 port with its own data directory; Chromium is the system package
(``apt-get install chromium``) launched by its path, since no browser can be downloaded
here. Playwright's Python wheel brings its own driver.
"""

from __future__ import annotations

import os
import shutil
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from tests.live import free_port, running_server

CHROMIUM = os.environ.get("HILSTAB_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
REPO = Path(__file__).resolve().parents[2]


@contextmanager
def live_server(data_dir: Path, timeout_s: float = 60.0, **settings: str) -> Iterator[str]:
    """Serve the app on a free port; yields its base URL (``http://127.0.0.1:PORT``).

    ``settings``: more ``HILSTAB_*`` environment (``AUTH_MODE="token"``...).
    """
    port = free_port()
    env = {**os.environ, "HILSTAB_DATA_DIR": str(data_dir), "HILSTAB_AUTO_UPGRADE": "true",
           "HILSTAB_DATABASE_URL": "", "HILSTAB_AUTH_MODE": "none", "PYTHONPATH": str(REPO),
           **{f"HILSTAB_{k}": v for k, v in settings.items()}}
    argv = [sys.executable, "-m", "uvicorn", "--factory", "app.api.app:create_app", "--host", "127.0.0.1",
            "--port", str(port), "--log-level", "warning"]
    with running_server(argv, port, env, data_dir / "server.log", cwd=REPO, timeout_s=timeout_s) as base:
        yield base


def chromium_available() -> bool:
    return Path(CHROMIUM).is_file() or shutil.which(CHROMIUM) is not None
