"""The /healthz latency under heavy load, with and without worker processes: ``python -m benchmarks.load``.

Starts a real server (uvicorn subprocess, temporary SQLite, 127.0.0.1 on a free port),
sends 20 identify calls at once (and keeps them coming for ``--seconds``) while a reader
polls ``/healthz`` every 20 ms, and prints
the p50/p99 of ``/healthz``, the heavy answers, and the peak RSS of the server alone and of
the server with its worker processes (a sum, so pages they share are counted twice). Run
once with ``HILSTAB_ISOLATE=true`` and once with ``false`` (the default does both)::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python -m benchmarks.load --slots 2 --repeat 2 --seconds 15

The load test (``tests/load/test_load.py``) runs the same burst and checks its answers; the
latency is a measurement, printed, not asserted (a shared machine's load moves it).

Measured 2026-12-15 on the shared 2-core machine at load average 10-11 (other engineers'
test runs), ``--slots 2 --repeat 2 --points 1000 --seconds 20 --orders 6,8,10``:

=================  ==============  ===============  ==========  ==========================
HILSTAB_ISOLATE    /healthz p50    /healthz p99     reads       peak RSS server (+workers)
=================  ==============  ===============  ==========  ==========================
true (nice +10)    10.6, 10.9 ms   125, 189 ms      457, 541    202 MB (549-553 MB)
true (nice 0)      22.0, 19.7 ms   157, 176 ms      307, 326    202 MB (547-548 MB)
false              28.5, 28.8 ms   230, 241 ms      267, 267    230-233 MB
=================  ==============  ===============  ==========  ==========================

At load average 7 (same command, ``--repeat 1``): isolated p50 12.6 ms, p99 102 ms, 499 reads,
7 identifications done; in the server's threads p50 17.4 ms, p99 218 ms, 363 reads, 12 done
(the workers' lower priority gives other processes on the machine their CPU first too).

On a machine that busy the p99 is the scheduler's (every runnable process waits for one of
two cores), not the GIL's; the worker processes' lower priority is what halves p50 there.
The idle p99 was 10-30 ms.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import httpx
import numpy as np
import psutil

REPO = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Burst:
    """What one burst measured."""

    heavy: list[httpx.Response]
    light_status: list[int]
    p50_ms: float
    p99_ms: float
    idle_p99_ms: float
    server_peak_mb: float
    total_peak_mb: float


@contextmanager
def server(data_dir: Path, isolate: bool, slots: int, budget_mb: int) -> Iterator[tuple[str, psutil.Process]]:
    """A live server with these settings; yields its URL and process."""
    from tests.live import free_port

    port = free_port()
    env = {**os.environ, "HILSTAB_DATA_DIR": str(data_dir), "HILSTAB_AUTO_UPGRADE": "true",
           "HILSTAB_SEED_ON_START": "false", "HILSTAB_MAX_HEAVY_REQUESTS": str(slots),
           "HILSTAB_MAX_REQUEST_MEMORY_MB": str(budget_mb), "HILSTAB_MAX_REQUEST_SECONDS": "30",
           "HILSTAB_ALLOWED_HOSTS": '["127.0.0.1"]', "HILSTAB_DATABASE_URL": "",
           "HILSTAB_ISOLATE": "true" if isolate else "false", "PYTHONPATH": str(REPO),
           "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS", "1")}
    proc = subprocess.Popen([sys.executable, "-m", "uvicorn", "--factory", "app.api.app:create_app", "--host",
                             "127.0.0.1", "--port", str(port), "--log-level", "warning"], env=env, cwd=REPO,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    base = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                if httpx.get(f"{base}/healthz", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline or proc.poll() is not None:
                raise RuntimeError("the server did not start")
            time.sleep(0.2)
        yield base, psutil.Process(proc.pid)
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _rss_mb(proc: psutil.Process) -> tuple[float, float]:
    """(server RSS, server + worker processes RSS) in MB."""
    own = proc.memory_info().rss
    total = own
    for child in proc.children(recursive=True):
        try:
            total += child.memory_info().rss
        except psutil.Error:
            pass  # a worker that ended between the listing and the read
    return own / 2**20, total / 2**20


def burst(base: str, proc: psutil.Process, n_heavy: int = 20, points: int = 300, duration_s: float = 0.0,
          orders: tuple[int, ...] = (2, 4, 6)) -> Burst:
    """``n_heavy`` identify calls at once with ``/healthz`` polled every 20 ms.

    ``duration_s`` > 0: each of the ``n_heavy`` clients keeps sending (1 s after a 503)
    until then, so the heavy slots stay busy and the reads sample a sustained load.
    """
    from tests.api.test_identification import measurement_body

    with httpx.Client(base_url=base, timeout=60) as c:
        r = c.post("/api/v1/measurements", json=measurement_body(points=points, name=f"load {time.time()}"))
        r.raise_for_status()
        mid = r.json()["id"]
        idle = []
        for _ in range(40):
            t0 = time.perf_counter()
            c.get("/healthz")
            idle.append(time.perf_counter() - t0)
            time.sleep(0.01)
    stop = threading.Event()
    latencies: list[float] = []
    light_status: list[int] = []
    peaks = [0.0, 0.0]

    def reader() -> None:
        with httpx.Client(base_url=base, timeout=10) as rc:
            while not stop.is_set():
                t = time.perf_counter()
                status = rc.get("/healthz").status_code
                latencies.append(time.perf_counter() - t)
                light_status.append(status)
                own, total = _rss_mb(proc)
                peaks[0], peaks[1] = max(peaks[0], own), max(peaks[1], total)
                time.sleep(0.02)

    def heavy(k: int) -> list[httpx.Response]:
        out = []
        end = time.monotonic() + duration_s
        with httpx.Client(base_url=base, timeout=120) as hc:
            while True:
                out.append(hc.post(f"/api/v1/measurements/{mid}/identify", json={"order": orders[k % len(orders)]}))
                if time.monotonic() >= end:
                    return out
                if out[-1].status_code == 503:
                    time.sleep(1.0)

    t = threading.Thread(target=reader)
    t.start()
    try:
        time.sleep(0.5)
        with ThreadPoolExecutor(n_heavy) as pool:
            answers = [r for rs in pool.map(heavy, range(n_heavy)) for r in rs]
        time.sleep(0.5)
    finally:
        stop.set()
        t.join()
    lat = np.asarray(latencies) * 1e3
    return Burst(answers, light_status, float(np.percentile(lat, 50)), float(np.percentile(lat, 99)),
                 float(np.percentile(idle, 99)) * 1e3, peaks[0], peaks[1])


def report(isolate: bool, b: Burst) -> str:
    statuses = sorted(r.status_code for r in b.heavy)
    counts = {s: statuses.count(s) for s in sorted(set(statuses))}
    return (f"HILSTAB_ISOLATE={str(isolate).lower():<5} /healthz p50 {b.p50_ms:6.1f} ms  p99 {b.p99_ms:6.1f} ms "
            f"(idle p99 {b.idle_p99_ms:5.1f} ms, {len(b.light_status)} reads)  peak RSS server {b.server_peak_mb:5.0f} MB, "
            f"with workers {b.total_peak_mb:5.0f} MB  heavy answers {counts}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--isolate", choices=["true", "false", "both"], default="both")
    parser.add_argument("--slots", type=int, default=2, help="HILSTAB_MAX_HEAVY_REQUESTS")
    parser.add_argument("--repeat", type=int, default=1, help="bursts per setting")
    parser.add_argument("--points", type=int, default=300, help="frequencies of the identified measurement")
    parser.add_argument("--seconds", type=float, default=15.0, help="sustain the heavy load this long")
    parser.add_argument("--orders", default="2,4,6", help="identification orders the clients ask for")
    args = parser.parse_args(argv)
    flags = [True, False] if args.isolate == "both" else [args.isolate == "true"]
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; {args.slots} heavy slots", flush=True)
    for flag in flags:
        with tempfile.TemporaryDirectory() as tmp, server(Path(tmp), flag, args.slots, 512) as (base, proc):
            for _ in range(args.repeat):
                print(report(flag, burst(base, proc, points=args.points, duration_s=args.seconds,
                                           orders=tuple(int(o) for o in args.orders.split(",")))), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
