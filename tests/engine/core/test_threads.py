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



def reference_limits(n: int) -> list[int]:
    """What a fresh threadpoolctl scan and limit give every loaded BLAS (a single-threaded build stays at 1)."""
    from threadpoolctl import threadpool_limits

    limiter = threadpool_limits(limits=n, user_api="blas")
    try:
        return blas_limits()
    finally:
        limiter.restore_original_limits()


def test_every_blas_library_follows_the_limit() -> None:
    """numpy's and scipy's OpenBLAS both, and any other loaded: as a fresh threadpoolctl limit sets them."""
    libs = [p for p in threadpool_info() if p.get("user_api") == "blas"]
    assert len({p["filepath"] for p in libs}) >= 2, "numpy and scipy each load their own OpenBLAS here"
    want2, want1 = reference_limits(2), reference_limits(1)
    assert want2.count(2) >= 2
    restore = limit_blas_threads(2)
    try:
        assert blas_limits() == want2
        with blas_threads():
            assert blas_limits() == want1
        assert blas_limits() == want2
    finally:
        restore()


def test_a_blas_library_loaded_after_the_first_limit_follows_too() -> None:
    """A library loaded after the engine's first limit (here by cvxpy's solvers; a fresh process) is limited too."""
    import os
    import subprocess
    import sys

    code = (
        "from threadpoolctl import threadpool_info, threadpool_limits\n"
        "from app.engine.core.threads import blas_threads, limit_blas_threads\n"
        "with blas_threads():\n"
        "    pass\n"
        "before = {p['filepath'] for p in threadpool_info() if p['user_api'] == 'blas'}\n"
        "import cvxpy  # noqa: F401\n"
        "import ctypes, numpy.linalg  # noqa: F401\n"
        "after = {p['filepath'] for p in threadpool_info() if p['user_api'] == 'blas'}\n"
        "assert after > before, (after, before)\n"
        "def counts():\n"
        "    return {p['filepath']: p['num_threads'] for p in threadpool_info() if p['user_api'] == 'blas'}\n"
        "ref = threadpool_limits(limits=2, user_api='blas'); want = counts(); ref.restore_original_limits()\n"
        "restore = limit_blas_threads(2)\n"
        "assert counts() == want, (counts(), want)\n"
        "restore()\n"
        "from app.engine.core import threads\n"  # the late library is a one-thread build: check it is known
        "known = {p['filepath'] for p in threads._blas_controller().info() if p['user_api'] == 'blas'}\n"
        "assert known == after, (known, after)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                          env={**os.environ, "OPENBLAS_NUM_THREADS": "1"})
    assert done.returncode == 0, done.stderr[-2000:]
