"""Fit figures (app.engine.identification.fitmetrics) pinned against hand computation:
the cases the mutation run of docs/testing.md found unchecked (the dB floor, per-channel
means, empty channels, the degrees of freedom, the RSS floor of AIC, unit conversion)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from app.engine.core.errors import DimensionMismatchError, NonFiniteError, UnknownChannelError
from app.engine.core.fdata import FrequencyData
from app.engine.core.frequency import direct_response
from app.engine.core.statespace import StateSpace
from app.engine.identification.fitmetrics import (
    ChannelFit,
    FitMetrics,
    fit_metrics,
    model_response_on,
    shared_channels,
)


def one_channel(y: list[complex]) -> FrequencyData:
    w = np.arange(1.0, len(y) + 1.0)
    return FrequencyData(w, (("y", "u"),), np.array([y], dtype=complex))


def test_to_dict_maps_each_figure_and_nulls_the_non_finite() -> None:
    c = ChannelFit("y", "u", nrmse=0.1, fit_percent=-math.inf, db_rms=0.3, phase_rms_deg=0.4)
    assert c.to_dict() == {"output": "y", "input": "u", "nrmse": 0.1, "fit_percent": None,
                           "db_rms": 0.3, "phase_rms_deg": 0.4}
    c2 = ChannelFit("a", "b", nrmse=math.inf, fit_percent=0.2, db_rms=math.nan, phase_rms_deg=math.inf)
    assert c2.to_dict() == {"output": "a", "input": "b", "nrmse": None, "fit_percent": 0.2,
                            "db_rms": None, "phase_rms_deg": None}
    m = FitMetrics(nrmse=1.0, fit_percent=2.0, db_rms=3.0, phase_rms_deg=4.0, per_channel=(c,),
                   n_data=12, n_params=5, aic=6.0, bic=7.0, chi2=8.0, chi2_per_dof=0.5, noise_nrmse=9.0)
    assert m.to_dict() == {
        "nrmse": 1.0, "fit_percent": 2.0, "db_rms": 3.0, "phase_rms_deg": 4.0,
        "per_channel": [c.to_dict()], "n_data": 12, "n_params": 5, "aic": 6.0, "bic": 7.0,
        "chi2": 8.0, "chi2_per_dof": 0.5, "noise_nrmse": 9.0,
    }
    m2 = FitMetrics(nrmse=math.inf, fit_percent=-math.inf, db_rms=math.nan, phase_rms_deg=math.inf,
                    per_channel=(), n_data=2, aic=math.inf, bic=-math.inf, chi2=math.nan, chi2_per_dof=math.inf,
                    noise_nrmse=math.inf)
    assert m2.to_dict() == {
        "nrmse": None, "fit_percent": None, "db_rms": None, "phase_rms_deg": None, "per_channel": [],
        "n_data": 2, "n_params": None, "aic": None, "bic": None, "chi2": None, "chi2_per_dof": None,
        "noise_nrmse": None,
    }


def test_db_error_clips_an_exact_zero_at_1e_12_of_the_larger_peak() -> None:
    # data zero at one point: |G_meas| is clipped to 1e-12 * max(|meas|, |model|)
    m = fit_metrics(one_channel([1.0, 0.0, 1.0, 1.0]), np.array([[1.0, 1.0, 1.0, 1.0]]))
    assert m.db_rms == pytest.approx(math.sqrt(240.0**2 / 4), rel=1e-12)
    assert m.per_channel[0].db_rms == pytest.approx(math.sqrt(240.0**2 / 4), rel=1e-12)
    assert m.phase_rms_deg == 0.0
    # the model's peak (10) is the larger: floor 1e-11
    m = fit_metrics(one_channel([1.0, 0.0]), np.array([[10.0, 10.0]]))
    ref = math.sqrt((20.0**2 + 240.0**2) / 2)
    assert m.db_rms == pytest.approx(ref, rel=1e-12)
    assert m.per_channel[0].db_rms == pytest.approx(ref, rel=1e-12)
    # the data's peak (10) is the larger: floor 1e-11 for the model's zero
    m = fit_metrics(one_channel([10.0, 1.0]), np.array([[5.0, 0.0]]))
    ref = math.sqrt(((20 * math.log10(0.5)) ** 2 + 220.0**2) / 2)
    assert m.db_rms == pytest.approx(ref, rel=1e-12)
    assert m.per_channel[0].db_rms == pytest.approx(ref, rel=1e-12)
    # the model zero at one point: clipped at 2e-12 (the data's peak 2), -234 dB there
    m = fit_metrics(one_channel([2.0, 1.0]), np.array([[2.0, 0.0]]))
    assert m.db_rms == pytest.approx(math.sqrt((20 * math.log10(2e-12)) ** 2 / 2), rel=1e-12)
    # small magnitudes: the floor is relative (1e-18 here), not absolute
    m = fit_metrics(one_channel([1e-6, 0.0]), np.array([[1e-6, 1e-6]]))
    assert m.db_rms == pytest.approx(math.sqrt(240.0**2 / 2), rel=1e-12)
    assert m.per_channel[0].db_rms == pytest.approx(math.sqrt(240.0**2 / 2), rel=1e-12)


def test_phase_error_is_the_wrapped_angle_of_model_over_data() -> None:
    # data at 170 deg, model at -170 deg: the wrapped error is +20 deg, not -340
    y = np.exp(1j * np.radians([170.0, 10.0, -90.0]))
    g = np.exp(1j * np.radians([-170.0, 40.0, -100.0])) * np.array([1.0, 3.0, 0.5])
    m = fit_metrics(one_channel(list(y)), g[None, :])
    err = np.array([20.0, 30.0, -10.0])
    assert m.phase_rms_deg == pytest.approx(math.sqrt(np.mean(err**2)), rel=1e-12)
    assert m.per_channel[0].phase_rms_deg == pytest.approx(math.sqrt(np.mean(err**2)), rel=1e-12)
    db = 20 * np.log10([1.0, 3.0, 0.5])
    assert m.db_rms == pytest.approx(math.sqrt(np.mean(db**2)), rel=1e-12)


def test_overall_fit_percent_subtracts_each_channels_own_mean() -> None:
    # 2 channels on 3 points, with different means: one mean over everything (or per
    # frequency) would give another value
    w = np.array([1.0, 2.0, 3.0])
    y = np.array([[1.0, 2.0, 4.0], [10.0 + 1j, 12.0, 11.0 - 1j]])
    fd = FrequencyData(w, (("a", "u"), ("b", "u")), y)
    model = y + np.array([[0.1, -0.2, 0.3j], [0.5, 0.0, -0.4]])
    m = fit_metrics(fd, model)
    e2 = 0.01 + 0.04 + 0.09 + 0.25 + 0.16
    yc = sum(float(np.sum(np.abs(r - r.mean()) ** 2)) for r in y)
    assert m.fit_percent == pytest.approx(100 * (1 - math.sqrt(e2 / yc)), rel=1e-12)
    assert m.nrmse == pytest.approx(math.sqrt(e2 / float(np.sum(np.abs(y) ** 2))), rel=1e-12)
    a, b = m.per_channel
    assert a.fit_percent == pytest.approx(100 * (1 - math.sqrt(0.14 / np.sum(np.abs(y[0] - y[0].mean()) ** 2))), rel=1e-12)
    assert b.nrmse == pytest.approx(math.sqrt(0.41 / np.sum(np.abs(y[1]) ** 2)), rel=1e-12)


def test_small_and_zero_channels() -> None:
    # a channel whose sum |G|^2 is below 1 still has finite figures; an all-zero one has
    # nrmse inf and fit percent -inf, and leaves the overall figures finite
    w = np.array([1.0, 2.0, 3.0])
    y = np.array([[0.1, 0.2j, -0.1], [0.0, 0.0, 0.0]], dtype=complex)
    fd = FrequencyData(w, (("a", "u"), ("b", "u")), y)
    model = np.array([[0.1, 0.1j, -0.1], [0.0, 0.01, 0.0]], dtype=complex)
    m = fit_metrics(fd, model)
    a, b = m.per_channel
    assert a.nrmse == pytest.approx(math.sqrt(0.01 / 0.06), rel=1e-12)
    yc = float(np.sum(np.abs(y[0] - y[0].mean()) ** 2))
    assert a.fit_percent == pytest.approx(100 * (1 - math.sqrt(0.01 / yc)), rel=1e-12)
    assert b.nrmse == math.inf and b.fit_percent == -math.inf
    assert m.nrmse == pytest.approx(math.sqrt(0.0101 / 0.06), rel=1e-12)
    assert m.fit_percent == pytest.approx(100 * (1 - math.sqrt(0.0101 / yc)), rel=1e-12)
    # every channel zero: the overall figures are unbounded, the noise floor too
    z = FrequencyData(w, (("a", "u"),), np.zeros((1, 3), dtype=complex))
    sigma = SimpleNamespace(sigma=np.full((1, 3), 0.1))
    m = fit_metrics(z, np.array([[0.0, 0.01, 0.0]]), noise=sigma)
    assert m.nrmse == math.inf and m.fit_percent == -math.inf and m.noise_nrmse == math.inf
    assert m.chi2 == pytest.approx(2 * (0.01 / 0.1) ** 2, rel=1e-12)
    # data and model both zero: no dB or phase error (not NaN)
    m = fit_metrics(z, np.zeros((1, 3)))
    assert m.db_rms == 0.0 and m.phase_rms_deg == 0.0 and m.per_channel[0].db_rms == 0.0
    # a measurement whose sum |G|^2 is below 1: the noise floor is still finite
    small = FrequencyData(w, (("a", "u"),), np.array([[0.1, 0.2, 0.3j]]))
    m = fit_metrics(small, np.array([[0.1, 0.2, 0.3j]]), noise=SimpleNamespace(sigma=np.full((1, 3), 0.01)))
    assert m.noise_nrmse == pytest.approx(math.sqrt(3e-4 / 0.14), rel=1e-12)


def test_noise_weights_only_the_shared_rows() -> None:
    w = np.array([1.0, 2.0])
    y = np.array([[1.0, 1.0j], [3.0, 3.0], [0.5, -0.5]], dtype=complex)
    fd = FrequencyData(w, (("a", "u"), ("b", "u"), ("c", "u")), y)
    model = y + np.array([[0.1, 0.2], [0.0, 0.0], [0.3j, -0.1]])
    model[1] = np.nan
    sig = np.array([[0.1, 0.4], [5.0, 5.0], [0.2, 0.05]])
    m = fit_metrics(fd, model, noise=SimpleNamespace(sigma=sig))
    assert [c.output for c in m.per_channel] == ["a", "c"]
    assert m.n_data == 8
    chi2 = 2 * ((0.1 / 0.1) ** 2 + (0.2 / 0.4) ** 2 + (0.3 / 0.2) ** 2 + (0.1 / 0.05) ** 2)
    assert m.chi2 == pytest.approx(chi2, rel=1e-12)
    assert m.chi2_per_dof == pytest.approx(chi2 / 8, rel=1e-12)  # n_params None: dof = N
    assert m.aic is None and m.bic is None and m.n_params is None
    total_y = 1 + 1 + 0.25 + 0.25
    assert m.noise_nrmse == pytest.approx(math.sqrt((0.01 + 0.16 + 0.04 + 0.0025) / total_y), rel=1e-12)
    assert m.nrmse == pytest.approx(math.sqrt((0.01 + 0.04 + 0.09 + 0.01) / total_y), rel=1e-12)
    # degrees of freedom: N - n_p; none left (or fewer than none) gives inf
    sig2 = SimpleNamespace(sigma=sig)
    assert fit_metrics(fd, model, n_params=7, noise=sig2).chi2_per_dof == pytest.approx(chi2, rel=1e-12)
    assert fit_metrics(fd, model, n_params=8, noise=sig2).chi2_per_dof == math.inf
    assert fit_metrics(fd, model, n_params=9, noise=sig2).chi2_per_dof == math.inf
    m0 = fit_metrics(fd, model, n_params=0, noise=sig2)
    assert m0.chi2_per_dof == pytest.approx(chi2 / 8, rel=1e-12)
    assert m0.aic == pytest.approx(chi2, rel=1e-12) and m0.bic == pytest.approx(chi2, rel=1e-12)
    m5 = fit_metrics(fd, model, n_params=5, noise=sig2)
    assert m5.aic == pytest.approx(chi2 + 10, rel=1e-12)
    assert m5.bic == pytest.approx(chi2 + 5 * math.log(8), rel=1e-12)


def test_information_criteria_without_noise() -> None:
    fd = one_channel([1.0, 2.0, 3.0])
    # rss 3e-4 (below 1): N ln(RSS / N) with N = 6 real values
    m = fit_metrics(fd, np.array([[1.01, 2.01, 3.01]]), n_params=2)
    base = 6 * math.log(3e-4 / 6)
    assert m.aic == pytest.approx(base + 4, rel=1e-9)
    assert m.bic == pytest.approx(base + 2 * math.log(6), rel=1e-9)
    assert m.n_params == 2 and m.chi2 is None and m.chi2_per_dof is None and m.noise_nrmse is None
    # an exact fit: RSS is floored at 1e-300, so the criteria stay finite
    m = fit_metrics(fd, fd.response.copy(), n_params=2)
    assert m.aic == pytest.approx(6 * math.log(1e-300 / 6) + 4, rel=1e-12)
    assert m.bic == pytest.approx(6 * math.log(1e-300 / 6) + 2 * math.log(6), rel=1e-12)
    assert m.nrmse == 0.0 and m.fit_percent == 100.0


def test_refusals_name_the_field() -> None:
    w = np.array([1.0, 2.0])
    fd = FrequencyData(w, (("a", "u"), ("b", "u")), np.ones((2, 2), dtype=complex))
    with pytest.raises(DimensionMismatchError) as e:
        fit_metrics(fd, np.ones((2, 3)))
    assert e.value.field == "model_response"
    assert "(2, 3)" in e.value.detail and "(2, 2)" in e.value.detail
    with pytest.raises(DimensionMismatchError):
        fit_metrics(fd, np.ones((2,)))
    with pytest.raises(UnknownChannelError) as e:
        fit_metrics(fd, np.full((2, 2), np.nan))
    assert e.value.field == "channels"
    # one NaN in a row that is not entirely NaN, or an inf, is refused
    for bad in (np.array([[1.0, np.nan], [1.0, 1.0]]), np.array([[np.nan, np.nan], [np.inf, 1.0]])):
        with pytest.raises(NonFiniteError) as e:
            fit_metrics(fd, bad)
        assert e.value.field == "model_response"


def two_by_two(units: dict[str, str] | None = None) -> StateSpace:
    A = [[0, 1, 0, 0], [-400, -2, 100, 0], [0, 0, 0, 1], [100, 0, -900, -3]]
    B = [[0, 0], [1, 0], [0, 0], [0, 2]]
    C = [[1, 0, 0, 0], [0, 0, 1, 0], [0, 1, 0, 0]]
    return StateSpace.from_arrays(A, B, C, inputs=["u", "w"], outputs=["y_a", "y_t", "v_a"], units=units)


def test_model_response_on_converts_units_and_keeps_only_full_name_matches() -> None:
    sys = two_by_two({"length": "mm", "force": "N"})
    w = np.array([5.0, 20.0])
    chans = (("y_a", "w"), ("y_t", "w"), ("y_t", "u"), ("y_a", "z"), ("q", "u"), ("v_a", "u"))
    fd = FrequencyData(w, chans, np.ones((6, 2), dtype=complex),
                       units={"length": "um", "force": "kN", "time": "s"})
    assert shared_channels(sys, fd) == [0, 1, 2, 5]
    g = model_response_on(sys, fd)
    factor = 1e6  # 1 mm/N = 1e3 um/N = 1e6 um/kN
    for f, om in enumerate(w):
        ref = direct_response(sys, 1j * om) * factor
        assert g[0, f] == pytest.approx(ref[0, 1], rel=1e-10)
        assert g[1, f] == pytest.approx(ref[1, 1], rel=1e-10)
        assert g[2, f] == pytest.approx(ref[1, 0], rel=1e-10)
        assert g[5, f] == pytest.approx(ref[2, 0], rel=1e-10)
    assert np.all(np.isnan(g[3].real)) and np.all(np.isnan(g[3].imag))
    assert np.all(np.isnan(g[4].real)) and np.all(np.isnan(g[4].imag))
    assert g.dtype == np.complex128 and g.shape == (6, 2)
    with pytest.raises(UnknownChannelError) as e:
        model_response_on(sys, FrequencyData(w, (("q", "w"), ("y_a", "z")), np.ones((2, 2), dtype=complex)))
    assert e.value.field == "channels"
    assert "y_a" in e.value.detail and "q/w" in e.value.detail
