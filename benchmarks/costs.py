"""Measure the analyses' cost against their estimates: ``python -m benchmarks.costs [--quick]``.

For each analysis of :mod:`app.engine.core.cost` and a few sizes, runs the engine once
(after a warm-up at the smallest size), records the wall time and the peak of traced
allocations (``tracemalloc``: numpy's arrays and LAPACK workspaces are traced), and prints
them beside the estimate and the ratio measured / estimated. The estimators' constants are
the largest ratios seen here (a ratio above 1 means the estimate is low); the measurements
they come from are stated in :mod:`app.engine.core.cost`.
"""

from __future__ import annotations

import argparse
import sys
import time
import tracemalloc
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

from app.engine.core import cost
from app.engine.core.fdata import FrequencyData
from app.engine.core.frequency import frequency_response
from app.engine.core.statespace import StateSpace
from app.engine.core.threads import blas_threads
from benchmarks.bench_frequency import lightly_damped


def measured(fn: Callable[[], Any]) -> tuple[float, float]:
    """(seconds, peak MB of traced allocations) of one call."""
    tracemalloc.start()
    t0 = time.perf_counter()
    fn()
    seconds = time.perf_counter() - t0
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return seconds, peak / 2**20


def fd_of(sys_: StateSpace, points: int, noise: float = 0.01, seed: int = 0) -> FrequencyData:
    w = np.geomspace(30.0, 6000.0, points)
    g = frequency_response(sys_, w)
    rng = np.random.default_rng(seed)
    chans = [(o, i) for o in sys_.outputs for i in sys_.inputs]
    resp = np.array([g[k, j] for k in range(len(sys_.outputs)) for j in range(len(sys_.inputs))])
    resp = resp * (1 + noise * (rng.standard_normal(resp.shape) + 1j * rng.standard_normal(resp.shape)))
    return FrequencyData(w, tuple(chans), resp)


def scaled_seed_rig(factor: int) -> Any:
    from app.engine.structure.rig import RigDescription, load_preset

    doc = load_preset("seed-rig").to_dict()
    for s in doc["segments"]:
        s["elements"] = max(1, int(round(s["elements"] * factor)))
    return RigDescription.from_dict(doc)


def cases(quick: bool) -> Iterator[tuple[str, dict[str, Any], Callable[[], Any], cost.Cost]]:
    """(analysis, sizes, the engine call, the estimate) for each size."""
    from app.engine.core.frequency import response
    from app.engine.diagnose import diagnose
    from app.engine.identification.identify import identify
    from app.engine.stability.analysis import (
        model_root_locus_analysis,
        pd_optimum_analysis,
        rig_root_locus_analysis,
        stability_analysis,
    )
    from app.engine.structure.calibrate import calibrate
    from app.engine.structure.modal import reduce
    from app.engine.structure.rig import build_rig

    small = (20, 60) if quick else (20, 60, 150)
    for modes_ in small:
        s = lightly_damped(modes_)
        for f in (1000, 10000):
            yield ("frequency_response", {"n": s.n_states, "F": f},
                   lambda s=s, f=f: response(s, np.geomspace(10, 1e4, f)),
                   cost.frequency_response(s.n_states, f, 2, 2))
        yield ("stability", {"n": s.n_states}, lambda s=s: stability_analysis(s, "y_t", "w", None),
               cost.stability(s.n_states, 500, 0))
        pts = 100
        yield ("root_locus", {"n": s.n_states, "points": pts},
               lambda s=s, pts=pts: model_root_locus_analysis(s, "w", "y_t", 0.0, 1e-3, pts),
               cost.root_locus(s.n_states, pts))
        yield ("reduce", {"n": s.n_states}, lambda s=s: reduce(s, 2000.0, "balanced"),
               cost.reduce(s.n_states))
    for factor in ((1, 2) if quick else (1, 2, 3)):
        desc = scaled_seed_rig(factor)
        n = desc.n_states()
        yield ("rig_build", {"n": n}, lambda d=desc: build_rig(d), cost.rig_build(n))
        rig = build_rig(desc)
        yield ("rig_root_locus", {"n": n, "points": 50},
               lambda r=rig: rig_root_locus_analysis(r, points=50), cost.rig_root_locus(n, 50))
        yield ("pd_optimum", {"n": n, "points": 21}, lambda r=rig: pd_optimum_analysis(r, points=21),
               cost.pd_optimum(n, 21))
        target = rig.natural_frequencies_rad_s[:2]
        params = [{"path": "materials.steel.E_Pa", "lower": 1.9e11, "upper": 2.3e11}]
        yield ("calibrate", {"n": n, "evaluations": 30},
               lambda d=desc, t=target, p=params: calibrate(d, {"natural_frequencies_rad_s": t}, p,
                                                            max_evaluations=30),
               cost.calibrate(n, 30))
    truth = lightly_damped(3)
    for f in ((400, 2000) if quick else (400, 2000, 8000)):
        fd = fd_of(truth, f)
        for order in (6, 12):
            yield ("identify", {"order": order, "F": f, "channels": 4},
                   lambda fd=fd, o=order: identify(fd, o), cost.identify(order, f, 4))
        yield ("identify_auto", {"max_order": 12, "F": f, "channels": 4},
               lambda fd=fd: identify(fd, "auto", max_order=12), cost.identify(12, f, 4, auto=True))
    for modes_, f in ((3, 400), (10, 400), (10, 2000), (30, 400)) if quick else \
            ((3, 400), (10, 400), (10, 2000), (30, 400), (30, 4000), (60, 1000)):
        model = lightly_damped(modes_)
        fd = fd_of(model, f, seed=1)
        yield ("diagnose", {"n": model.n_states, "F": f, "channels": 4},
               lambda m=model, fd=fd: diagnose(m, [fd]), cost.diagnose(model.n_states, f, 4))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer and smaller sizes")
    parser.add_argument("only", nargs="*", help="analyses to run (all when none)")
    args = parser.parse_args(argv)
    print(f"{'analysis':<20} {'sizes':<34} {'s':>8} {'est s':>8} {'ratio':>6} {'MB':>8} {'est MB':>8} {'ratio':>6}")
    worst: dict[str, tuple[float, float]] = {}
    with blas_threads(1):
        for name, sizes, fn, est in cases(args.quick):
            if args.only and name not in args.only:
                continue
            try:
                if name not in worst:
                    fn()  # warm-up: imports and first-call caches are not the analysis's cost
                seconds, mb = measured(fn)
            except Exception as exc:  # noqa: BLE001 (a failed size is reported, the others still run)
                print(f"{name:<20} {sizes!s:<34} failed: {type(exc).__name__}: {exc}"[:160])
                continue
            rs, rm = seconds / est.seconds, mb / est.memory_mb
            w = worst.get(name, (0.0, 0.0))
            worst[name] = (max(w[0], rs), max(w[1], rm))
            print(f"{name:<20} {str(sizes):<34} {seconds:8.3f} {est.seconds:8.3f} {rs:6.2f} {mb:8.1f} "
                  f"{est.memory_mb:8.1f} {rm:6.2f}", flush=True)
    print("\nlargest ratio measured / estimated (time, memory):")
    for name, (rs, rm) in worst.items():
        print(f"  {name:<20} {rs:5.2f} {rm:5.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
