"""Identification: hilstab ``identify`` vs scikit-rf's ``VectorFitting`` on the same data.

The data: a four-mode 2 x 2 structure (204, 546, 1503, 2400 rad/s; zeta 0.012-0.03;
rank-one modal residues), 1000 log-spaced frequencies over 100-3000 rad/s, 1 % complex
relative noise. hilstab fits order 8 (8 states). scikit-rf fits the same 2 x 2 matrix
(as a Network in Hz) with 4 complex starting pole pairs, no constant, no proportional
term: common poles but full-rank residues, so its state-space realisation has 16 states
(poles x inputs) and no nonlinear refinement.

The "max rel diff" column holds NRMSE(scikit-rf) / NRMSE(hilstab) on the data: above 1,
hilstab's model is closer to the measurement. The noise alone gives NRMSE 0.010.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator

import numpy as np

from app.engine.core.fdata import FrequencyData
from app.engine.core.frequency import frequency_response
from app.engine.core.statespace import StateSpace
from app.engine.identification.identify import identify
from benchmarks import Case

WN = [204.0, 546.0, 1503.0, 2400.0]
ZETA = [0.03, 0.012, 0.02, 0.015]
PHI_OUT = np.array([[1.0, 0.6, -0.8, 0.4], [0.5, -1.0, 0.7, 0.9]])
PHI_IN = 1e4 * np.array([[1.0, 0.3, 0.5, -0.6], [0.4, 1.2, -0.9, 0.7]])


def four_mode() -> StateSpace:
    n = len(WN)
    A = np.zeros((2 * n, 2 * n))
    B = np.zeros((2 * n, 2))
    C = np.zeros((2, 2 * n))
    for k in range(n):
        A[2 * k, 2 * k + 1] = 1.0
        A[2 * k + 1, 2 * k] = -WN[k] ** 2
        A[2 * k + 1, 2 * k + 1] = -2 * ZETA[k] * WN[k]
        B[2 * k + 1] = PHI_IN[:, k]
        C[:, 2 * k] = PHI_OUT[:, k]
    return StateSpace.from_arrays(A, B, C, inputs=["u", "w"], outputs=["y_a", "y_t"])


def measured(points: int = 1000, level: float = 0.01, seed: int = 0) -> FrequencyData:
    w = np.logspace(np.log10(100.0), np.log10(3000.0), points)
    g = frequency_response(four_mode(), w).reshape(4, points)
    rng = np.random.default_rng(seed)
    e = level * np.abs(g) * (rng.standard_normal(g.shape) + 1j * rng.standard_normal(g.shape)) / np.sqrt(2)
    return FrequencyData(w, (("y_a", "u"), ("y_a", "w"), ("y_t", "u"), ("y_t", "w")), g + e)


def _nrmse(fd: FrequencyData, model: np.ndarray) -> float:
    return float(np.sqrt(np.sum(np.abs(fd.response - model) ** 2) / np.sum(np.abs(fd.response) ** 2)))


def cases() -> Iterator[Case]:
    fd = measured()

    def ours() -> float:
        return float(identify(fd, 8).fit.nrmse)

    reference = None
    name = "scikit-rf VectorFitting"
    try:
        import skrf
        from skrf.vectorFitting import VectorFitting

        logging.getLogger("skrf").setLevel(logging.ERROR)
        f_hz = fd.omega_rad_s / (2 * np.pi)
        s = fd.response.reshape(2, 2, -1).transpose(2, 0, 1)  # (F, outputs, inputs)
        net = skrf.Network(frequency=skrf.Frequency.from_f(f_hz, unit="hz"), s=s)
        name = f"scikit-rf {skrf.__version__} VectorFitting"

        def reference() -> float:
            vf = VectorFitting(net)
            vf.vector_fit(n_poles_real=0, n_poles_cmplx=4, init_pole_spacing="log", fit_constant=False,
                          fit_proportional=False, enforce_dc=False)
            model = np.array([[vf.get_model_response(i, j, f_hz) for j in range(2)] for i in range(2)])
            return _nrmse(fd, model.reshape(4, -1))
    except ImportError:  # scikit-rf is a dev dependency; without it, our row alone
        pass

    yield Case(
        "identify order 8, 2x2 channels, 1000 frequencies (NRMSE ratio ref/ours)", ours, reference, name,
        (lambda a, b: b / a) if reference is not None else None, repeat=3,
    )

    fd4 = measured(points=400)
    yield Case("identify order 'auto' (1..10), 2x2, 400 frequencies", lambda: identify(fd4, "auto", max_order=10).order,
               repeat=1)
