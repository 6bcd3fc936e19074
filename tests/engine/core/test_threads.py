"""The engine's one BLAS-thread policy: limits apply inside the block and are restored after."""

from __future__ import annotations

import pytest
from threadpoolctl import threadpool_info

from app.engine.core.threads import LOOP_BLAS_THREADS, blas_threads, limit_blas_threads


def blas_limits() -> list[int]:
    return [int(p["num_threads"]) for p in threadpool_info() if p.get("user_api") == "blas"]


def test_the_block_runs_on_one_thread_and_the_limit_is_restored() -> None:
    before = blas_limits()
    assert before, "numpy's BLAS is loaded"
    with blas_threads():
        assert set(blas_limits()) == {LOOP_BLAS_THREADS}
    assert blas_limits() == before


def test_a_process_limit_nests_with_the_loop_limit() -> None:
    before = blas_limits()
    restore = limit_blas_threads(2)
    try:
        assert set(blas_limits()) <= {1, 2}  # a BLAS built for one thread stays at one
        with blas_threads():
            assert set(blas_limits()) == {1}
        assert set(blas_limits()) <= {1, 2}
    finally:
        restore()
    assert blas_limits() == before


def test_zero_or_none_changes_nothing_and_a_negative_limit_is_refused() -> None:
    before = blas_limits()
    with blas_threads(0):
        assert blas_limits() == before
    limit_blas_threads(None)()
    assert blas_limits() == before
    with pytest.raises(ValueError):
        limit_blas_threads(-1)



def test_threadpoolctl_is_called_in_one_place_only() -> None:
    """The policy lives in app.engine.core.threads; nothing else sets thread limits itself."""
    from pathlib import Path

    app_dir = Path(__file__).resolve().parents[3] / "app"
    others = [str(p.relative_to(app_dir)) for p in sorted(app_dir.rglob("*.py"))
              if "threadpool_limits" in p.read_text(encoding="utf-8") and p.name != "threads.py"]
    assert others == []


def test_every_blas_library_follows_the_limit() -> None:
    """numpy's and scipy's OpenBLAS both (the kept controller must know each library loaded)."""
    libs = [p for p in threadpool_info() if p.get("user_api") == "blas"]
    assert len({p["filepath"] for p in libs}) >= 2, "numpy and scipy each load their own OpenBLAS here"
    restore = limit_blas_threads(2)
    try:
        assert blas_limits() == [2] * len(libs)
        with blas_threads():
            assert blas_limits() == [1] * len(libs)
        assert blas_limits() == [2] * len(libs)
    finally:
        restore()
