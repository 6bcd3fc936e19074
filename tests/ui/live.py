"""A live hilstab server (uvicorn subprocess on SQLite) and Debian's Chromium for browser tests.

Used by ``tests/ui`` and ``benchmarks/bench_ui.py``. The server runs on a free
127.0.0.1 port with its own data directory; Chromium is the system package
(``apt-get install chromium``) launched by its path, since no browser can be downloaded
here. Playwright's Python wheel brings its own driver.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.request
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

CHROMIUM = os.environ.get("HILSTAB_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
REPO = Path(__file__).resolve().parents[2]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextmanager
def live_server(data_dir: Path, timeout_s: float = 60.0, **settings: str) -> Iterator[str]:
    """Serve the app on a free port; yields its base URL (``http://127.0.0.1:PORT``).

    ``settings``: more ``HILSTAB_*`` environment (``AUTH_MODE="token"``...).
    """
    port = free_port()
    env = {**os.environ, "HILSTAB_DATA_DIR": str(data_dir), "HILSTAB_AUTO_UPGRADE": "true",
           "HILSTAB_DATABASE_URL": "", "HILSTAB_AUTH_MODE": "none", "PYTHONPATH": str(REPO),
           **{f"HILSTAB_{k}": v for k, v in settings.items()}}
    log = open(data_dir / "server.log", "wb")  # noqa: SIM115 (closed below)
    proc = subprocess.Popen(
        [sys.executable, "-m", "uvicorn", "--factory", "app.api.app:create_app", "--host", "127.0.0.1",
         "--port", str(port), "--log-level", "warning"], cwd=REPO, env=env, stdout=log, stderr=subprocess.STDOUT)
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + timeout_s
        while True:
            if proc.poll() is not None:
                raise RuntimeError(f"the server exited ({proc.returncode}): {(data_dir / 'server.log').read_text()[-2000:]}")
            try:
                with urllib.request.urlopen(f"{base}/healthz", timeout=2) as r:  # noqa: S310 (local URL)
                    if r.status == 200:
                        break
            except OSError:
                pass
            if time.monotonic() > deadline:
                raise RuntimeError(f"the server did not answer within {timeout_s} s")
            time.sleep(0.2)
        yield base
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        log.close()


def chromium_available() -> bool:
    return Path(CHROMIUM).is_file() or shutil.which(CHROMIUM) is not None
