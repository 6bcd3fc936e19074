"""The Dask executor: a real scheduler and two worker processes, worker loss, cancellation,
results bit-identical whatever the cluster."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from collections.abc import Iterator

import pytest

from app.engine.core.errors import InvalidParameterError
from app.engine.structure.rig import RigDescription
from app.jobs.executor import Executor, JobCancelled
from app.jobs.kinds import RobustWork, robust_work, run_chunk
from app.jobs.runner import chunks, run_work
from tests.helpers import small_rig_doc
from tests.jobs.cluster import dask_cluster

PARAMS = {"parameters": {"materials.steel.E_Pa": {"dist": "normal", "mean": 2.1e11, "std": 6e9},
                         "actuators[0].kd_Ns_per_m": {"dist": "uniform", "low": 20.0, "high": 40.0}},
          "seed": 5}


def work(samples: int, chunk: int = 10) -> RobustWork:
    w = robust_work(RigDescription.from_dict(small_rig_doc()), {**PARAMS, "samples": samples})
    return RobustWork(w.problem, chunk=chunk)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, list[subprocess.Popen[bytes]]]]:
    """``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1 (stopped afterwards)."""
    with dask_cluster(tmp_path_factory.mktemp("dask")) as c:
        yield c


def test_cluster_result_is_bit_identical_and_survives_a_dead_worker(cluster):
    url, workers = cluster
    w = work(100)
    local = Executor(threads_per_worker=1)  # in-process: one worker, one thread
    try:
        ref = run_work(w, local)
    finally:
        local.close()
    remote = Executor(url)
    killed: list[int] = []

    def progress(p):
        if p.stage == "samples" and p.done > 0 and not killed:
            os.kill(workers[0].pid, signal.SIGKILL)  # one worker dies mid-job
            killed.append(p.done)

    try:
        assert remote.describe()["workers"] == 2
        got = run_work(w, remote, on_progress=progress)
        assert killed and killed[0] < w.size
        workers[0].wait(timeout=10)
        deadline = time.monotonic() + 30  # the scheduler notices the closed connection
        while remote.describe()["workers"] != 1 and time.monotonic() < deadline:
            time.sleep(0.2)
        assert remote.describe()["workers"] == 1  # finished on the other one
    finally:
        remote.close()
    assert got == ref  # every number, bit for bit
    assert [r[-3] for r in got["samples_table"]["rows"]] == [r[-3] for r in ref["samples_table"]["rows"]]


def test_two_in_process_workers_give_the_same_bits():
    w = work(40)
    one = Executor(workers=1, threads_per_worker=1)
    two = Executor(workers=2, threads_per_worker=1)
    try:
        assert run_work(w, one) == run_work(w, two)
    finally:
        one.close()
        two.close()


def test_cancel_stops_within_seconds():
    w = work(2000, chunk=10)
    ex = Executor()
    asked: list[float] = []

    def cancelled() -> bool:
        return bool(asked)

    def progress(p):
        if p.stage == "samples" and p.done > 0 and not asked:
            asked.append(time.monotonic())

    try:
        with pytest.raises(JobCancelled):
            run_work(w, ex, on_progress=progress, cancelled=cancelled)
        assert time.monotonic() - asked[0] < 5.0
    finally:
        ex.close()


def test_a_failing_chunk_fails_the_run():
    w = robust_work(RigDescription.from_dict(small_rig_doc()),
                    {"parameters": {"materials.steel.E_Pa": {"dist": "uniform", "low": -2.0, "high": -1.0}},
                     "samples": 20, "seed": 1})
    ex = Executor()
    try:
        with pytest.raises(InvalidParameterError, match="fewer than two samples"):
            run_work(w, ex)  # every sample has a negative modulus: the summary refuses
        with pytest.raises(ZeroDivisionError):
            ex.map_chunks(_divide, [(1, 1), (1, 0)])
    finally:
        ex.close()
    assert chunks(25, 10) == [(0, 10), (10, 20), (20, 25)]
    assert run_chunk(work(3, 3), 0, 3)[0].status == "ok"


def _divide(a: int, b: int) -> float:
    return a / b
