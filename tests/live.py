"""A live server process for tests that need a real HTTP server (browsers, generated clients, the
README tour): start a command, wait for ``/healthz``, yield its URL, stop it.
"""

from __future__ import annotations

import socket
import subprocess
import time
import urllib.request
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path


def free_port() -> int:
    """A TCP port on 127.0.0.1 that is free now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextmanager
def running_server(argv: Sequence[str], port: int, env: Mapping[str, str], log_path: Path,
                   cwd: Path | None = None, timeout_s: float = 60.0) -> Iterator[str]:
    """Run ``argv`` (a server listening on 127.0.0.1:``port``) until the block ends.

    Yields ``http://127.0.0.1:PORT`` once ``/healthz`` answers 200; raises RuntimeError with
    the end of the server's log when it exits or does not answer within ``timeout_s``. The
    process is terminated (killed after 10 s) when the block ends.
    """
    url = f"http://127.0.0.1:{port}"
    log = open(log_path, "wb")  # noqa: SIM115 (closed below)
    proc = subprocess.Popen(list(argv), cwd=cwd, env=dict(env), stdout=log, stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + timeout_s
        while True:
            if proc.poll() is not None:
                raise RuntimeError(f"the server exited ({proc.returncode}): {log_path.read_text()[-2000:]}")
            try:
                with urllib.request.urlopen(f"{url}/healthz", timeout=2) as r:  # noqa: S310 (local URL)
                    if r.status == 200:
                        break
            except OSError:
                pass
            if time.monotonic() > deadline:
                raise RuntimeError(f"the server did not answer /healthz within {timeout_s:g} s: "
                                   f"{log_path.read_text()[-2000:]}")
            time.sleep(0.2)
        yield url
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        log.close()
