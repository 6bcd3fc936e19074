"""Model comparison (app.engine.identification.compare) pinned where the mutation run of
docs/testing.md found it unchecked: the channels kept, the band, the noise of the kept rows,
the parameter counts, the Bode overlay against closed forms, the units checks and the
refusals. The models are first-order systems whose responses are written down by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.engine.core.errors import InvalidParameterError, UnknownChannelError
from app.engine.core.fdata import FrequencyData
from app.engine.core.statespace import StateSpace
from app.engine.identification.compare import compare

W = np.linspace(1.0, 10.0, 10)
S = 1j * W
CHANNELS = (("y1", "u"), ("y2", "u"), ("y1", "v"))


def sys_a(units: dict[str, str] | None = None) -> StateSpace:
    """y1/u = 1 / (s + 1), y2/u = 1 / (s + 2)."""
    return StateSpace.from_arrays([[-1.0, 0.0], [0.0, -2.0]], [[1.0], [1.0]], [[1.0, 0.0], [0.0, 1.0]],
                                  inputs=["u"], outputs=["y1", "y2"], units=units)


def sys_b() -> StateSpace:
    """y1/u = 1 / (s + 3), y1/v = 2 / (s + 3)."""
    return StateSpace.from_arrays([[-3.0]], [[1.0, 2.0]], [[1.0]], inputs=["u", "v"], outputs=["y1"])


def measured() -> np.ndarray:
    return np.vstack([1.0 / (S + 1.5), 1.0 / (S + 2.5), 3.0 / (S + 3.5)])


def nrmse(meas: np.ndarray, g: np.ndarray) -> float:
    return float(np.sqrt(np.sum(np.abs(meas - g) ** 2) / np.sum(np.abs(meas) ** 2)))


def test_only_the_channels_every_model_shares_with_std_of_those_rows() -> None:
    y = measured()
    std = np.array([[0.01] * 10, [5.0] * 10, [7.0] * 10]) * np.linspace(1.0, 2.0, 10)
    fd = FrequencyData(W, CHANNELS, y, std=std, excitation_level=2.0)
    res = compare(fd, [sys_a(), sys_b()], n_params=[4, None])
    assert res.channels == (("y1", "u"),) and res.names == ("model 1", "model 2")
    np.testing.assert_array_equal(res.measured, y[:1])
    np.testing.assert_allclose(res.responses[0], (1.0 / (S + 1.0))[None, :], rtol=1e-12)
    np.testing.assert_allclose(res.responses[1], (1.0 / (S + 3.0))[None, :], rtol=1e-12)
    assert res.fits[0].nrmse == pytest.approx(nrmse(y[:1], 1 / (S + 1)), rel=1e-12)
    assert res.fits[1].nrmse == pytest.approx(nrmse(y[:1], 1 / (S + 3)), rel=1e-12)
    # the noise is the first row's std: chi2 = 2 sum |e / std|^2, with the count for AIC
    assert res.noise is not None and res.noise.source == "std"
    np.testing.assert_allclose(res.noise.sigma, std[:1], rtol=1e-12)
    chi2 = 2 * float(np.sum(np.abs((y[0] - 1 / (S + 1)) / std[0]) ** 2))
    assert res.fits[0].chi2 == pytest.approx(chi2, rel=1e-12)
    assert res.fits[0].aic == pytest.approx(chi2 + 8, rel=1e-12) and res.fits[1].aic is None
    assert res.n_params == (4, None)
    assert res.best() == "model 1"
    assert len(res.units_checks) == 2 and all(u.consistent for u in res.units_checks)
    # by default no parameter counts
    res = compare(fd, [sys_b(), sys_a()], names=["b", "a"])
    assert res.n_params == (None, None) and res.fits[0].aic is None and res.best() == "a"
    assert res.names == ("b", "a")


def test_coherence_rows_and_a_band_too_short_for_a_noise_estimate() -> None:
    y = measured()
    coh = np.vstack([np.full(10, 0.9), np.full(10, 0.2), np.full(10, 0.5)])
    fd = FrequencyData(W, CHANNELS, y, coherence=coh)
    # the two channels of sys_a, inside 2 .. 9 rad/s: 8 points, too few for the roughness
    res = compare(fd, [sys_a()], names=["a"], omega_min_rad_s=2.0, omega_max_rad_s=9.0)
    assert res.channels == (("y1", "u"), ("y2", "u"))
    np.testing.assert_array_equal(res.omega_rad_s, W[1:9])
    assert res.noise is None and res.fits[0].chi2 is None
    d = res.to_dict()
    assert d["noise_level"] is None and d["band_rad_s"] == [2.0, 9.0]
    # the full band: 10 points, the coherence of the kept rows scaled by the roughness
    res = compare(fd, [sys_a()], names=["a"])
    assert res.noise is not None and res.noise.source == "coherence" and res.noise.sigma.shape == (2, 10)
    n = res.noise.n_averages
    np.testing.assert_allclose(res.noise.sigma, np.abs(y[:2]) * np.sqrt((1 - coh[:2]) / (coh[:2] * n)), rtol=1e-12)
    assert res.to_dict()["noise_level"] == pytest.approx(res.noise.level, rel=1e-15)
    # outputs and inputs select as FrequencyData.select does
    res = compare(fd, [sys_b()], outputs=["y1"], inputs=["v"])
    assert res.channels == (("y1", "v"),)
    np.testing.assert_allclose(res.responses[0][0], 2.0 / (S + 3.0), rtol=1e-12)
    res = compare(fd, [sys_a()], outputs=["y2"])
    assert res.channels == (("y2", "u"),)
    np.testing.assert_allclose(res.responses[0][0], 1.0 / (S + 2.0), rtol=1e-12)
    res = compare(fd, [sys_a(), sys_b()], outputs=["y1"], omega_max_rad_s=5.0)
    assert res.channels == (("y1", "u"),) and res.omega_rad_s[-1] == 5.0


def test_bode_overlay_against_closed_forms() -> None:
    # measured: a pure delay of 0.5 s (phase -0.5 w rad, through -180 degrees); model: a zero
    # channel (-6000 dB at the 1e-300 floor)
    fd = FrequencyData(W, (("y1", "v"),), np.exp(-0.5j * W)[None, :])
    zero_v = StateSpace.from_arrays([[-3.0]], [[1.0, 0.0]], [[1.0]], inputs=["u", "v"], outputs=["y1"])
    res = compare(fd, [zero_v, sys_b()], names=["zero", "b"], n_params=[1, 3])
    d = res.to_dict()
    assert d["channels"] == [{"output": "y1", "input": "v"}]
    assert d["overlay"]["omega_rad_s"] == W.tolist()
    ch = d["overlay"]["channels"][0]
    assert (ch["output"], ch["input"]) == ("y1", "v")
    np.testing.assert_allclose(ch["measured"]["magnitude"], 1.0, rtol=1e-12)
    np.testing.assert_allclose(ch["measured"]["magnitude_db"], 0.0, atol=1e-12)
    np.testing.assert_allclose(ch["measured"]["phase_deg"], np.degrees(-0.5 * W), rtol=1e-12)
    assert [m["name"] for m in ch["models"]] == ["zero", "b"]
    assert ch["models"][0]["magnitude"] == [0.0] * 10 and ch["models"][0]["magnitude_db"] == [-6000.0] * 10
    g = 2.0 / (S + 3.0)
    np.testing.assert_allclose(ch["models"][1]["magnitude"], np.abs(g), rtol=1e-12)
    np.testing.assert_allclose(ch["models"][1]["magnitude_db"], 20 * np.log10(np.abs(g)), rtol=1e-12)
    np.testing.assert_allclose(ch["models"][1]["phase_deg"], -np.degrees(np.arctan(W / 3.0)), rtol=1e-12)
    assert d["best"] == "b" and d["noise_level"] is not None
    models = d["models"]
    assert [m["name"] for m in models] == ["zero", "b"] and [m["n_params"] for m in models] == [1, 3]
    assert models[0]["nrmse"] == pytest.approx(1.0, rel=1e-12)
    assert models[1]["nrmse"] == pytest.approx(nrmse(np.exp(-0.5j * W), g), rel=1e-12)
    assert models[1]["aic"] == pytest.approx(res.fits[1].aic, rel=1e-15)
    assert models[0]["units_check"] == res.units_checks[0].to_dict()
    assert models[1]["units_check"] == res.units_checks[1].to_dict()


def test_the_reported_units_check_is_the_first_that_disagrees() -> None:
    # the data are sys_a's response in m/N; the same matrices declared in mm/N are 1000 times too small
    y = np.vstack([1.0 / (S + 1.0), 1.0 / (S + 2.0)])
    fd = FrequencyData(W, CHANNELS[:2], y)
    si, mm = sys_a(), sys_a({"length": "mm"})
    res = compare(fd, [si, mm, si], names=["si", "mm", "si2"])
    np.testing.assert_allclose(res.responses[1], 1e-3 * y, rtol=1e-12)  # converted to the data's units
    d = res.to_dict()
    assert [m["units_check"]["consistent"] for m in d["models"]] == [True, False, True]
    assert d["units_check"] == d["models"][1]["units_check"] and d["units_check"]["factor"] == 1000.0
    d = compare(fd, [si, mm], names=["si", "mm"]).to_dict()
    assert d["units_check"]["consistent"] is False
    d = compare(fd, [mm, si], names=["mm", "si"]).to_dict()
    assert d["units_check"] == d["models"][0]["units_check"]
    d = compare(fd, [si], names=["si"]).to_dict()
    assert d["units_check"] == d["models"][0]["units_check"] and d["units_check"]["consistent"] is True
    assert d["best"] == "si"
    # without units checks (a result built without them) neither key appears
    r = compare(fd, [si], names=["si"])
    bare = type(r)(r.names, r.channels, r.omega_rad_s, r.fits, r.measured, r.responses, r.noise, r.n_params)
    bd = bare.to_dict()
    assert "units_check" not in bd and "units_check" not in bd["models"][0]


def test_best_is_the_lowest_overall_nrmse() -> None:
    fd = FrequencyData(W, CHANNELS[:1], (1.0 / (S + 2.1))[None, :])
    one = StateSpace.from_arrays([[-1.0]], [[1.0]], [[1.0]], inputs=["u"], outputs=["y1"])
    two = StateSpace.from_arrays([[-2.0]], [[1.0]], [[1.0]], inputs=["u"], outputs=["y1"])
    four = StateSpace.from_arrays([[-4.0]], [[1.0]], [[1.0]], inputs=["u"], outputs=["y1"])
    res = compare(fd, [one, two, four], names=["one", "two", "four"])
    e = [nrmse(fd.response, 1 / (S + p)) for p in (1.0, 2.0, 4.0)]
    assert [f.nrmse for f in res.fits] == pytest.approx(e, rel=1e-12)
    assert res.best() == "two" and int(np.argmin(e)) == 1


def test_refusals_name_the_field() -> None:
    fd = FrequencyData(W, CHANNELS, measured())
    with pytest.raises(InvalidParameterError) as e:
        compare(fd, [])
    assert e.value.field == "model_ids" and e.value.detail == "give at least one model to compare"
    with pytest.raises(InvalidParameterError) as e:
        compare(fd, [sys_a()], names=["a", "b"])
    assert e.value.field == "names" and e.value.detail == "2 names for 1 models"
    with pytest.raises(InvalidParameterError) as e:
        compare(fd, [sys_a(), sys_b()], n_params=[3])
    assert e.value.field == "n_params" and e.value.detail == "1 parameter counts for 2 models"
    other = StateSpace.from_arrays([[-1.0]], [[1.0]], [[1.0]], inputs=["q"], outputs=["z"])
    with pytest.raises(UnknownChannelError) as e:
        compare(fd, [sys_a(), other], names=["a", "other"])
    assert e.value.field == "model_ids"
    assert e.value.detail == ("other (outputs ['z'], inputs ['q']) shares no channel with the measurement "
                              "(['y1/u', 'y2/u', 'y1/v'])")
    only_v = StateSpace.from_arrays([[-1.0]], [[1.0]], [[1.0]], inputs=["v"], outputs=["y1"])
    only_y2 = StateSpace.from_arrays([[-1.0]], [[1.0]], [[1.0]], inputs=["u"], outputs=["y2"])
    with pytest.raises(UnknownChannelError) as e:
        compare(fd, [only_v, only_y2])
    assert e.value.field == "model_ids" and e.value.detail == "no measured channel is shared by all the models"
    # the measurement zero on the channels compared (not on every channel)
    y = measured()
    y[1] = 0.0
    fz = FrequencyData(W, CHANNELS, y)
    with pytest.raises(InvalidParameterError) as e:
        compare(fz, [only_y2], names=["y2 model"])
    assert e.value.field == "channels"
    assert e.value.detail == "the measurement is zero on the compared channels (y2 model)"
    with pytest.raises(InvalidParameterError) as e:
        compare(fz, [only_y2], outputs=["y2"])
    assert e.value.field == "channels"  # check_magnitudes: zero on every chosen channel
    assert math.isfinite(compare(fz, [sys_a()]).fits[0].nrmse)


def test_the_measurements_declared_units_carry_into_the_comparison() -> None:
    # data declared in mm/N holding sys_a's response in mm (1000 times its m/N numbers): the
    # SI model, converted to mm, fits exactly and its units agree
    y = 1000.0 * np.vstack([1.0 / (S + 1.0), 1.0 / (S + 2.0)])
    fd = FrequencyData(W, CHANNELS[:2], y, units={"length": "mm", "force": "N", "time": "s"})
    res = compare(fd, [sys_a()], names=["si"])
    np.testing.assert_allclose(res.responses[0], y, rtol=1e-12)
    assert res.fits[0].nrmse < 1e-12
    assert res.units_checks[0].consistent and res.units_checks[0].measurement_units["length"] == "mm"
