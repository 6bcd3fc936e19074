"""A model and a measurement in different units are compared in the measurement's units.

Independent check: the same physical oscillator written once in m/N and once in mm/N (its
C scaled by 1000) must give the same figures against one measurement.
"""

from __future__ import annotations

import numpy as np

from app.engine.core.fdata import FrequencyData
from app.engine.core.statespace import StateSpace, response_unit_factor
from app.engine.identification.compare import compare
from app.engine.identification.fitmetrics import model_response_on


def _oscillator(length: str) -> StateSpace:
    scale = 1000.0 if length == "mm" else 1.0
    k, c, m = 3.0e5, 15.0, 1.0
    return StateSpace.from_arrays(
        [[0, 1], [-k / m, -c / m]], [[0], [1 / m]], [[scale, 0]],
        inputs=["w"], outputs=["y_t"], units={"length": length, "force": "N", "time": "s"},
    )


def test_unit_factor_against_hand_values() -> None:
    assert response_unit_factor({"length": "mm"}, {"length": "m"}) == 1e-3
    assert response_unit_factor({"length": "m"}, {"length": "mm"}) == 1e3
    assert response_unit_factor({"length": "m", "force": "kN"}, {"length": "m", "force": "N"}) == 1e-3


def test_model_in_mm_against_data_in_m_gives_the_physical_response() -> None:
    w = np.linspace(100.0, 1000.0, 50)
    k, c, m = 3.0e5, 15.0, 1.0
    g_m_per_N = 1.0 / (k - m * w**2 + 1j * c * w)  # the analytic response in m/N
    fd = FrequencyData(w, (("y_t", "w"),), g_m_per_N[None, :], units={"length": "m", "force": "N", "time": "s"})
    for length in ("m", "mm"):
        got = model_response_on(_oscillator(length), fd)[0]
        np.testing.assert_allclose(got, g_m_per_N, rtol=1e-10)
    res = compare(fd, [_oscillator("mm")]).to_dict()
    assert res["models"][0]["nrmse"] < 1e-9
