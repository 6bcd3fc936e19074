"""A real Dask cluster for tests: ``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from app.jobs.executor import Executor

DASK = Path(sys.executable).with_name("dask")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextmanager
def dask_cluster(logs: Path, workers: int = 2) -> Iterator[tuple[str, list[subprocess.Popen[bytes]]]]:
    """Start the scheduler and ``workers`` single-threaded workers (no nanny); stop them after.

    Yields the scheduler URL and the worker processes (a test may kill one).
    """
    port = free_port()
    url = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    procs: list[subprocess.Popen[bytes]] = []

    def start(args: list[str], name: str) -> subprocess.Popen[bytes]:
        out = open(logs / f"{name}.log", "wb")  # noqa: SIM115 - lives as long as the process
        p = subprocess.Popen([str(DASK), *args], stdout=out, stderr=subprocess.STDOUT, env=env,
                             start_new_session=True, cwd=str(logs))
        procs.append(p)
        return p

    start(["scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"], "scheduler")
    ws = [start(["worker", url, "--nthreads", "1", "--no-nanny", "--no-dashboard", "--host", "127.0.0.1",
                 "--name", f"w{i}"], f"worker{i}") for i in range(workers)]
    try:
        deadline = time.monotonic() + 90
        while True:
            ex = Executor(url)
            try:
                ex.client.wait_for_workers(workers, timeout=5)
                break
            except Exception:
                if time.monotonic() > deadline:
                    raise
            finally:
                ex.close()
        yield url, ws
    finally:
        for p in reversed(procs):  # workers first (no state to keep), then the scheduler
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL if p in ws else signal.SIGTERM)
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=10)
