"""Frequency response of a large lightly damped model: hilstab vs ``control.frequency_response``.

The model is 100 lightly damped modes (200 states, zeta 0.002-0.05, 50-5000 rad/s) in a
dense well-conditioned realisation, 2 inputs and 2 outputs, evaluated at 10,000
log-spaced frequencies. python-control (with slycot installed) is given the same
``StateSpace`` and the same grid.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from app.engine.core import frequency
from app.engine.core.statespace import StateSpace
from benchmarks import Case


def lightly_damped(n_modes: int, seed: int = 0) -> StateSpace:
    rng = np.random.default_rng(seed)
    wn = np.sort(rng.uniform(50.0, 5000.0, n_modes))
    zeta = rng.uniform(0.002, 0.05, n_modes)
    n = 2 * n_modes
    A = np.zeros((n, n))
    for k in range(n_modes):
        A[2 * k, 2 * k + 1] = wn[k]
        A[2 * k + 1, 2 * k] = -wn[k]
        A[2 * k + 1, 2 * k + 1] = -2 * zeta[k] * wn[k]
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    return StateSpace.from_arrays(Q @ A @ Q.T, Q @ rng.standard_normal((n, 2)), rng.standard_normal((2, n)) @ Q.T,
                                  None, ["u", "w"], ["y_a", "y_t"])


def _max_rel_diff(ours: np.ndarray, ref: np.ndarray) -> float:
    return float(np.max(np.abs(ours - ref)) / np.max(np.abs(ref)))


def cases() -> Iterator[Case]:
    import control

    for n_modes, points in ((100, 10_000), (20, 1_000)):
        sys_ = lightly_damped(n_modes)
        omega = np.logspace(1, 4, points)
        ctrl_sys = sys_.to_control()

        def ours(sys_: StateSpace = sys_, omega: np.ndarray = omega) -> np.ndarray:
            return frequency.frequency_response(sys_, omega)

        def reference(ctrl_sys: object = ctrl_sys, omega: np.ndarray = omega) -> np.ndarray:
            resp = control.frequency_response(ctrl_sys, omega)
            return np.asarray(resp.complex).reshape(2, 2, -1)

        yield Case(
            f"FRF {2 * n_modes} states x {points:,} frequencies",
            ours, reference, "python-control " + control.__version__, _max_rel_diff,
            repeat=3 if n_modes >= 100 else 5,
        )
        ev = frequency.evaluator(sys_)

        def evaluate(ev: frequency.FrequencyEvaluator = ev, omega: np.ndarray = omega) -> np.ndarray:
            return ev.at(omega)

        yield Case(f"FRF {2 * n_modes} states x {points:,}, decomposed once ({ev.method})", evaluate, repeat=3)
