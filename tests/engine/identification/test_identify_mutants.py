"""Identification: the behaviours the first tests left open (docs/testing.md, identify.py
survivors): the weighting actually used, the information criteria against the residual
computed here, the pole table against the model's eigenvalues, the option refusals at their
bounds, the level picker and the magnitude range. Data from known one- and two-mode models
evaluated by app.engine.core.frequency, with noise."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from app.engine.core.errors import InvalidParameterError
from app.engine.core.fdata import FrequencyData
from app.engine.core.frequency import frequency_response
from app.engine.core.statespace import StateSpace
from app.engine.identification.identify import check_magnitudes, identify, pick_level

W = np.linspace(100.0, 400.0, 120)
WN, ZETA = 204.0, 0.05


def one_mode(real_pole: float | None = None) -> StateSpace:
    n = 2 if real_pole is None else 3
    A = np.zeros((n, n))
    A[0, 1], A[1, 0], A[1, 1] = 1.0, -WN**2, -2 * ZETA * WN
    B = np.zeros((n, 1))
    B[1, 0] = 1.0
    C = np.zeros((1, n))
    C[0, 0] = 1.0
    if real_pole is not None:
        A[2, 2], B[2, 0], C[0, 2] = real_pole, 1.0, 1e-5
    return StateSpace.from_arrays(A, B, C, inputs=["u"], outputs=["y"])


def data(level: float = 1e-3, seed: int = 1, std: bool = False, coherence: bool = False,
         w: np.ndarray = W, sys: StateSpace | None = None, excitation_level: float | None = None) -> FrequencyData:
    G = frequency_response(sys or one_mode(), w).reshape(1, w.size)
    sigma = level * np.max(np.abs(G)) * np.ones(G.shape)
    rng = np.random.default_rng(seed)
    meas = G + sigma * (rng.standard_normal(G.shape) + 1j * rng.standard_normal(G.shape)) / math.sqrt(2)
    coh = np.full(G.shape, 0.99) if coherence else None
    return FrequencyData(w, (("y", "u"),), meas, std=sigma if std else None, coherence=coh,
                         excitation_level=excitation_level)


def pair(res: Any) -> dict[str, Any]:
    return next(p for p in res.poles if not p["real"])


def test_std_weighting_and_the_information_criteria() -> None:
    fd = data(std=True)
    res = identify(fd, 2)
    assert res.weighting == "std" and res.noise.source == "std"
    p = pair(res)
    assert p["omega_n_rad_s"] == pytest.approx(WN, rel=1e-3) and p["zeta"] == pytest.approx(ZETA, rel=3e-2)
    # chi2 with weights 1 / std, re and im parts each, from the model's own response
    G = frequency_response(res.model, W).reshape(1, -1)
    chi2 = float(np.sum(np.abs((fd.response - G) / fd.std) ** 2)) * 2.0
    N = 2 * W.size
    np.testing.assert_allclose(res.aic, chi2 + 2 * res.n_params, rtol=1e-5)
    np.testing.assert_allclose(res.bic, chi2 + res.n_params * math.log(N), rtol=1e-5)
    # order 2 SISO: omega_n, zeta and the two real parts of the residue
    assert res.n_params == 4 and res.order == 2
    d = res.fit_dict()
    assert d["aic"] == res.aic and d["bic"] == res.bic and d["weighting"] == "std"
    assert d["n_params"] == 4 and d["order"] == 2 and d["criterion"] == "bic" and d["candidates"] == []
    assert d["band_rad_s"] == [100.0, 400.0] and d["relative_degree"] == 1 and d["state_form"] == "modal"
    assert d["noise_level"] == res.noise.level and d["converged"] is True and d["iterations"] == res.iterations
    assert d["poles"] == [dict(q) for q in res.poles] and d["warnings"] == list(res.warnings)


@pytest.mark.parametrize("kw, used", [
    (dict(coherence=True), "coherence"),
    (dict(), "relative"),
])
def test_auto_weighting_falls_back(kw: dict[str, Any], used: str) -> None:
    res = identify(data(**kw), 2)
    assert res.weighting == used
    assert pair(res)["omega_n_rad_s"] == pytest.approx(WN, rel=1e-3)


@pytest.mark.parametrize("weighting", ["relative", "estimated", "none"])
def test_each_weighting_fits_the_mode(weighting: str) -> None:
    res = identify(data(std=True), 2, weighting=weighting)  # type: ignore[arg-type]
    assert res.weighting == weighting
    p = pair(res)
    assert p["omega_n_rad_s"] == pytest.approx(WN, rel=1e-3) and p["zeta"] == pytest.approx(ZETA, rel=3e-2)


def test_pole_table_against_the_eigenvalues() -> None:
    sys = one_mode(real_pole=-150.0)
    fd = data(level=1e-6, std=True, sys=sys)
    res = identify(fd, 3)
    lam = np.linalg.eigvals(res.model.A)
    rows = res.poles
    assert [r["real"] for r in rows] == [True, False]  # sorted by omega_n: 150 < 204
    c = lam[np.argmax(lam.imag)]
    r = lam[np.argmin(np.abs(lam.imag))].real
    assert rows[0]["re"] == pytest.approx(r, rel=1e-12) and rows[0]["im"] == 0.0 and rows[0]["zeta"] == 1.0
    assert rows[0]["omega_n_rad_s"] == pytest.approx(-r, rel=1e-12)
    assert rows[1]["re"] == pytest.approx(c.real, rel=1e-9) and rows[1]["im"] == pytest.approx(c.imag, rel=1e-12)
    assert rows[1]["omega_n_rad_s"] == pytest.approx(abs(c), rel=1e-12)
    assert rows[1]["zeta"] == pytest.approx(-c.real / abs(c), rel=1e-9)
    assert r == pytest.approx(-150.0, rel=2e-2) and abs(c) == pytest.approx(WN, rel=1e-4)


def test_narrow_band_starting_poles() -> None:
    # a band narrower than 1.5 x: the starting pairs are spread linearly
    w = np.linspace(190.0, 220.0, 80)
    res = identify(data(w=w, std=True), 2)
    assert pair(res)["omega_n_rad_s"] == pytest.approx(WN, rel=1e-3)
    assert pair(res)["zeta"] == pytest.approx(ZETA, rel=5e-2)


def test_high_noise_is_reported() -> None:
    res = identify(data(level=0.6, seed=3, std=True), 2)
    assert any("little to identify" in t for t in res.warnings)
    res = identify(data(level=1e-3, seed=3, std=True), 2)
    assert not any("little to identify" in t for t in res.warnings)


@pytest.mark.parametrize("kwargs, field", [
    (dict(order=True), "order"),
    (dict(order=2.0), "order"),
    (dict(order=3, max_order=2), "order"),
    (dict(order=1, relative_degree=2), "order"),
    (dict(order=2, relative_degree=3), "relative_degree"),
    (dict(order=2, relative_degree=1, velocity_outputs=True), "relative_degree"),
    (dict(order=2, criterion="hqc"), "criterion"),
    (dict(order=2, state_form="jordan"), "state_form"),
    (dict(order=2, max_order=0), "max_order"),
    (dict(order=2, max_order=2.0), "max_order"),
    (dict(order=2, omega_min_rad_s=float("nan")), "omega_min_rad_s"),
    (dict(order=2, omega_max_rad_s=float("inf")), "omega_max_rad_s"),
    (dict(order=2, omega_min_rad_s=200.0, omega_max_rad_s=200.0), "omega_max_rad_s"),
    (dict(order=2, n_averages=0.999), "n_averages"),
    (dict(order=2, n_averages=float("inf")), "n_averages"),
    (dict(order=2, state_form="measured_outputs"), "state_form"),
    (dict(order="Auto"), "order"),
])
def test_option_refusals(kwargs: dict[str, Any], field: str) -> None:
    with pytest.raises(InvalidParameterError) as err:
        identify(data(), **kwargs)
    assert err.value.field == field


def test_options_at_their_bounds_are_accepted() -> None:
    fd = data(std=True)
    res = identify(fd, 2, max_order=2, n_averages=1.0, omega_min_rad_s=100.0, omega_max_rad_s=400.0,
                   relative_degree=2, criterion="aic")
    assert res.order == 2 and res.relative_degree == 2 and res.criterion == "aic"
    # relative degree 2: C B = 0
    assert abs(float((res.model.C @ res.model.B)[0, 0])) < 1e-9 * float(np.abs(res.model.C).max()
                                                                          * np.abs(res.model.B).max())
    res = identify(fd, 1)
    assert res.order == 1 and [p["real"] for p in res.poles] == [True]


def test_too_many_parameters_for_the_data() -> None:
    w = np.linspace(150.0, 250.0, 3)  # 6 real values: order 2 needs 4 (accepted), order 3 needs 6
    fd = data(w=w, std=True)
    assert identify(fd, 2).order == 2
    with pytest.raises(InvalidParameterError) as err:
        identify(fd, 3)
    assert err.value.field == "order"


def test_velocity_outputs_clash_with_measured_ones() -> None:
    G = frequency_response(one_mode(), W).reshape(1, -1)
    fd = FrequencyData(W, (("y", "u"), ("dy", "u")), np.vstack([G, 1j * W * G]))
    with pytest.raises(InvalidParameterError) as err:
        identify(fd, 2, velocity_outputs=True)
    assert err.value.field == "velocity_outputs"
    res = identify(data(std=True), 2, velocity_outputs=True, state_form="measured_outputs")
    assert res.model.outputs == ("y", "dy") and res.relative_degree == 2
    np.testing.assert_allclose(res.model.C, np.eye(2), atol=1e-12)
    # the velocity output is j omega times the displacement
    g = frequency_response(res.model, W)
    np.testing.assert_allclose(g[1, 0], 1j * W * g[0, 0], rtol=1e-9)


def test_pick_level() -> None:
    a, b = data(excitation_level=1.0), data(excitation_level=2.5, seed=2)
    assert pick_level([a], None) is a
    assert pick_level([a, b], 2.5) is b
    assert pick_level([a, b], 2.5 * (1 + 5e-13)) is b
    assert pick_level([a, b], 1.0 + 5e-13) is a
    for sets, level in (([a, b], None), ([a, b], 2.5 * (1 + 1e-11)), ([a, b], 3.0), ([], None)):
        with pytest.raises(InvalidParameterError) as err:
            pick_level(sets, level)
        assert err.value.field == "excitation_level"
    c = data(excitation_level=0.0)
    assert pick_level([c, a], 5e-13) is c  # the tolerance has a floor of 1e-12 absolute
    with pytest.raises(InvalidParameterError):
        pick_level([c, a], 2e-12)


def test_magnitude_range() -> None:
    G = np.ones((1, W.size), dtype=complex)
    for scale in (1e-100, 1e100):
        check_magnitudes(FrequencyData(W, (("y", "u"),), scale * G))
    for scale in (0.0, 0.99e-100, 1.01e100):
        with pytest.raises(InvalidParameterError) as err:
            check_magnitudes(FrequencyData(W, (("y", "u"),), scale * G))
        assert err.value.field == "channels"


def test_fit_dict_carries_every_field_of_the_report() -> None:
    res = identify(data(std=True), 2)
    d = res.fit_dict()
    fit = res.fit.to_dict()
    assert set(d) == {"order", "nrmse", "fit_percent", "db_rms", "phase_rms_deg", "per_channel", "poles",
                      "n_params", "n_data", "aic", "bic", "chi2_per_dof", "iterations", "converged", "weighting",
                      "noise_level", "noise", "warnings", "state_form", "relative_degree", "band_rad_s",
                      "criterion", "candidates", "units", "units_check"}
    for key in ("nrmse", "fit_percent", "db_rms", "phase_rms_deg", "per_channel", "n_data", "chi2_per_dof"):
        assert d[key] == fit[key], key
    assert d["n_data"] == 2 * W.size and d["noise"] == res.noise.to_dict()
    assert d["units"] == dict(res.model.units) and isinstance(d["units_check"], dict)
    assert res.to_dict() == {"model": res.model.to_dict(), "fit": d}


def test_measured_output_form_of_nearly_dependent_outputs_is_refused() -> None:
    # y2 = y1 + 1e-12 dy1 / omega_n: the two outputs hardly tell the two states apart
    sys = one_mode()
    C = np.array([[1.0, 0.0], [1.0, 1e-12 / WN]])
    two = StateSpace.from_arrays(sys.A, sys.B, C, inputs=["u"], outputs=["y1", "y2"])
    G = frequency_response(two, W).reshape(2, -1)
    fd = FrequencyData(W, (("y1", "u"), ("y2", "u")), G, std=1e-9 * np.abs(G).max() * np.ones(G.shape))
    with pytest.raises(InvalidParameterError) as err:
        identify(fd, 2, state_form="measured_outputs")
    assert err.value.field == "state_form" and "not invertible" in err.value.detail


def two_modes(wn2: float, zeta2: float, amp2: float) -> StateSpace:
    A = np.zeros((4, 4))
    for k, (wn, z) in enumerate(((WN, ZETA), (wn2, zeta2))):
        A[2 * k, 2 * k + 1], A[2 * k + 1, 2 * k], A[2 * k + 1, 2 * k + 1] = 1.0, -wn**2, -2 * z * wn
    B = np.array([[0.0], [1.0], [0.0], [1.0]])
    C = np.array([[1.0, 0.0, amp2, 0.0]])
    return StateSpace.from_arrays(A, B, C, inputs=["u"], outputs=["y"])


def _light(res: Any) -> list[tuple[float, float]]:
    import re

    out = []
    for t in res.warnings:
        m = re.search(r"lightly damped mode near ([0-9.e+]+) rad/s \(zeta about ([0-9.e+-]+)\)", t)
        if m:
            out.append((float(m.group(1)), float(m.group(2))))
    return out


def test_a_light_mode_left_out_is_named_at_its_frequency() -> None:
    w = np.linspace(100.0, 400.0, 400)
    fd = data(level=1e-4, std=True, w=w, sys=two_modes(310.0, 0.004, 0.1))
    res = identify(fd, 2)
    assert any("times the noise level" in t for t in res.warnings)
    # the residual also holds the order-2 fit's own compromise near 204 rad/s; the left-out mode is named
    near = [(a, z) for a, z in _light(res) if abs(a - 310.0) < 30.0]
    assert len(near) == 1
    wn, z = near[0]
    assert wn == pytest.approx(310.0, rel=2e-3) and z == pytest.approx(0.004, rel=0.2)
    assert pair(res)["omega_n_rad_s"] == pytest.approx(WN, rel=1e-2)


def test_a_heavily_damped_or_out_of_band_residual_is_not_a_light_mode() -> None:
    w = np.linspace(100.0, 400.0, 400)
    for wn2, z2 in ((300.0, 0.3), (480.0, 0.01)):
        fd = data(level=1e-4, std=True, w=w, sys=two_modes(wn2, z2, 0.3))
        res = identify(fd, 2)
        assert any("times the noise level" in t for t in res.warnings), (wn2, z2)
        assert [a for a, _ in _light(res) if abs(a - wn2) < 0.2 * wn2] == [], (wn2, z2, res.warnings)


@pytest.mark.parametrize("criterion", ["bic", "aic"])
def test_auto_order_keeps_the_lowest_criterion_and_stops_past_the_noise_floor(criterion: str) -> None:
    fd = data(std=True, seed=5)
    res = identify(fd, "auto", max_order=8, criterion=criterion)  # type: ignore[arg-type]
    orders = [c.order for c in res.candidates]
    # order 2 meets the noise (chi2/dof about 1); three orders past it without a lower criterion end the search
    assert res.order == 2 and orders == [1, 2, 3, 4, 5]
    for c in res.candidates:
        one = identify(fd, c.order)
        assert c.n_params == one.n_params and c.converged == one.converged
        np.testing.assert_allclose([c.aic, c.bic], [one.aic, one.bic], rtol=1e-6)
        np.testing.assert_allclose([c.nrmse, c.chi2_per_dof], [one.fit.nrmse, one.fit.chi2_per_dof], rtol=1e-6)
    crit = [getattr(c, criterion) for c in res.candidates]
    assert crit[1] == min(crit) and res.candidates[1].chi2_per_dof < 1.3
    assert res.fit_dict()["candidates"] == [c.to_dict() for c in res.candidates]
    # max_order is the last order tried
    short = identify(fd, "auto", max_order=2, criterion=criterion)  # type: ignore[arg-type]
    assert [c.order for c in short.candidates] == [1, 2] and short.order == 2
