"""Jobs on Dask (issue 14): robust b_max, worker speed-up, milling charts.

* robust b_max, 1000 samples of the 186-state seed rig (E of aluminium normal 3 %, K_D of
  actuator 1 uniform +-10 %), in-process (the default executor: one worker, a thread per
  core); samples/s = 1000 / time. No library does this; the second case times the
  generic path (``build_rig`` + ``bmax.b_max``) on the same 50 samples as the reference,
  the discrepancy is the largest relative difference of the b_max values.
* speed-up from 1 to 2 Dask worker processes (one thread each) on 400 samples: the
  reference column is the 1-worker run, so "ratio" is the speed-up.
* milling chart of the Insperger-Stepan 1-DOF benchmark, 200 speeds 4500-24000 rpm, depth
  limits to 0.5 %, at 5 % immersion and in slotting (down milling); the reference column
  forms the 200 monodromy matrices once (the matrices alone, no eigenvalues), so the
  ratio says how many matrix-formation times the whole chart costs.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np

from app.engine.stability.bmax import b_max
from app.engine.stability.delay import single_mode
from app.engine.stability.milling import MillingSetup
from app.engine.stability.semidiscretisation import (
    _Batch,
    milling_chart,
    milling_plant,
    step_force_matrices,
    steps_for,
)
from app.engine.structure.rig import build_rig, load_preset, with_parameters
from app.jobs.executor import Executor
from app.jobs.kinds import RobustWork, robust_work
from app.jobs.runner import run_work
from benchmarks import Case

PARAMS = {"parameters": {"materials.aluminium.E_Pa": {"dist": "normal", "mean": 7.17e10, "std": 2.15e9},
                         "actuators[0].kd_Ns_per_m": {"dist": "uniform", "low": 151.25, "high": 184.87}},
          "seed": 1}


def _work(samples: int) -> RobustWork:
    return robust_work(load_preset("seed-rig"), {**PARAMS, "samples": samples})


def _generic(work: RobustWork, n: int) -> list[float]:
    desc = work.problem.sampler.desc
    vals = work.problem.values(0, n)
    paths = work.problem.sampler.paths
    return [b_max(build_rig(with_parameters(desc, dict(zip(paths, map(float, v), strict=True)))).model).b_max
            for v in vals]


def _fast(work: RobustWork, n: int) -> list[float]:
    return [r.b_max for r in work.problem.run_chunk(0, n)]


def _rel(a: list[float], b: list[float]) -> float:
    x, y = np.asarray(a), np.asarray(b)
    return float(np.max(np.abs(x - y) / np.abs(y)))


def _form_once(sys: Any, setup: MillingSetup, speeds: np.ndarray, depth: float) -> int:
    plant = milling_plant(sys, ("x", "F"))
    tau = 60.0 / (setup.teeth * speeds)
    ms = steps_for(plant, tau)
    count = 0
    for m in np.unique(ms):
        idx = np.flatnonzero(ms == m)
        batch = _Batch(plant, step_force_matrices(setup, int(m), plant.directions), tau[idx])
        count += batch.monodromy(np.full(idx.size, depth)).shape[0]
    return count


def cases() -> Iterator[Case]:
    work = _work(1000)
    local = Executor()
    yield Case("robust b_max, 1000 samples, 186-state seed rig, in-process", lambda: run_work(work, local),
               repeat=1)
    small = _work(50)
    yield Case("robust b_max fast path, 50 samples (vs build_rig + b_max)", lambda: _fast(small, 50),
               reference=lambda: _generic(small, 50), reference_name="build_rig + b_max", compare=_rel, repeat=1)
    local.close()

    w400 = _work(400)
    one = Executor(workers=1, threads_per_worker=1, processes=True)
    two = Executor(workers=2, threads_per_worker=1, processes=True)
    yield Case("robust b_max, 400 samples, 2 Dask worker processes", lambda: run_work(w400, two),
               reference=lambda: run_work(w400, one), reference_name="1 Dask worker process",
               compare=lambda a, b: 0.0 if a == b else 1.0, repeat=1)
    one.close()
    two.close()

    sys = single_mode(0.03993, 922 * 2 * np.pi, 0.011, units={"length": "m", "force": "N", "time": "s"})
    speeds = np.linspace(4500, 24000, 200)
    for immersion, label in ((0.05, "5 % immersion"), (1.0, "slotting")):
        setup = MillingSetup(2, 6e8, 1 / 3, immersion, "down")
        yield Case(f"milling chart 1-DOF benchmark, {label}, 200 speeds to 0.5 %",
                   lambda setup=setup: milling_chart(sys, setup, ("x", "F"), None, (4500, 24000), 200, 0.005),
                   reference=lambda setup=setup: _form_once(sys, setup, speeds, 1e-3),
                   reference_name="form the 200 monodromy matrices once", repeat=1)
