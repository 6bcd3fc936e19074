"""Discrete-time controllers: sampling and simulation, hilstab vs python-control.

A 20-state controller (10 lightly damped modes, 4 measurements, 1 control) is sampled at
10 kHz by ZOH and Tustin (``control.sample_system``), and a 4-state one is simulated over
20,000 samples (``control.forced_response`` on the sampled system); the discrepancy is
the largest relative difference of the frequency responses, and of the outputs.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from app.engine.synthesis.discrete import discretize
from benchmarks import Case


def _controller(n_modes: int, seed: int = 16) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    wn = np.sort(rng.uniform(100.0, 3000.0, n_modes))
    zeta = rng.uniform(0.05, 0.3, n_modes)
    n = 2 * n_modes
    A = np.zeros((n, n))
    for k in range(n_modes):
        A[2 * k, 2 * k + 1] = wn[k]
        A[2 * k + 1, 2 * k] = -wn[k]
        A[2 * k + 1, 2 * k + 1] = -2 * zeta[k] * wn[k]
    return A, rng.standard_normal((n, 4)), rng.standard_normal((1, n)), rng.standard_normal((1, 4))


def cases() -> Iterator[Case]:
    import control

    T = 1e-4
    A, B, C, D = _controller(10)
    w = np.geomspace(10.0, 0.9 * np.pi / T, 200)
    for method, pc_method in (("zoh", "zoh"), ("tustin", "bilinear")):
        def ours(method: str = method) -> np.ndarray:
            return discretize(A, B, C, D, T, method).frequency_response(w)

        def reference(pc_method: str = pc_method) -> np.ndarray:
            sd = control.sample_system(control.ss(A, B, C, D), T, method=pc_method)
            return np.asarray(sd(np.exp(1j * w * T)))

        yield Case(f"sample a 20-state controller ({method}) + 200-point response", ours, reference,
                   "python-control " + control.__version__,
                   lambda a, b: float(np.max(np.abs(a - b)) / np.max(np.abs(b))), repeat=5)

    A4, B4, C4, D4 = _controller(2)
    dc = discretize(A4, B4, C4, D4, T, "zoh")
    y = np.random.default_rng(1).standard_normal((20_000, 4))
    sd = control.ss(dc.A, dc.B, dc.C, dc.D, T)

    def sim_ours() -> np.ndarray:
        return dc.simulate(y)[:, 0]

    def sim_ref() -> np.ndarray:
        return np.asarray(control.forced_response(sd, U=y.T).outputs).ravel()

    yield Case("simulate a 4-state controller over 20,000 samples", sim_ours, sim_ref,
               "python-control " + control.__version__,
               lambda a, b: float(np.max(np.abs(a - b)) / np.max(np.abs(b))), repeat=3)
