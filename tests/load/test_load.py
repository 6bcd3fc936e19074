"""A bounded loopback load test (issue 15): 20 concurrent heavy analyses and a stream of light reads.

A real server (uvicorn subprocess, temporary SQLite, 127.0.0.1 on a free port) with one
heavy slot, once with the analyses in worker processes (``HILSTAB_ISOLATE=true``, the
default) and once in the server's threads. Twenty identify calls are sent at once while a
reader polls ``/healthz`` (:func:`benchmarks.load.burst`): no 5xx other than 503 with
``Retry-After``, every heavy request answered (201, 413, 429 or 503 + Retry-After), every
read answered 200, and the peak RSS of the server (and of the server with its workers)
under the request budget times the slots plus a 600 MB margin (the interpreter, numpy,
cvxpy; a worker is a fork, so its shared pages are counted twice in the sum).

The ``/healthz`` p50/p99 and the RSS are printed (``pytest -s``), not asserted: a speed
figure on a shared, loaded machine is not a correctness check. ``python -m benchmarks.load``
measures them on both settings; see its docstring and docs/service.md for the figures.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import psutil
import pytest

from app.domains.kit import isolate
from benchmarks.load import burst, report, server

BUDGET_MB = 512
SLOTS = 1
MARGIN_MB = 600


@pytest.fixture(params=[True, False], ids=["isolated", "in-thread"])
def live(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[tuple[bool, str, psutil.Process]]:
    flag = bool(request.param)
    if flag and not isolate.supported():
        pytest.skip("worker processes need os.fork (Linux)")
    with server(tmp_path, flag, SLOTS, BUDGET_MB) as (base, proc):
        yield flag, base, proc


def test_heavy_load_no_5xx_every_request_answered_memory_bounded(live: tuple[bool, str, psutil.Process]) -> None:
    flag, base, proc = live
    b = burst(base, proc)
    print("\n" + report(flag, b))
    statuses = [r.status_code for r in b.heavy]
    assert set(statuses) <= {201, 413, 429, 503}, statuses
    assert 201 in statuses
    for r in b.heavy:
        if r.status_code in (429, 503):
            assert int(r.headers["retry-after"]) >= 1
            assert set(r.json()) == {"error", "detail", "field"}
    assert set(b.light_status) == {200} and len(b.light_status) >= 10
    assert b.server_peak_mb < BUDGET_MB * SLOTS + MARGIN_MB, f"peak RSS {b.server_peak_mb:.0f} MB"
    assert b.total_peak_mb < 2 * (BUDGET_MB * SLOTS + MARGIN_MB), f"with workers {b.total_peak_mb:.0f} MB"
    if flag:
        assert proc.children() == []  # every worker process was reaped
