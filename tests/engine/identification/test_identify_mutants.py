"""Identification: the behaviours the first tests left open (docs/testing.md, identify.py
survivors): the weighting actually used, the information criteria against the residual
computed here, the pole table against the model's eigenvalues, the option refusals at their
bounds, the level picker and the magnitude range. Data from known one- and two-mode models
evaluated by app.engine.core.frequency, with noise."""

from __future__ import annotations

import math
import time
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
    for scale in (1e-100, 1.0, 1e100):
        check_magnitudes(FrequencyData(W, (("y", "u"),), scale * G))
    for scale, why in ((0.0, "zero on every chosen channel"), (0.99e-100, "rescale"), (1.01e100, "rescale")):
        with pytest.raises(InvalidParameterError) as err:
            check_magnitudes(FrequencyData(W, (("y", "u"),), scale * G))
        assert err.value.field == "channels" and why in err.value.detail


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


# ------------------------------------------------------------------ the internals, on exact data
# Small pole-residue models whose response is written down here (the partial fractions of the
# module's docstring), so each internal step is checked against a closed form in milliseconds.

from types import SimpleNamespace  # noqa: E402

import scipy.special  # noqa: E402

from app.engine.core.errors import NotConvergedError  # noqa: E402
from app.engine.identification import identify as idm  # noqa: E402


def pole_residue(s: np.ndarray, lam: np.ndarray, sig: np.ndarray, Bc: np.ndarray, Br: np.ndarray,
                 Cc: np.ndarray, Cr: np.ndarray) -> np.ndarray:
    """(p, m, F) response sum_k c_k b_k^T / (s - lam_k) + conj + sum_j r_j q_j^T / (s - sig_j)."""
    G = np.zeros((Cc.shape[0] if lam.size else Cr.shape[0], Bc.shape[1] if lam.size else Br.shape[1], s.size),
                 dtype=complex)
    for k in range(lam.size):
        R = np.outer(Cc[:, k], Bc[k])
        G += R[:, :, None] / (s - lam[k]) + np.conj(R)[:, :, None] / (s - np.conj(lam[k]))
    for j in range(sig.size):
        G += np.outer(Cr[:, j], Br[j])[:, :, None] / (s - sig[j])
    return G


def ss_response(A: np.ndarray, B: np.ndarray, C: np.ndarray, s: np.ndarray) -> np.ndarray:
    """C (sI - A)^-1 B by a direct solve at each point, (p, m, F)."""
    n = A.shape[0]
    return np.stack([C @ np.linalg.solve(x * np.eye(n) - A, B) for x in s], axis=-1)


LAM = np.array([-2.0 + 20.0j, -3.0 + 60.0j])
SIG = np.array([-30.0])
BC = np.array([[1.0, 0.5 - 0.25j, -0.3 + 0.1j], [0.2 + 0.4j, 1.0, 0.7]])  # (n_c, m); gauges 0 and 1
BR = np.array([[0.4, -0.6, 1.0]])  # (n_r, m); gauge 2
CC = np.array([[1.5 + 0.5j, -0.8 + 2.0j], [0.3 - 1.0j, 1.1 + 0.2j]])  # (p, n_c)
CR = np.array([[2.0], [-1.5]])  # (p, n_r)
S = 1j * np.linspace(5.0, 100.0, 30)


def test_split_poles_by_relative_imaginary_part() -> None:
    p = [-1 + 10j, -1 - 10j, -3.0, -2 + 5j, -2 - 5j, 0.0, -100 + 5e-8j, -100 - 5e-8j, -100 + 2e-7j, -100 - 2e-7j]
    up, re = idm._split_poles(np.array(p))
    # |Im| <= 1e-9 |p| is real: 5e-10 relative is, 2e-9 is not; the origin is real
    np.testing.assert_array_equal(up, [-100 + 2e-7j, -2 + 5j, -1 + 10j])
    np.testing.assert_array_equal(re, [-100.0, -100.0, -3.0, 0.0])
    assert up.dtype == np.complex128 and re.dtype == np.float64
    up, re = idm._split_poles(np.array([-1e-3 + 1e-11j, -1e-3 - 1e-11j]))  # relative below |p| = 1 too
    assert up.tolist() == [-1e-3 + 1e-11j] and re.size == 0
    up, re = idm._split_poles(np.array([-1e-310 + 0j, -5.0]))  # subnormal real pole: the floor keeps it real
    assert up.size == 0 and re.tolist() == [-5.0, -1e-310]


def test_vf_basis_is_the_real_partial_fraction_basis() -> None:
    pairs, reals = LAM, np.array([-30.0, -7.0])
    X = idm._vf_basis(S, pairs, reals)
    assert X.shape == (S.size, 6)
    for k, p in enumerate(pairs):
        phi, psi = 1 / (S - p), 1 / (S - np.conj(p))
        np.testing.assert_allclose(X[:, 2 * k], phi + psi, rtol=1e-14)
        np.testing.assert_allclose(X[:, 2 * k + 1], 1j * (phi - psi), rtol=1e-14)
    np.testing.assert_allclose(X[:, 4], 1 / (S + 30.0), rtol=1e-14)
    np.testing.assert_allclose(X[:, 5], 1 / (S + 7.0), rtol=1e-14)
    # a real residue a + j b on the pair gives a (phi + psi) + b j (phi - psi) = c/(s-p) + conj(c)/(s-conj p)
    c = 0.3 - 1.2j
    np.testing.assert_allclose(X[:, 0] * c.real + X[:, 1] * c.imag,
                               c / (S - pairs[0]) + np.conj(c) / (S - np.conj(pairs[0])), rtol=1e-13)
    a = np.arange(24.0).reshape(2, 3, 4) + 1j * np.ones((2, 3, 4))
    np.testing.assert_array_equal(idm._realify(a), np.concatenate([a.real, a.imag], axis=1))


def test_starting_poles_spread_over_the_band() -> None:
    pairs, reals = idm._starting_poles(7, 10.0, 1000.0)
    np.testing.assert_allclose(pairs, [-0.1 + 10j, -1 + 100j, -10 + 1000j], rtol=1e-13)
    np.testing.assert_allclose(reals, [-100.0], rtol=1e-14)
    assert pairs.dtype == np.complex128 and reals.dtype == np.float64
    # a band not wider than 1.5 x: linear spacing
    pairs, reals = idm._starting_poles(6, 100.0, 150.0)
    np.testing.assert_allclose(pairs.imag, [100.0, 125.0, 150.0], rtol=1e-14)
    np.testing.assert_allclose(pairs.real, [-1.0, -1.25, -1.5], rtol=1e-14)
    assert reals.size == 0
    pairs, _ = idm._starting_poles(6, 100.0, 151.0)
    np.testing.assert_allclose(pairs.imag, [100.0, math.sqrt(15100.0), 151.0], rtol=1e-13)
    pairs, reals = idm._starting_poles(1, 4.0, 9.0)
    assert pairs.size == 0 and reals.tolist() == [-6.0]


def exact_channels() -> np.ndarray:
    """(K, F) flat channels of the 2 x 3 pole-residue model."""
    return pole_residue(S, LAM, SIG, BC, BR, CC, CR).reshape(6, S.size)


def test_vector_fitting_finds_the_poles_of_exact_data() -> None:
    data = exact_channels()
    rng = np.random.default_rng(0)
    w = rng.uniform(0.5, 2.0, data.shape)
    pairs, reals, done = idm.vector_fit_poles(S, data, w, 5)
    np.testing.assert_allclose(pairs, [-3 + 60j, -2 + 20j], rtol=1e-8)
    np.testing.assert_allclose(reals, [-30.0], rtol=1e-8)
    # on noise-free rational data one relocation lands on the poles; the second finds them unmoved and stops
    assert done == 2
    pairs1, _, done1 = idm.vector_fit_poles(S, data, w, 5, iterations=1)
    assert done1 == 1
    np.testing.assert_allclose(pairs1, pairs, rtol=1e-8)
    # residues for the found poles: the residues of the model
    rc, rr = idm._vf_residues(S, data, w, pairs, reals)
    R = np.einsum("ok,ki->oik", CC, BC).reshape(6, 2)
    np.testing.assert_allclose(rc, R[:, ::-1], rtol=1e-7)
    np.testing.assert_allclose(rr, np.outer(CR[:, 0], BR[0]).reshape(6, 1), rtol=1e-7)


def test_vector_fitting_places_unstable_data_poles_stably() -> None:
    # data with an unstable pair: the relocated poles are flipped into the left half plane
    lam = np.array([4.0 + 30.0j])
    G = pole_residue(S, lam, np.zeros(0), np.ones((1, 1)), np.zeros((0, 1)), np.array([[1.0 + 1j]]),
                     np.zeros((1, 0))).reshape(1, -1)
    pairs, reals, _ = idm.vector_fit_poles(S, G, np.ones(G.shape), 2)
    assert reals.size == 0 and np.all(pairs.real < 0)
    assert abs(pairs[0] - (-4.0 + 30.0j)) < 1e-3 * 30


def test_orth_is_a_thin_qr() -> None:
    rng = np.random.default_rng(1)
    for cond in (1.0, 1e10):
        U, _ = np.linalg.qr(rng.standard_normal((3, 40, 4)))
        V, _ = np.linalg.qr(rng.standard_normal((3, 4, 4)))
        X = U @ (np.array([1.0, 0.1, 1e-2, 1.0 / cond])[None, :, None] * V) * np.array([1.0, 1e3, 1e-3, 1.0])
        Q, R = idm._orth(X)
        np.testing.assert_allclose(np.transpose(Q, (0, 2, 1)) @ Q, np.broadcast_to(np.eye(4), (3, 4, 4)),
                                   atol=1e-12)
        np.testing.assert_allclose(Q @ R, X, atol=1e-13 * np.abs(X).max())
        np.testing.assert_allclose(np.tril(R, -1), 0.0, atol=1e-13 * np.abs(R).max())
    X = rng.standard_normal((2, 30, 3))
    X[1, :, 2] = 0.0  # a zero column: the scale is floored, Householder takes over
    Q, R = idm._orth(X)
    np.testing.assert_allclose(Q @ R, X, atol=1e-13)


def problem(rel_deg: int = 1, W: np.ndarray | None = None) -> idm._Problem:
    Y = pole_residue(S, LAM, SIG, BC, BR, CC, CR)
    W = np.ones(Y.shape) if W is None else W
    return idm._Problem(S, Y, W, 2, 1, [0, 1], [2], rel_deg)


def test_problem_pack_and_unpack_are_the_documented_parameterisation() -> None:
    prob = problem()
    assert prob.p == 2 and prob.m == 3
    assert prob.n_theta() == 2 * 2 + 1 + 2 * 2 * 2 + 1 * 2
    theta = prob.pack(LAM, SIG, BC, BR)
    assert theta.shape == (prob.n_theta(),) and theta.dtype == np.float64
    zeta = -LAM.real / np.abs(LAM)
    np.testing.assert_allclose(theta[:2], np.log(np.abs(LAM)), rtol=1e-14)
    np.testing.assert_allclose(theta[2:4], scipy.special.logit(zeta), rtol=1e-13)
    np.testing.assert_allclose(theta[4], math.log(30.0), rtol=1e-14)
    # the free entries of b: every input but the gauge one, re and im interleaved
    np.testing.assert_allclose(theta[5:9], [0.5, -0.25, -0.3, 0.1], rtol=1e-14)
    np.testing.assert_allclose(theta[9:13], [0.2, 0.4, 0.7, 0.0], rtol=1e-14)
    np.testing.assert_allclose(theta[13:15], [0.4, -0.6], rtol=1e-14)
    lam, sig, Bc, Br = prob.unpack(theta)
    np.testing.assert_allclose(lam, LAM, rtol=1e-13)
    np.testing.assert_allclose(sig, SIG, rtol=1e-14)
    np.testing.assert_allclose(Bc, BC, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(Br, BR, rtol=1e-14)
    # zeta is clipped into (0, 1) before the logit
    th = prob.pack(np.array([-1e-12 + 5.0j, -5.0 + 1e-12j]), SIG, BC, BR)
    np.testing.assert_allclose(th[2:4], scipy.special.logit([1e-8, 1 - 1e-8]), rtol=1e-6)
    np.testing.assert_allclose(th[:2], [math.log(5.0), math.log(5.0)], rtol=1e-12)


def test_problem_design_and_constraint_against_the_partial_fractions() -> None:
    prob = problem(rel_deg=2)
    X = prob.design(LAM, SIG, BC, BR)
    assert X.shape == (3, S.size, 5)
    x = np.column_stack([CC[:, 0].real, CC[:, 0].imag, CC[:, 1].real, CC[:, 1].imag, CR[:, 0]])  # (p, 5)
    G = pole_residue(S, LAM, SIG, BC, BR, CC, CR)
    np.testing.assert_allclose(np.einsum("ifn,on->oif", X, x), G, rtol=1e-12)
    E, N = prob.constraint(BC, BR)
    # E x_o = (C B)_o = sum_k 2 Re(c_k b_k^T) + r q^T
    CB = 2 * np.einsum("ok,ki->oi", CC, BC).real + np.outer(CR[:, 0], BR[0])
    np.testing.assert_allclose(x @ E.T, CB, rtol=1e-12)
    assert N.shape == (5, 2)  # rank 3 of 5
    np.testing.assert_allclose(E @ N, 0.0, atol=1e-13)
    np.testing.assert_allclose(N.T @ N, np.eye(2), atol=1e-13)
    assert N.flags["C_CONTIGUOUS"]
    assert problem(rel_deg=1).constraint(BC, BR) == (None, None)
    # a rank-deficient E: b of the second pair proportional to the first's real part
    E2, N2 = prob.constraint(np.array([[1.0, 2.0, 3.0], [1.0, 2.0, 3.0]], dtype=complex), np.array([[2.0, 4.0, 6.0]]))
    assert N2.shape == (5, 4)
    np.testing.assert_allclose(E2 @ N2, 0.0, atol=1e-12)
    # the rank is judged relative to the largest singular value, at any scale of b
    for k in (1e-6, 1e6):
        _, N3 = prob.constraint(k * np.array([[1.0, 2.0, 3.0], [1.0, 2.0, 3.0]], dtype=complex),
                                k * np.array([[2.0, 4.0, 6.0]]))
        assert N3.shape == (5, 4), k


def test_problem_residual_vanishes_at_the_truth_and_gives_the_residues() -> None:
    rng = np.random.default_rng(2)
    W = rng.uniform(0.5, 2.0, (2, 3, S.size))
    prob = problem(W=W)
    theta = prob.pack(LAM, SIG, BC, BR)
    Y = prob.Y
    np.testing.assert_allclose(prob.yw, np.concatenate([(W * Y).reshape(2, -1).real, (W * Y).reshape(2, -1).imag],
                                                       axis=1), rtol=1e-14)
    r = prob.residual(theta)
    assert r.shape == (2 * 2 * 3 * S.size,)
    assert np.max(np.abs(r)) < 1e-10 * np.max(np.abs(prob.yw))
    x = prob.linear(theta)
    np.testing.assert_allclose(x, np.column_stack([CC[:, 0].real, CC[:, 0].imag, CC[:, 1].real, CC[:, 1].imag,
                                                   CR[:, 0]]), rtol=1e-9)
    # elsewhere the residual is the weighted misfit of the best residues: orthogonal to the design
    th2 = theta + 0.05
    st = prob.state(th2)
    assert prob.state(th2) is st  # cached
    Xw = (W[:, :, :, None] * st["X"][None]).reshape(2, -1, 5)
    Xw = np.concatenate([Xw.real, Xw.imag], axis=1)
    np.testing.assert_allclose(np.einsum("pfn,pf->pn", Xw, st["r"]), 0.0, atol=1e-9 * np.abs(prob.yw).max())
    assert np.max(np.abs(prob.residual(th2))) > 1e-3 * np.max(np.abs(prob.yw))
    # n_params: the nonlinear parameters plus p residue vectors (minus the m constraints with C B = 0)
    assert prob.n_params() == 15 + 2 * 5
    assert problem(rel_deg=2).n_params() == 15 + 2 * (5 - 3)


def test_problem_with_the_relative_degree_constraint_fits_a_cb_zero_model() -> None:
    # choose r so that C B = 0 for the first input... C B = 0 needs every input: make C B = 0 by construction
    Cc = CC.copy()
    CB = 2 * np.einsum("ok,ki->oi", Cc, BC).real  # (p, m) without the real pole
    # real-pole residue r q^T cannot cancel a general (p, m) C B: use a model with m = 1
    Bc1, Br1 = BC[:, :1].copy(), np.array([[1.0]])
    Cr1 = -(2 * (Cc * Bc1[:, 0][None, :]).real).sum(axis=1, keepdims=True)  # r = -sum 2 Re(c b)
    Y = pole_residue(S, LAM, SIG, Bc1, Br1, Cc, Cr1)
    prob = idm._Problem(S, Y, np.ones(Y.shape), 2, 1, [0, 0], [0], 2)
    assert prob.n_theta() == 5 and CB.shape == (2, 3)
    theta = prob.pack(LAM, SIG, Bc1, Br1)
    assert np.max(np.abs(prob.residual(theta))) < 1e-10 * np.max(np.abs(prob.yw))
    x = prob.linear(theta)
    E, _ = prob.constraint(*prob.unpack(theta)[2:])
    np.testing.assert_allclose(x @ E.T, 0.0, atol=1e-10 * np.abs(x).max())
    assert prob.n_params() == 5 + 2 * (5 - 1)


def test_realise_gives_the_pole_residue_response_with_balanced_blocks() -> None:
    A, B, C = idm._realise(LAM, SIG, BC, BR, CC, CR)
    assert A.shape == (5, 5) and B.shape == (5, 3) and C.shape == (2, 5)
    np.testing.assert_allclose(ss_response(A, B, C, S), pole_residue(S, LAM, SIG, BC, BR, CC, CR), rtol=1e-11)
    np.testing.assert_allclose(A[:2, :2], [[-2.0, -20.0], [20.0, -2.0]])
    np.testing.assert_allclose(A[2:4, 2:4], [[-3.0, -60.0], [60.0, -3.0]])
    assert A[4, 4] == -30.0 and np.count_nonzero(A) == 9
    for sl in (slice(0, 2), slice(2, 4), slice(4, 5)):
        assert np.linalg.norm(B[sl]) == pytest.approx(np.linalg.norm(C[:, sl]), rel=1e-12)
    # the balance holds for small directions and residues too (norms far below 1)
    A, B, C = idm._realise(LAM, SIG, 1e-3 * BC, 1e-4 * BR, 1e-5 * CC, 1e-6 * CR)
    np.testing.assert_allclose(ss_response(A, B, C, S),
                               pole_residue(S, LAM, SIG, 1e-3 * BC, 1e-4 * BR, 1e-5 * CC, 1e-6 * CR), rtol=1e-11)
    for sl in (slice(0, 2), slice(2, 4), slice(4, 5)):
        assert np.linalg.norm(B[sl]) == pytest.approx(np.linalg.norm(C[:, sl]), rel=1e-12)
    # two real poles after the pairs: each on its own diagonal entry
    sig2, Br2, Cr2 = np.array([-30.0, -7.0]), np.vstack([BR, [[1.0, 0.2, -0.5]]]), np.column_stack([CR, [0.3, 0.9]])
    A, B, C = idm._realise(LAM, sig2, BC, Br2, CC, Cr2)
    np.testing.assert_allclose(ss_response(A, B, C, S), pole_residue(S, LAM, sig2, BC, Br2, CC, Cr2), rtol=1e-11)
    np.testing.assert_allclose(np.diag(A)[4:], [-30.0, -7.0])
    assert np.count_nonzero(A) == 10
    # only pairs, and only real poles
    A, B, C = idm._realise(LAM[:1], np.zeros(0), BC[:1], np.zeros((0, 3)), CC[:, :1], np.zeros((2, 0)))
    np.testing.assert_allclose(ss_response(A, B, C, S),
                               pole_residue(S, LAM[:1], np.zeros(0), BC[:1], np.zeros((0, 3)), CC[:, :1],
                                            np.zeros((2, 0))), rtol=1e-11)
    A, B, C = idm._realise(np.zeros(0), SIG, np.zeros((0, 3)), BR, np.zeros((2, 0)), CR)
    assert A.shape == (1, 1) and B.shape == (1, 3) and C.shape == (2, 1)
    np.testing.assert_allclose(C @ B, np.outer(CR[:, 0], BR[0]), rtol=1e-13)
    assert np.linalg.norm(B) == pytest.approx(np.linalg.norm(C), rel=1e-13)


def test_theta_bounds_are_the_documented_box() -> None:
    prob = problem()
    lo, hi = idm._theta_bounds(prob, 5.0, 100.0)
    np.testing.assert_allclose(lo[:2], math.log(5e-3), rtol=1e-14)
    np.testing.assert_allclose(hi[:2], math.log(1e5), rtol=1e-14)
    np.testing.assert_allclose(lo[2:4], scipy.special.logit(1e-6), rtol=1e-14)
    np.testing.assert_allclose(hi[2:4], scipy.special.logit(0.999), rtol=1e-14)
    assert lo[4] == pytest.approx(math.log(5e-3), rel=1e-14) and hi[4] == pytest.approx(math.log(1e5), rel=1e-14)
    assert np.all(np.isneginf(lo[5:])) and np.all(np.isposinf(hi[5:])) and lo.size == 15


@pytest.mark.parametrize("transpose", [False, True])
def test_fit_order_reproduces_exact_data(transpose: bool) -> None:
    # 2 outputs x 1 input, two pairs and a real pole; transposed (1 x 2) the dual realisation is fitted
    Y = pole_residue(S, LAM, SIG, BC[:, :1], BR[:, :1], CC, CR)
    if transpose:
        Y = np.transpose(Y, (1, 0, 2))
    fit = idm._fit_order(S, Y, np.ones(Y.shape), 5, 1)
    assert fit.A.shape == (5, 5) and fit.B.shape == (Y.shape[1], 5)[::-1] and fit.C.shape == (Y.shape[0], 5)
    np.testing.assert_allclose(ss_response(fit.A, fit.B, fit.C, S), Y, rtol=1e-7, atol=1e-9 * np.abs(Y).max())
    lam = np.linalg.eigvals(fit.A)
    np.testing.assert_allclose(np.sort_complex(lam), np.sort_complex(np.r_[LAM, np.conj(LAM), SIG]), rtol=1e-7)
    assert fit.converged and fit.iterations >= 1 and fit.cost < 1e-12 * float(np.sum(np.abs(Y) ** 2))
    assert fit.n_params == idm._n_params(5, 2, 1, 1) == 5 + 2 * 5


def test_fit_order_with_a_missing_channel_and_relative_degree_two() -> None:
    Bc1, Br1 = BC[:, :1].copy(), np.array([[1.0]])
    Cr1 = -(2 * (CC * Bc1[:, 0][None, :]).real).sum(axis=1, keepdims=True)
    Y = pole_residue(S, LAM, SIG, Bc1, Br1, CC, Cr1)
    fit = idm._fit_order(S, Y, np.ones(Y.shape), 5, 2)
    np.testing.assert_allclose(fit.C @ fit.B, 0.0, atol=1e-9 * np.abs(fit.C).max() * np.abs(fit.B).max())
    np.testing.assert_allclose(ss_response(fit.A, fit.B, fit.C, S), Y, rtol=1e-6, atol=1e-8 * np.abs(Y).max())
    assert fit.n_params == idm._n_params(5, 2, 1, 2) == 5 + 2 * 4
    # 2 x 3 grid with one channel not measured (weight 0): the fit holds on the others
    Y = pole_residue(S, LAM, SIG, BC, BR, CC, CR)
    W = np.ones(Y.shape)
    W[1, 0] = 0.0
    fit = idm._fit_order(S, Y, W, 5, 1)
    G = ss_response(fit.A, fit.B, fit.C, S)
    np.testing.assert_allclose(G, Y, rtol=1e-6, atol=1e-8 * np.abs(Y).max())


def test_n_params_counts_poles_directions_and_residues() -> None:
    # p = 2, m = 3, order 5 (two pairs, one real): poles 5, directions on the smaller side (2 - 1) x 5,
    # residues on the larger side 3 x 5 (minus min(2, 5) under C B = 0)
    assert idm._n_params(5, 2, 3, 1) == 5 + 5 + 15
    assert idm._n_params(5, 3, 2, 1) == 25
    assert idm._n_params(5, 2, 3, 2) == 5 + 5 + 3 * 3
    assert idm._n_params(1, 3, 3, 2) == 1 + 2 + 0  # the constraint cannot remove more than there is
    assert idm._n_params(4, 1, 1, 1) == 8 and idm._n_params(4, 1, 1, 2) == 7
    prob = idm._Problem(S, np.zeros((3, 2, S.size), complex), np.ones((3, 2, S.size)), 2, 1, [0, 0], [0], 2)
    assert prob.n_params() == idm._n_params(5, 3, 2, 2)


def test_pole_table_of_a_block_diagonal_matrix() -> None:
    A = np.zeros((5, 5))
    A[0, 0] = -7.0
    A[1:3, 1:3] = [[-3.0, -4.0], [4.0, -3.0]]
    A[3:5, 3:5] = [[-1.0, -1.0], [1.0, -1.0]]
    rows = idm._pole_table(A)
    assert [r["omega_n_rad_s"] for r in rows] == pytest.approx([math.sqrt(2.0), 5.0, 7.0], rel=1e-14)
    assert [r["zeta"] for r in rows] == pytest.approx([1 / math.sqrt(2.0), 0.6, 1.0], rel=1e-13)
    assert [r["real"] for r in rows] == [False, False, True]
    assert rows[1]["re"] == pytest.approx(-3.0, rel=1e-14) and rows[1]["im"] == pytest.approx(4.0, rel=1e-14)
    assert rows[2]["re"] == -7.0 and rows[2]["im"] == 0.0
    assert set(rows[0]) == {"omega_n_rad_s", "zeta", "real", "re", "im"} and isinstance(rows, tuple)


def test_weak_modes_are_those_below_five_percent_of_the_noise_energy() -> None:
    # a strong pair, a weak pair and a weak real pole on 2 x 1 channels, of which one is measured
    A = np.zeros((5, 5))
    A[0:2, 0:2] = [[-2.0, -20.0], [20.0, -2.0]]
    A[2:4, 2:4] = [[-3.0, -60.0], [60.0, -3.0]]
    A[4, 4] = -30.0
    B = np.array([[1.0], [0.5], [1.0], [0.0], [1.0]])
    C = np.array([[1.0, 0.0, 1e-3, 0.0, 2e-3], [5.0, 5.0, 5.0, 5.0, 5.0]])
    fit = idm._Fit(A, B, C, 1, 1, True, "", 0.0)
    w = S.imag
    fd = FrequencyData(w, (("y", "u"),), np.ones((1, w.size), complex))
    sigma = np.full((1, w.size), 0.02)
    out = idm._weak_modes(fit, fd, ["y", "z"], ["u"], sigma)
    share = {}
    for sl in (slice(0, 2), slice(2, 4), slice(4, 5)):
        g = ss_response(A[sl, sl], B[sl], C[:1, sl], S)[0, 0]
        share[sl.start] = float(np.sum(np.abs(g) ** 2) / np.sum(sigma**2))
    assert share[0] > 0.05 and share[2] < 0.05 and share[4] < 0.05
    assert len(out) == 2
    (w2, z2, s2), (w4, z4, s4) = out
    assert w2 == pytest.approx(math.hypot(3.0, 60.0), rel=1e-12) and z2 == pytest.approx(3.0 / w2, rel=1e-12)
    assert s2 == pytest.approx(share[2], rel=1e-9)
    assert w4 == pytest.approx(30.0, rel=1e-12) and z4 == 1.0 and s4 == pytest.approx(share[4], rel=1e-9)
    # between the two: a share of 0.049 is reported, one of 0.051 is not
    for target, reported in ((0.049, True), (0.051, False)):
        C2 = C.copy()
        C2[0, 4] = 2e-3 * math.sqrt(target / share[4])
        got = [x for x in idm._weak_modes(idm._Fit(A, B, C2, 1, 1, True, "", 0.0), fd, ["y", "z"], ["u"], sigma)
               if x[1] == 1.0]
        assert bool(got) is reported, target
    assert idm._weak_modes(fit, fd, ["y", "z"], ["u"], 0.0 * sigma) == []  # no noise: nothing is weak


def fake_trial(order: int, crit: float, chi2: float | None, n_params: int | None = None,
               converged: bool = True) -> Any:
    fit = SimpleNamespace(n_params=n_params if n_params is not None else 10 * order, converged=converged)
    metrics = SimpleNamespace(nrmse=0.1 / order, chi2_per_dof=chi2)
    return idm._Trial(order, fit, None, metrics, aic=crit + 0.5, bic=crit)  # type: ignore[arg-type]


def search(crits: dict[int, Any], chi2: dict[int, float | None] | float | None = 1.0, n_data: int = 10**6,
           lowest: int = 1, max_order: int = 12, criterion: str = "bic",
           n_params_for: Any = None) -> tuple[Any, list[Any], list[int]]:
    tried: list[int] = []

    def run(n: int) -> Any:
        tried.append(n)
        c = crits[n]
        if isinstance(c, Exception):
            raise c
        return fake_trial(n, c, chi2[n] if isinstance(chi2, dict) else chi2)

    cands: list[Any] = []
    best = idm._search_orders(run, n_params_for or (lambda n: 10 * n), n_data, lowest, max_order, criterion, cands)
    return best, cands, tried


def test_search_orders_keeps_the_lowest_criterion_and_stops_three_orders_past_the_floor() -> None:
    crits = {1: 10.0, 2: 5.0, 3: 6.0, 4: 7.0, 5: 8.0, 6: 1.0, 7: 0.5}
    best, cands, tried = search(crits)
    assert best.order == 2 and tried == [1, 2, 3, 4, 5]
    assert [c.order for c in cands] == tried
    c = cands[1]
    assert (c.n_params, c.nrmse, c.chi2_per_dof, c.aic, c.bic, c.converged, c.error) == (20, 0.05, 1.0, 5.5, 5.0,
                                                                                         True, None)
    # a new best resets the count
    crits = {1: 10.0, 2: 9.0, 3: 11.0, 4: 12.0, 5: 8.0, 6: 13.0, 7: 14.0, 8: 15.0, 9: 0.0}
    best, _, tried = search(crits)
    assert best.order == 5 and tried == [1, 2, 3, 4, 5, 6, 7, 8]
    # the best not at the noise floor (chi2 1.3 or more, or unknown): no early stop, up to max_order
    crits = {n: 10.0 + abs(n - 2) for n in range(1, 13)}
    for chi2 in (1.3, None):
        best, _, tried = search(crits, chi2=chi2, max_order=9)
        assert best.order == 2 and tried == list(range(1, 10)), chi2
    best, _, tried = search(crits, chi2={n: (1.29 if n == 2 else 5.0) for n in range(1, 13)})
    assert tried == [1, 2, 3, 4, 5]
    # the floor is that of the best so far, not of the last order
    best, _, tried = search(crits, chi2={n: (5.0 if n == 2 else 1.0) for n in range(1, 13)}, max_order=7)
    assert tried == list(range(1, 8))
    # lowest order and criterion aic (= bic + 0.5 here, the same choice; a different one below)
    best, _, tried = search(crits, lowest=2, max_order=3, criterion="aic")
    assert tried == [2, 3] and best.order == 2
    trial_crit = {1: 3.0, 2: 2.0}

    def run(n: int) -> Any:
        t = fake_trial(n, trial_crit[n], 1.0)
        return idm._Trial(n, t.fit, None, t.metrics, aic=[0.0, 1.0, 9.0][n], bic=t.bic)  # type: ignore[arg-type]

    for criterion, order in (("aic", 1), ("bic", 2)):
        assert idm._search_orders(run, lambda n: 1, 100, 1, 2, criterion, []).order == order


def test_search_orders_stops_before_the_data_run_out_and_records_failures() -> None:
    crits: dict[int, Any] = {1: 5.0, 2: NotConvergedError("no", field="order"), 3: 4.0, 4: 3.0, 5: 2.0}
    best, cands, tried = search(crits, chi2=9.0, n_data=40, n_params_for=lambda n: 10 * n)
    assert tried == [1, 2, 3] and best.order == 3  # order 4 needs 40 parameters: as many as the data
    bad = cands[1]
    assert (bad.order, bad.n_params, bad.chi2_per_dof, bad.aic, bad.bic, bad.converged) == (2, 20, None, None, None,
                                                                                            False)
    assert math.isnan(bad.nrmse) and "no" in bad.error
    crits = {1: np.linalg.LinAlgError("singular"), 2: NotConvergedError("stuck", field="order")}
    with pytest.raises(NotConvergedError) as err:
        search(crits, max_order=2)
    assert err.value.field == "order" and "singular" in err.value.detail and "stuck" in err.value.detail


def test_candidate_to_dict() -> None:
    c = idm.Candidate(3, 12, 0.25, None, math.nan, 7.5, False, "why")
    assert c.to_dict() == {"order": 3, "n_params": 12, "nrmse": 0.25, "chi2_per_dof": None, "aic": None,
                           "bic": 7.5, "converged": False, "error": "why"}
    assert idm.Candidate(1, 2, math.nan, 1.5, 2.5, 3.5, True).to_dict() == {
        "order": 1, "n_params": 2, "nrmse": None, "chi2_per_dof": 1.5, "aic": 2.5, "bic": 3.5, "converged": True,
        "error": None}


def test_weights_of_each_kind() -> None:
    G = np.array([[1.0, 10.0, 1e-4, 50.0], [0.0, 0.0, 0.0, 0.0]], dtype=complex)
    fd = FrequencyData(np.array([1.0, 2.0, 3.0, 4.0]), (("y", "u"), ("z", "u")), G)
    noise = SimpleNamespace(sigma=np.full(G.shape, 0.5))
    w, used = idm._weights(fd, "relative", noise)  # type: ignore[arg-type]
    assert used == "relative"
    # 1 / max(|G|, 1 % of the channel's peak); a channel of zeros weighs 1
    np.testing.assert_allclose(w, [[1.0, 0.1, 2.0, 0.02], [1.0, 1.0, 1.0, 1.0]], rtol=1e-14)
    w, used = idm._weights(fd, "auto", noise)  # type: ignore[arg-type]
    assert used == "relative" and w[0, 2] == 2.0
    w, used = idm._weights(fd, "estimated", noise)  # type: ignore[arg-type]
    assert used == "estimated" and np.all(w == 2.0)
    w, used = idm._weights(fd, "none", noise)  # type: ignore[arg-type]
    assert used == "none" and np.all(w == 1.0) and w.shape == G.shape
    std = np.full(G.shape, 0.25)
    fd2 = FrequencyData(fd.omega_rad_s, fd.channels, G, std=std)
    for kind in ("auto", "std"):
        w, used = idm._weights(fd2, kind, noise)  # type: ignore[arg-type]
        assert used == "std" and np.all(w == 4.0)
    with pytest.raises(InvalidParameterError) as err:
        idm._weights(fd, "std", noise)  # type: ignore[arg-type]
    assert err.value.field == "weighting" and "std or coherence" in err.value.detail
    with pytest.raises(InvalidParameterError) as err:
        idm._weights(fd, "Relative", noise)  # type: ignore[arg-type]
    assert err.value.field == "weighting"


def test_grid_places_each_channel() -> None:
    w = np.array([1.0, 2.0])
    G = np.array([[1, 2], [3, 4], [5, 6]], dtype=complex)
    fd = FrequencyData(w, (("b", "u"), ("a", "v"), ("a", "u")), G)
    Y, Wt, outs, ins = idm._grid(fd, 10.0 * G.real)
    assert outs == list(fd.outputs) and ins == list(fd.inputs)
    for k, (o, i) in enumerate(fd.channels):
        np.testing.assert_array_equal(Y[outs.index(o), ins.index(i)], G[k])
        np.testing.assert_array_equal(Wt[outs.index(o), ins.index(i)], 10.0 * G[k].real)
    assert np.count_nonzero(Wt) == 6 and Y.shape == (2, 2, 2) and Wt.dtype == np.float64


def test_check_state_form_and_request_directly() -> None:
    idm._check_state_form("modal", "auto", ["y"], False)
    idm._check_state_form("measured_outputs", 2, ["y"], True)  # y and dy: two outputs
    idm._check_state_form("measured_outputs", 2, ["y", "z"], False)
    for args, field in ((("measured_outputs", 1, ["y"], True), "state_form"),
                        (("measured_outputs", 3, ["y", "z"], False), "state_form"),
                        (("measured_outputs", "auto", ["y"], False), "state_form"),
                        (("modal", 2, ["y", "dy"], True), "velocity_outputs")):
        with pytest.raises(InvalidParameterError) as err:
            idm._check_state_form(*args)  # type: ignore[arg-type]
        assert err.value.field == field, args
    with pytest.raises(InvalidParameterError) as err:
        idm._check_state_form("modal", 2, ["y", "dy"], True)
    assert "['ddy']" not in err.value.detail and "dy" in err.value.detail
    idm._check_state_form("modal", 2, ["y", "dz"], True)
    idm._check_request(2, 2, 2)
    idm._check_request(1, 1, 1)
    for args in ((0, 5, 1), (3, 2, 1), (1, 5, 2), (True, 5, 1), (2.0, 5, 1)):
        with pytest.raises(InvalidParameterError) as err:
            idm._check_request(*args)  # type: ignore[arg-type]
        assert err.value.field == "order", args


def light_residual(wn: float, zeta: float, amp: float, w: np.ndarray) -> np.ndarray:
    """(1, F) response amp * wn^2 / (s^2 + 2 zeta wn s + wn^2): one mode, no noise."""
    s = 1j * w
    return (amp * wn**2 / (s**2 + 2 * zeta * wn * s + wn**2))[None, :]


def test_light_modes_left_in_an_exact_residual() -> None:
    w = np.linspace(100.0, 400.0, 60)
    fd = FrequencyData(w, (("y", "u"),), np.ones((1, w.size), complex))
    sigma = np.full((1, w.size), 1e-3)
    band = (100.0, 400.0)
    found = idm._light_modes_left(fd, light_residual(250.0, 0.01, 1.0, w), sigma, band)
    assert len(found) >= 1
    near = [f for f in found if abs(f[0] - 250.0) < 1.0]
    assert len(near) == 1 and near[0][0] == pytest.approx(250.0, rel=1e-6) and near[0][1] == pytest.approx(0.01,
                                                                                                            rel=1e-4)
    assert found == sorted(found)
    # heavily damped, or outside the band: not a light mode left out
    assert [f for f in idm._light_modes_left(fd, light_residual(250.0, 0.25, 1.0, w), sigma, band)
            if abs(f[0] - 250.0) < 50.0] == []
    assert [f for f in idm._light_modes_left(fd, light_residual(250.0, 0.01, 1.0, w), sigma, (100.0, 249.0))
            if abs(f[0] - 250.0) < 1.0] == []
    assert [f for f in idm._light_modes_left(fd, light_residual(250.0, 0.01, 1.0, w), sigma, (251.0, 400.0))
            if abs(f[0] - 250.0) < 1.0] == []


def test_light_modes_left_only_beyond_the_noise() -> None:
    # the weighted misfit 2 sum |r / sigma|^2 against its noise expectation 2 N: a residual at 1.2 times
    # the noise has an excess and the mode is named; at 0.9 times there is nothing beyond the noise
    w = np.linspace(100.0, 400.0, 60)
    fd = FrequencyData(w, (("y", "u"),), np.ones((1, w.size), complex))
    g = light_residual(250.0, 0.01, 1.0, w)
    sigma = np.ones(g.shape)
    unit = math.sqrt(g.size / float(np.sum(np.abs(g) ** 2)))  # scale with sum |r / sigma|^2 = N
    for ratio, named in ((1.2, True), (0.9, False)):
        got = idm._light_modes_left(fd, g * unit * math.sqrt(ratio), sigma, (100.0, 400.0))
        assert any(abs(a - 250.0) < 1.0 for a, _ in got) is named, ratio
    # too few points for even two pairs (2 F <= 8 K): nothing is tried
    w4 = w[[10, 20, 30, 40]]
    fd4 = FrequencyData(w4, (("y", "u"),), np.ones((1, 4), complex))
    assert idm._light_modes_left(fd4, light_residual(250.0, 0.01, 1.0, w4), np.full((1, 4), 1e-3), (100.0, 400.0)) == []
    # 2 F = 16 K: four poles are not tried (16 <= 16), two are
    w8 = np.linspace(200.0, 300.0, 8)
    fd8 = FrequencyData(w8, (("y", "u"),), np.ones((1, 8), complex))
    got = idm._light_modes_left(fd8, light_residual(250.0, 0.01, 1.0, w8), np.full((1, 8), 1e-3), (100.0, 400.0))
    assert len(got) == 1 and got[0][0] == pytest.approx(250.0, rel=1e-6)


def small_fit() -> tuple[Any, StateSpace]:
    A = np.array([[-2.0, -200.0], [200.0, -2.0]])
    B = np.array([[1.0], [0.0]])
    C = np.array([[1.0, 0.0]])
    return idm._Fit(A, B, C, 4, 7, True, "ok", 0.0), StateSpace.from_arrays(A, B, C, inputs=["u"], outputs=["y"])


def test_fit_warnings_each_condition() -> None:
    fit, sys = small_fit()
    w = np.linspace(150.0, 250.0, 40)
    G = frequency_response(sys, w).reshape(1, -1)
    fd = FrequencyData(w, (("y", "u"),), G)
    noise = SimpleNamespace(sigma=np.full(G.shape, 1e-6 * np.abs(G).max()), level=0.1)
    poles = [{"omega_n_rad_s": 200.01, "zeta": 0.01, "real": False}]
    band = (150.0, 250.0)

    def warn(fit: Any = fit, poles: Any = poles, chi2: float | None = 1.0, noise: Any = noise,
             band: tuple[float, float] = band) -> list[str]:
        best = idm._Trial(2, fit, sys, SimpleNamespace(chi2_per_dof=chi2), 0.0, 0.0)  # type: ignore[arg-type]
        return idm._fit_warnings(best, poles, band, fd, noise, ["y"], ["u"])

    assert warn() == []
    assert warn(chi2=None) == []
    t = warn(fit=idm._Fit(fit.A, fit.B, fit.C, 4, 7, False, "the reason", 0.0))
    assert len(t) == 1 and "did not converge (the reason)" in t[0]
    t = warn(poles=[{"omega_n_rad_s": 300.0, "zeta": 0.05, "real": False}, {"omega_n_rad_s": 120.0, "zeta": 1.0,
                                                                            "real": True}])
    assert len(t) == 2 and "pole pair (zeta 0.05) at 300 rad/s" in t[0] and "real pole at 120 rad/s" in t[1]
    assert "[150, 250]" in t[0]
    assert warn(poles=[{"omega_n_rad_s": 150.0, "zeta": 0.1, "real": False},
                       {"omega_n_rad_s": 250.0, "zeta": 0.1, "real": False}]) == []  # the band is closed
    t = warn(chi2=1.6)
    assert len(t) == 1 and "misfit is 1.26 times the noise level" in t[0] and "1.6" in t[0]
    assert warn(chi2=1.4) == []
    t = warn(noise=SimpleNamespace(sigma=noise.sigma, level=0.31))
    assert len(t) == 1 and "noise is 0.31 of the response" in t[0]
    assert warn(noise=SimpleNamespace(sigma=noise.sigma, level=0.29)) == []
    # a mode under 5 % of the noise energy: the pair named by frequency and damping, a real pole as such
    big = np.full(G.shape, 10.0 * np.abs(G).max())
    t = warn(noise=SimpleNamespace(sigma=big, level=0.1))
    assert len(t) == 1 and "the pair at 200 rad/s (zeta 0.01) carries" in t[0] and "hardly support" in t[0]
    share = float(np.sum(np.abs(G) ** 2) / np.sum(big**2))  # the block is the whole model here
    assert f"carries {100 * share:.2g} % of the noise energy" in t[0]
    A = np.array([[-200.0]])
    rfit = idm._Fit(A, np.array([[1.0]]), np.array([[1.0]]), 2, 1, True, "", 0.0)
    best = idm._Trial(1, rfit, sys, SimpleNamespace(chi2_per_dof=1.0), 0.0, 0.0)  # type: ignore[arg-type]
    t = idm._fit_warnings(best, [], band, fd, SimpleNamespace(sigma=np.full(G.shape, 1.0), level=0.1), ["y"], ["u"])
    assert len(t) == 1 and "the real pole at 200 rad/s carries" in t[0]
    # the misfit check names a light mode left in the residual (here: the whole response is residual)
    zero = idm._Fit(fit.A, fit.B, 0.0 * fit.C, 4, 7, True, "", 0.0)
    zsys = StateSpace.from_arrays(fit.A, fit.B, 0.0 * fit.C, inputs=["u"], outputs=["y"])
    best = idm._Trial(2, zero, zsys, SimpleNamespace(chi2_per_dof=50.0), 0.0, 0.0)  # type: ignore[arg-type]
    t = idm._fit_warnings(best, poles, band, fd, noise, ["y"], ["u"])
    light = [x for x in t if "lightly damped mode near 200 rad/s (zeta about 0.01)" in x]
    assert len(light) == 1 and "order 2 covers" in light[0]


def test_identify_on_a_sub_band_and_a_chosen_input() -> None:
    # two inputs measured, one chosen; the band cut to [150, 300]
    G = frequency_response(one_mode(), W).reshape(1, -1)
    fd = FrequencyData(W, (("y", "u"), ("y", "v")), np.vstack([G, 1e3 * G]), std=1e-6 * np.ones((2, W.size)))
    before = time.perf_counter()
    res = identify(fd, 2, inputs=["u"], omega_min_rad_s=150.0, omega_max_rad_s=300.0)
    after = time.perf_counter()
    keep = (W >= 150.0) & (W <= 300.0)
    assert res.band_rad_s == (W[keep][0], W[keep][-1]) and res.model.inputs == ("u",)
    assert res.fit.n_data == 2 * int(keep.sum()) and 0.0 < res.elapsed_s <= after - before
    assert pair(res)["omega_n_rad_s"] == pytest.approx(WN, rel=1e-6)
    np.testing.assert_allclose(frequency_response(res.model, W[keep]).reshape(1, -1), G[:, keep], rtol=1e-5)


def test_information_criteria_in_the_weighted_units_of_a_relative_fit() -> None:
    # relative weighting: chi2_w = 2 sum |w e|^2 / mean((w sigma)^2), the fit's own objective over the noise
    # variance per real part (E|e|^2 = sigma^2 for the complex error: sigma^2 / 2 each for re and im)
    fd = data(level=1e-2, std=False, seed=4)
    res = identify(fd, 2, weighting="relative")
    g = np.abs(fd.response)
    w = 1.0 / np.maximum(g, 1e-2 * g.max())
    e = fd.response - frequency_response(res.model, W).reshape(1, -1)
    chi2_w = 2.0 * float(np.sum(np.abs(w * e) ** 2)) / float(np.mean((w * res.noise.sigma) ** 2))
    N = 2 * W.size
    np.testing.assert_allclose(res.aic, chi2_w + 2 * res.n_params, rtol=1e-6)
    np.testing.assert_allclose(res.bic, chi2_w + res.n_params * math.log(N), rtol=1e-6)


def test_auto_order_with_relative_degree_two_starts_at_two() -> None:
    fd = data(std=True, w=np.linspace(100.0, 400.0, 40))
    res = identify(fd, "auto", max_order=3, relative_degree=2)
    assert [c.order for c in res.candidates] == [2, 3] and res.order == 2 and res.relative_degree == 2


def test_coherence_weights_are_one_over_the_single_average_sigma() -> None:
    # sigma^2 = |G|^2 (1 - gamma^2) / (gamma^2 n) with n = 1: the number of averages only scales all alike
    w = np.linspace(100.0, 400.0, 30)
    G = frequency_response(one_mode(), w).reshape(1, -1)
    coh = np.linspace(0.5, 0.9, w.size)[None, :]
    fd = FrequencyData(w, (("y", "u"),), G, coherence=coh)
    for kind in ("auto", "std"):
        wt, used = idm._weights(fd, kind, None)  # type: ignore[arg-type]
        assert used == "coherence"
        np.testing.assert_allclose(wt, 1.0 / (np.abs(G) * np.sqrt((1 - coh) / coh)), rtol=1e-12)


def test_verify_realisation_refuses_a_changed_response() -> None:
    sys = one_mode()
    big = StateSpace.from_arrays(sys.A, 1e6 * sys.B, sys.C, inputs=["u"], outputs=["y"])  # |G| up to about 50
    fd = data(w=np.linspace(150.0, 250.0, 20))
    g_max = float(np.abs(frequency_response(big, fd.omega_rad_s)).max())
    assert g_max > 10.0
    for rel, ok in ((1e-8, True), (3e-7, True), (3e-6, False), (1e-3, False)):
        other = StateSpace.from_arrays(big.A, big.B, (1 + rel) * big.C, inputs=["u"], outputs=["y"])
        if ok:
            idm._verify_realisation(other, big, fd)
        else:
            with pytest.raises(NotConvergedError) as err:
                idm._verify_realisation(other, big, fd)
            assert err.value.field == "state_form"
    idm._verify_realisation(big, big, fd)


def test_the_model_states_the_measurement_units() -> None:
    G = frequency_response(one_mode(), W).reshape(1, -1)
    fd = FrequencyData(W, (("y", "u"),), G, std=1e-9 * np.ones(G.shape), units={"length": "mm", "force": "kN"})
    res = identify(fd, 2)
    assert res.model.units["length"] == "mm" and res.model.units["force"] == "kN"
    assert res.fit_dict()["units"] == dict(res.model.units)


def test_check_options_directly() -> None:
    # max_order 1 is a positive integer; the relative degree is 1, or 2 with velocity outputs
    assert idm._check_options("modal", "bic", None, False, 1, None, None, None) == 1
    assert idm._check_options("measured_outputs", "aic", None, True, 1, 1.0, 2.0, 1.0) == 2
    assert idm._check_options("modal", "bic", 2, False, 1, None, None, None) == 2
    for args, field in ((("modal", "bic", None, False, 0, None, None, None), "max_order"),
                        (("modal", "bic", 1, True, 3, None, None, None), "relative_degree"),
                        (("modal", "bic", None, False, 3, 2.0, 2.0, None), "omega_max_rad_s")):
        with pytest.raises(InvalidParameterError) as err:
            idm._check_options(*args)  # type: ignore[arg-type]
        assert err.value.field == field, args


def test_vf_residues_with_two_real_poles() -> None:
    sig2, Br2, Cr2 = np.array([-30.0, -7.0]), np.vstack([BR, [[1.0, 0.2, -0.5]]]), np.column_stack([CR, [0.3, 0.9]])
    data = pole_residue(S, LAM, sig2, BC, Br2, CC, Cr2).reshape(6, S.size)
    rc, rr = idm._vf_residues(S, data, np.ones(data.shape), LAM, sig2)
    assert rc.shape == (6, 2) and rr.shape == (6, 2)
    np.testing.assert_allclose(rc, np.einsum("ok,ki->oik", CC, BC).reshape(6, 2), rtol=1e-9)
    np.testing.assert_allclose(rr, np.einsum("oj,ji->oij", Cr2, Br2).reshape(6, 2), rtol=1e-9, atol=1e-12)


def test_vector_fitting_moves_marginal_and_slightly_unstable_poles_left() -> None:
    # an undamped pair (Re exactly 0 in the data) is placed at -1e-6 |p|; a pair at Re +0.5 is mirrored
    w0 = 47.3
    G = (1.0 / (S**2 + w0**2))[None, :]
    pairs, reals, _ = idm.vector_fit_poles(S, G, np.ones(G.shape), 2)
    assert reals.size == 0 and pairs.size == 1
    assert pairs[0].imag == pytest.approx(w0, rel=1e-9)
    assert pairs[0].real == pytest.approx(-1e-6 * w0, rel=1e-3)
    lam = np.array([0.5 + 30.0j])
    G = pole_residue(S, lam, np.zeros(0), np.ones((1, 1)), np.zeros((0, 1)), np.array([[1.0 - 2j]]),
                     np.zeros((1, 0))).reshape(1, -1)
    pairs, _, _ = idm.vector_fit_poles(S, G, np.ones(G.shape), 2)
    assert abs(pairs[0] - (-0.5 + 30.0j)) < 1e-6


def test_vector_fitting_with_two_real_poles() -> None:
    sig2, Br2, Cr2 = np.array([-30.0, -7.0]), np.vstack([BR, [[1.0, 0.2, -0.5]]]), np.column_stack([CR, [0.3, 0.9]])
    data = pole_residue(S, LAM, sig2, BC, Br2, CC, Cr2).reshape(6, S.size)
    pairs, reals, _ = idm.vector_fit_poles(S, data, np.ones(data.shape), 6)
    np.testing.assert_allclose(pairs, [-3 + 60j, -2 + 20j], rtol=1e-8)
    np.testing.assert_allclose(reals, [-30.0, -7.0], rtol=1e-8)


def test_vector_fitting_stops_on_the_relative_pole_change_at_any_frequency_scale() -> None:
    # the same model 1000 times faster: the relocation still stops after the confirming second step
    k = 1e3
    data = pole_residue(k * S, k * LAM, k * SIG, BC, BR, CC, CR).reshape(6, S.size)
    pairs, reals, done = idm.vector_fit_poles(k * S, data, np.ones(data.shape), 5)
    np.testing.assert_allclose(pairs, k * np.array([-3 + 60j, -2 + 20j]), rtol=1e-8)
    np.testing.assert_allclose(reals, [-k * 30.0], rtol=1e-8)
    assert done == 2


def test_weak_modes_with_two_real_poles_after_a_pair() -> None:
    # blocks: a pair, then two real poles (each its own 1 x 1 block, not a 2 x 2 one)
    A = np.zeros((4, 4))
    A[0:2, 0:2] = [[-2.0, -20.0], [20.0, -2.0]]
    A[2, 2], A[3, 3] = -30.0, -7.0
    B = np.array([[1.0], [0.5], [1.0], [1.0]])
    C = np.array([[1.0, 0.0, 1e-3, 2e-3]])
    fit = idm._Fit(A, B, C, 1, 1, True, "", 0.0)
    fd = FrequencyData(S.imag, (("y", "u"),), np.ones((1, S.size), complex))
    sigma = np.full((1, S.size), 0.02)
    out = idm._weak_modes(fit, fd, ["y"], ["u"], sigma)
    assert [(round(w, 9), z) for w, z, _ in out] == [(30.0, 1.0), (7.0, 1.0)]
    for (_wn, _, share), j in zip(out, (2, 3), strict=True):
        g = ss_response(A[j:j + 1, j:j + 1], B[j:j + 1], C[:, j:j + 1], S)[0, 0]
        assert share == pytest.approx(float(np.sum(np.abs(g) ** 2) / np.sum(sigma**2)), rel=1e-9)


def test_search_orders_keeps_the_lower_order_on_a_tie() -> None:
    best, _, tried = search({1: 7.0, 2: 5.0, 3: 5.0, 4: 6.0, 5: 6.5, 6: 9.0}, max_order=6)
    assert best.order == 2 and tried == [1, 2, 3, 4, 5]


def test_weak_modes_count_only_the_measured_channels() -> None:
    # one output, two inputs, only (y, u) measured: the mode's share is that channel's alone
    A = np.array([[-2.0, -20.0], [20.0, -2.0]])
    B = np.array([[1.0, 100.0], [0.5, 100.0]])
    C = np.array([[1e-2, 0.0]])
    fit = idm._Fit(A, B, C, 1, 1, True, "", 0.0)
    fd = FrequencyData(S.imag, (("y", "u"),), np.ones((1, S.size), complex))
    sigma = np.full((1, S.size), 0.02)
    g = ss_response(A, B[:, :1], C, S)[0, 0]
    share = float(np.sum(np.abs(g) ** 2) / np.sum(sigma**2))
    assert share < 0.05
    out = idm._weak_modes(fit, fd, ["y"], ["u", "v"], sigma)
    assert len(out) == 1 and out[0][2] == pytest.approx(share, rel=1e-9)


def test_problem_design_and_constraint_with_two_real_poles() -> None:
    sig2, Br2, Cr2 = np.array([-30.0, -7.0]), np.vstack([BR, [[1.0, 0.2, -0.5]]]), np.column_stack([CR, [0.3, 0.9]])
    Y = pole_residue(S, LAM, sig2, BC, Br2, CC, Cr2)
    prob = idm._Problem(S, Y, np.ones(Y.shape), 2, 2, [0, 1], [2, 0], 2)
    X = prob.design(LAM, sig2, BC, Br2)
    x = np.column_stack([CC[:, 0].real, CC[:, 0].imag, CC[:, 1].real, CC[:, 1].imag, Cr2])
    np.testing.assert_allclose(np.einsum("ifn,on->oif", X, x), Y, rtol=1e-12)
    E, N = prob.constraint(BC, Br2)
    CB = 2 * np.einsum("ok,ki->oi", CC, BC).real + Cr2 @ Br2
    np.testing.assert_allclose(x @ E.T, CB, rtol=1e-12)
    np.testing.assert_allclose(E @ N, 0.0, atol=1e-13)


def test_light_modes_left_two_modes_need_the_four_pole_fit() -> None:
    w = np.linspace(100.0, 400.0, 60)
    fd = FrequencyData(w, (("y", "u"),), np.ones((1, w.size), complex))
    r = light_residual(250.0, 0.01, 1.0, w) + light_residual(330.0, 0.008, 0.8, w)
    got = idm._light_modes_left(fd, r, np.full(r.shape, 1e-3), (100.0, 400.0))
    assert len(got) == 2
    np.testing.assert_allclose([a for a, _ in got], [250.0, 330.0], rtol=1e-6)
    np.testing.assert_allclose([z for _, z in got], [0.01, 0.008], rtol=1e-4)


def test_light_modes_left_not_named_when_the_fit_explains_little_of_the_excess() -> None:
    # white residual 3 times the noise with a light mode carrying a few per cent of it: no pair
    # explains 30 % of the excess, so none is named
    w = np.linspace(100.0, 400.0, 60)
    fd = FrequencyData(w, (("y", "u"),), np.ones((1, w.size), complex))
    rng = np.random.default_rng(7)
    white = 3.0 * (rng.standard_normal((1, w.size)) + 1j * rng.standard_normal((1, w.size))) / math.sqrt(2)
    mode = light_residual(250.0, 0.01, 1.0, w)
    mode *= 0.2 * math.sqrt(float(np.sum(np.abs(white) ** 2)) / float(np.sum(np.abs(mode) ** 2)))
    assert idm._light_modes_left(fd, white + mode, np.ones((1, w.size)), (100.0, 400.0)) == []
    # the same mode at 3 times the white residual's energy is named
    got = idm._light_modes_left(fd, white + mode * math.sqrt(75.0), np.ones((1, w.size)), (100.0, 400.0))
    assert any(abs(a - 250.0) < 2.0 for a, _ in got)


def test_chi2_per_degree_of_freedom_counts_the_parameters() -> None:
    # chi2 / (N - n_params) with chi2 = 2 sum |e / sigma|^2 from the model's own response
    fd = data(std=True, seed=6)
    res = identify(fd, 2)
    e = fd.response - frequency_response(res.model, W).reshape(1, -1)
    chi2 = 2.0 * float(np.sum(np.abs(e / fd.std) ** 2))
    assert res.fit.chi2_per_dof == pytest.approx(chi2 / (2 * W.size - res.n_params), rel=1e-9)
    assert isinstance(res.iterations, int) and res.iterations >= 1
    # the measured-output form's report: the same count, on the transformed model's response
    mo = identify(fd, 2, velocity_outputs=True, state_form="measured_outputs")
    e = fd.response - frequency_response(mo.model, W)[0].reshape(1, -1)
    chi2 = 2.0 * float(np.sum(np.abs(e / fd.std) ** 2))
    assert mo.fit.chi2_per_dof == pytest.approx(chi2 / (2 * W.size - mo.n_params), rel=1e-9)
