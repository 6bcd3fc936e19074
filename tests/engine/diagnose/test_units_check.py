"""The units check before any comparison (issue 13): mm vs m, kN vs N, um, Hz vs rad/s, consistent units.

Data are generated from the 4-state model of eq. 5.20 with 1 % noise; the algorithm is told only
the declared units, never the true ones.
"""

from __future__ import annotations

import numpy as np

from app.engine.core.fdata import FrequencyData
from app.engine.core.statespace import StateSpace
from app.engine.diagnose import diagnose
from app.engine.identification.compare import compare
from app.engine.identification.units_check import units_check
from tests.engine.diagnose.diagnose_cases import CHANNELS, OMEGA, channel_matrix, eq520, noisy


def data(G: np.ndarray, seed: int, units: dict[str, str] | None = None, omega: np.ndarray = OMEGA,
         ) -> FrequencyData:
    """A noisy measurement of the response G, declared in ``units`` (SI when None)."""
    Gm, sigma = noisy(G, np.random.default_rng(seed))
    return FrequencyData(omega, CHANNELS, Gm, std=sigma, units={"length": "m", "force": "N", "time": "s",
                                                                **(units or {})})


def in_units(sys: StateSpace, units: dict[str, str]) -> StateSpace:
    """The same matrices declared in other units (a model written in mm/N, say)."""
    return StateSpace.from_arrays(sys.A, sys.B, sys.C, sys.D, sys.inputs, sys.outputs,
                                  {"length": "m", "force": "N", "time": "s", **units})


def test_mm_data_read_as_m_is_a_units_mismatch_not_an_effect() -> None:
    model_mm = in_units(eq520(), {"length": "mm"})     # the model's numbers are mm/N
    fd = data(channel_matrix(model_mm, OMEGA), 1)       # a CSV written from it, read as m/N
    uc = units_check(model_mm, fd).to_dict()
    assert uc["consistent"] is False and uc["factor"] == 1000.0 and uc["frequency_factor"] == 1.0
    assert uc["likely_measurement_units"] == {"length": "mm"}
    assert """--units '{"length": "mm"}'""" in uc["message"] and uc["message"].startswith("units mismatch")
    rep = diagnose(model_mm, [fd]).to_dict()
    assert rep["verdict"].startswith("units mismatch")
    assert rep["effects"] == [] and rep["augmented_model_id"] is None
    assert rep["units_check"]["factor"] == 1000.0
    # the fix: declared in mm, the same numbers agree with the model and nothing is left to explain
    fixed = data(channel_matrix(model_mm, OMEGA), 1, {"length": "mm"})
    rep = diagnose(model_mm, [fixed]).to_dict()
    assert rep["units_check"]["consistent"] is True
    assert rep["effects"] == [] and rep["verdict"].startswith("no effect")


def test_model_in_m_against_mm_data() -> None:
    fd = data(1e3 * channel_matrix(eq520(), OMEGA), 2)  # numbers in mm, declared m
    uc = units_check(eq520(), fd).to_dict()
    assert uc["consistent"] is False and uc["factor"] == 1000.0
    assert uc["likely_measurement_units"] == {"length": "mm"}
    assert {"force": "kN"} in uc["alternatives"]  # the same factor: said, not hidden
    assert uc["nrmse_as_declared"] > 0.99 and uc["nrmse_corrected"] < 0.05


def test_kn_data_read_as_n() -> None:
    model_kn = in_units(eq520(), {"force": "kN"})
    fd = data(channel_matrix(model_kn, OMEGA), 3)       # numbers in m/kN, declared m/N
    uc = units_check(model_kn, fd).to_dict()
    assert uc["consistent"] is False and uc["factor"] == 1000.0
    assert uc["likely_measurement_units"] == {"force": "kN"}
    assert """--units '{"force": "kN"}'""" in uc["fix"]


def test_um_and_a_model_declared_too_small() -> None:
    model_um = in_units(eq520(), {"length": "um"})
    uc = units_check(model_um, data(channel_matrix(model_um, OMEGA), 4)).to_dict()
    assert uc["factor"] == 1e6 and uc["likely_measurement_units"] == {"length": "um"}
    # data 1000 times smaller than an SI model: no measurement unit gives that, the model's do
    uc = units_check(eq520(), data(1e-3 * channel_matrix(eq520(), OMEGA), 5)).to_dict()
    assert uc["consistent"] is False and uc["factor"] == 1e-3
    assert uc["likely_measurement_units"] is None and uc["likely_model_units"] == {"length": "mm"}


def test_hz_read_as_rad_s() -> None:
    G = channel_matrix(eq520(), OMEGA)
    fd = data(G, 6, omega=OMEGA / (2 * np.pi))  # the values of G, on an axis in Hz labelled rad/s
    uc = units_check(eq520(), fd).to_dict()
    assert uc["consistent"] is False and uc["factor"] == 1.0
    np.testing.assert_allclose(uc["frequency_factor"], 2 * np.pi)
    assert "Hz read as rad/s" in uc["message"]
    rep = diagnose(eq520(), [fd]).to_dict()
    assert rep["verdict"].startswith("units mismatch") and rep["effects"] == []
    # the other way round
    fd = data(G, 7, omega=OMEGA * 2 * np.pi)
    uc = units_check(eq520(), fd).to_dict()
    np.testing.assert_allclose(uc["frequency_factor"], 1 / (2 * np.pi))


def test_consistent_units_and_physical_gains_are_not_flagged() -> None:
    G = channel_matrix(eq520(), OMEGA)
    for seed in range(3):
        uc = units_check(eq520(), data(G, 10 + seed)).to_dict()
        assert uc["consistent"] is True and uc["factor"] == 1.0 and uc["message"].startswith("units consistent")
    # a 30 % sensor gain is physics, not units: the diagnosis names it
    Gg = G.copy()
    Gg[[0, 1]] *= 1.3
    fd = data(Gg, 13)
    assert units_check(eq520(), fd).consistent
    rep = diagnose(eq520(), [fd], effects=["sensor_gain", "input_gain"]).to_dict()
    assert rep["units_check"]["consistent"] is True
    assert [e["kind"] for e in rep["effects"]] == ["sensor_gain"]
    # a gain of 1000 on one channel only is not a common units factor
    Gx = G.copy()
    Gx[0] *= 1000.0
    assert units_check(eq520(), data(Gx, 14)).consistent


def test_compare_reports_the_same_check() -> None:
    model_mm = in_units(eq520(), {"length": "mm"})
    fd = data(channel_matrix(model_mm, OMEGA), 15)
    res = compare(fd, [model_mm, eq520()], names=["mm", "si"]).to_dict()
    assert res["units_check"]["consistent"] is False and res["units_check"]["factor"] == 1000.0
    assert res["models"][0]["units_check"]["consistent"] is False
    assert res["models"][1]["units_check"]["consistent"] is True  # the SI model fits the numbers as read


def test_identification_states_the_units_it_was_fitted_in() -> None:
    from app.engine.identification.identify import identify

    fd = data(1e3 * channel_matrix(eq520(), OMEGA), 16, {"length": "mm"})
    res = identify(fd, 4)
    fit = res.fit_dict()
    assert fit["units"]["length"] == "mm" and res.model.units["length"] == "mm"
    assert fit["units_check"]["consistent"] is True and "mm/N" in fit["units_check"]["message"]
    # checked against a reference model in m/N, the identified model's data agree (1000 mm = 1 m)
    assert units_check(eq520(), fd).consistent
