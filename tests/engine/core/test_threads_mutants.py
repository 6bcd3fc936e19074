"""The BLAS-thread policy: one kept controller, rebuilt after new imports; limits restored (mutation tests)."""

from __future__ import annotations

import sys
import types

import pytest
from threadpoolctl import ThreadpoolController, threadpool_info, threadpool_limits

from app.engine.core import threads


def blas_limits() -> list[int]:
    return [int(p["num_threads"]) for p in threadpool_info() if p.get("user_api") == "blas"]


def fresh_limits(n: int) -> list[int]:
    """What an independent threadpoolctl limit of n gives every loaded BLAS."""
    limiter = threadpool_limits(limits=n, user_api="blas")
    try:
        return blas_limits()
    finally:
        limiter.restore_original_limits()


def test_the_controller_is_kept_while_no_module_is_imported() -> None:
    first = threads._blas_controller()
    assert isinstance(first, ThreadpoolController)
    assert threads._blas_controller() is first
    assert threads._modules_seen == len(sys.modules)


def test_the_controller_is_made_again_after_an_import() -> None:
    first = threads._blas_controller()
    name = "_hilstab_threads_test_module"
    sys.modules[name] = types.ModuleType(name)
    try:
        second = threads._blas_controller()
        assert second is not first and threads._modules_seen == len(sys.modules)
        assert threads._blas_controller() is second
    finally:
        del sys.modules[name]


def test_a_limit_applies_to_the_blas_libraries_and_restores() -> None:
    before = blas_limits()
    want = fresh_limits(2)
    restore = threads.limit_blas_threads(2)
    try:
        assert blas_limits() == want
    finally:
        restore()
    assert blas_limits() == before
    with threads.blas_threads(2):
        assert blas_limits() == want
    assert blas_limits() == before


def test_the_default_block_limit_is_one_thread_and_an_error_still_restores() -> None:
    before = blas_limits()
    restore = threads.limit_blas_threads(2)
    try:
        mid = blas_limits()
        with pytest.raises(RuntimeError):
            with threads.blas_threads():
                assert set(blas_limits()) == {1}
                raise RuntimeError("inside")
        assert blas_limits() == mid
    finally:
        restore()
    assert blas_limits() == before


def test_no_limit_returns_a_no_op_and_negative_limits_are_refused() -> None:
    before = blas_limits()
    for limit in (0, None):
        restore = threads.limit_blas_threads(limit)
        assert callable(restore) and restore() is None
        assert blas_limits() == before
    for bad in (-1, -5):
        with pytest.raises(ValueError):
            threads.limit_blas_threads(bad)
    assert blas_limits() == before


def test_a_negative_limit_is_named_in_the_refusal() -> None:
    with pytest.raises(ValueError) as exc:
        threads.limit_blas_threads(-3)
    assert "-3" in str(exc.value)


def test_only_blas_libraries_are_limited_not_openmp() -> None:
    """The policy is BLAS threads: an OpenMP runtime in the process keeps its own setting (fresh process)."""
    import ctypes.util
    import os
    import subprocess

    if ctypes.util.find_library("gomp") is None:
        pytest.skip("no OpenMP runtime (libgomp) on this machine to load")
    code = (
        "import ctypes, ctypes.util\n"
        "ctypes.CDLL(ctypes.util.find_library('gomp'))\n"
        "from threadpoolctl import threadpool_info\n"
        "from app.engine.core.threads import limit_blas_threads\n"
        "def omp():\n"
        "    return [p['num_threads'] for p in threadpool_info() if p['user_api'] == 'openmp']\n"
        "before = omp()\n"
        "assert before and before != [1], before\n"
        "restore = limit_blas_threads(1)\n"
        "assert omp() == before, (omp(), before)\n"
        "restore()\n"
    )
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "3"}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=env)
    assert done.returncode == 0, done.stderr[-2000:]
