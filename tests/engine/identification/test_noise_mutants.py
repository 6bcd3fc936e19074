"""Noise estimation (app.engine.identification.noise) pinned where the mutation run of
docs/testing.md found it unchecked: the annihilators against a null space computed
directly, the roughness and coherence estimates against the documented construction done
window by window, the floors, the source order and the refusals."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import null_space

from app.engine.core.errors import InvalidParameterError
from app.engine.core.fdata import FrequencyData
from app.engine.identification.noise import (
    NoiseEstimate,
    _log_iqr,
    _smooth_power,
    annihilators,
    estimate_noise,
)
from tests.engine.identification.test_identify_noise import CHANNELS, complex_noise, two_mode_frf


def null_vectors(w: np.ndarray, degree: int) -> np.ndarray:
    """Row j: the unit vector orthogonal to 1, w, ..., w^degree on points j .. j + degree + 1,
    from scipy's null space of the raw Vandermonde matrix (shifted to the window's first point)."""
    q = degree + 2
    rows = []
    for j in range(w.size - q + 1):
        x = w[j:j + q] - w[j]
        V = np.vander(x, degree + 1, increasing=True)
        n = null_space(V.T)
        assert n.shape == (q, 1)
        rows.append(n[:, 0])
    return np.array(rows)


def brute_window_squares(y: np.ndarray, vecs: np.ndarray) -> np.ndarray:
    q = vecs.shape[1]
    return np.array([abs(np.dot(vecs[j], y[j:j + q])) ** 2 for j in range(vecs.shape[0])])


def brute_smooth_power(y: np.ndarray, half: int = 2) -> np.ndarray:
    p = np.abs(y) ** 2
    return np.array([np.mean(p[max(0, i - half):i + half + 1]) for i in range(p.size)])


def brute_spread(z: np.ndarray) -> float:
    z = z[z > 0]
    if z.size < 4:
        return math.inf
    return math.log(np.percentile(z, 75) / np.percentile(z, 25))


@pytest.mark.parametrize("degree", [0, 1, 3, 5])
def test_annihilators_are_the_windows_null_vectors(degree: int) -> None:
    w = np.array([1.0, 1.5, 1.7, 2.6, 3.0, 3.1, 4.4, 5.0, 6.5, 7.0, 9.0, 9.2])
    a = annihilators(w, degree)
    ref = null_vectors(w, degree)
    assert a.shape == (w.size - degree - 1, degree + 2)
    signs = np.sign(np.sum(a * ref, axis=1))
    np.testing.assert_allclose(a, signs[:, None] * ref, atol=1e-9)
    assert a.flags["C_CONTIGUOUS"]


def test_annihilators_default_degree_is_three() -> None:
    w = np.linspace(2.0, 30.0, 15) ** 1.3
    a = annihilators(w)
    ref = null_vectors(w, 3)
    assert a.shape == ref.shape
    np.testing.assert_allclose(np.abs(np.sum(a * ref, axis=1)), 1.0, rtol=1e-9)


def test_annihilators_at_degree_8_on_a_high_band_stay_accurate() -> None:
    # windows of 10 points near 1e3 rad/s: the centred, scaled basis keeps them exact
    w = 1000.0 + np.cumsum(np.linspace(1.0, 2.0, 30))
    a = annihilators(w, 8)
    idx = np.arange(a.shape[0])[:, None] + np.arange(10)[None, :]
    np.testing.assert_allclose(np.linalg.norm(a, axis=1), 1.0, rtol=1e-12)
    for p in range(9):
        poly = ((w - 1020.0) / 20.0) ** p
        assert np.all(np.abs(np.sum(a * poly[idx], axis=1)) < 1e-8 * np.max(np.abs(poly[idx]), axis=1))


@pytest.mark.parametrize("degree", [3, 5, 8])
def test_annihilators_stay_exact_on_a_fine_wide_grid(degree: int) -> None:
    # 1500 points over 20..1500 rad/s: each window is centred on its own mean and scaled by its
    # own span; a basis centred elsewhere (or scaled otherwise) loses digits at degree 3 and more
    w = np.linspace(20.0, 1500.0, 1500)
    a = annihilators(w, degree)
    q = degree + 2
    idx = np.arange(a.shape[0])[:, None] + np.arange(q)[None, :]
    win = w[idx]
    x = (win - win[:, :1]) / (win[:, -1:] - win[:, :1])  # each window on [0, 1]
    for p in range(degree + 1):
        assert np.max(np.abs(np.sum(a * x**p, axis=1))) < 1e-11
    np.testing.assert_allclose(np.linalg.norm(a, axis=1), 1.0, rtol=1e-12)


def test_log_iqr_and_smooth_power_by_hand() -> None:
    # numpy's default (linear) quantiles of 0.1 .. 0.4: 0.175 and 0.325; non-positive values dropped
    z = np.array([0.3, -1.0, 0.1, 0.0, 0.4, 0.2])
    assert _log_iqr(z) == pytest.approx(math.log(0.325 / 0.175), rel=1e-12)
    assert _log_iqr(np.array([1.0, 2.0, 3.0, 0.0])) == math.inf
    assert _log_iqr(np.array([5.0, 1.0, 2.0, 3.0, 4.0])) == pytest.approx(math.log(4.0 / 2.0), rel=1e-12)
    y = np.array([1.0, 2.0j, -3.0, 1 + 1j, 0.5, 4.0, -2.0j, 1.0])
    np.testing.assert_allclose(_smooth_power(y), brute_smooth_power(y, 2), rtol=1e-12)
    np.testing.assert_allclose(_smooth_power(y, 1), brute_smooth_power(y, 1), rtol=1e-12)
    np.testing.assert_allclose(_smooth_power(y, 3), brute_smooth_power(y, 3), rtol=1e-12)


def roughness_reference(y: np.ndarray, w: np.ndarray, degree: int) -> tuple[np.ndarray, list[str]]:
    """The documented construction, window by window: sigma^2 = median / ln 2 of the
    annihilated squares (additive) or of their ratio to the local power (proportional); the
    model whose normalised squares spread least (log interquartile range) is kept."""
    vecs = null_vectors(w, degree)
    q = degree + 2
    sig = np.empty(y.shape)
    models = []
    for k in range(y.shape[0]):
        d = brute_window_squares(y[k], vecs)
        power = brute_smooth_power(y[k])
        pw = np.array([np.dot(vecs[j] ** 2, power[j:j + q]) for j in range(vecs.shape[0])])
        s2_add = np.median(d) / math.log(2.0)
        ok = pw > 0
        rho2 = np.median(d[ok] / pw[ok]) / math.log(2.0) if ok.any() else 0.0
        spread_add = brute_spread(d / s2_add) if s2_add > 0 else math.inf
        spread_prop = brute_spread(d[ok] / (rho2 * pw[ok])) if rho2 > 0 else math.inf
        if spread_prop < spread_add:
            sig[k] = np.sqrt(rho2 * power)
            models.append("proportional")
        else:
            sig[k] = math.sqrt(s2_add)
            models.append("additive")
    return sig, models


@pytest.mark.parametrize("degree", [1, 3])
def test_roughness_estimate_matches_the_construction_window_by_window(degree: int) -> None:
    rng = np.random.default_rng(3)
    w = np.linspace(20.0, 1500.0, 400)
    g = two_mode_frf(w)
    # channel 0 additive noise, channel 1 proportional: a mixed model
    sigma = np.vstack([np.full(w.size, 0.005 * np.max(np.abs(g[0]))), 0.02 * np.abs(g[1])])
    y = g + sigma * complex_noise(rng, g.shape)
    fd = FrequencyData(w, CHANNELS, y)
    est = estimate_noise(fd, degree=degree)
    ref, models = roughness_reference(y, w, degree)
    assert models == ["additive", "proportional"]
    assert est.source == "estimated" and est.model == "mixed:additive,proportional"
    np.testing.assert_allclose(est.sigma, ref, rtol=1e-7)
    assert est.n_averages is None and est.n_averages_estimated is False
    # the same with method forced, and with a std column ignored when "estimated" is forced
    forced = estimate_noise(FrequencyData(w, CHANNELS, y, std=np.ones(y.shape)), method="estimated", degree=degree)
    np.testing.assert_allclose(forced.sigma, ref, rtol=1e-7)
    assert forced.source == "estimated"


def test_default_degree_is_three() -> None:
    rng = np.random.default_rng(4)
    w = np.linspace(20.0, 1500.0, 300)
    g = two_mode_frf(w)[:1]
    y = g + 0.01 * complex_noise(rng, g.shape)
    ref, models = roughness_reference(y, w, 3)
    est = estimate_noise(FrequencyData(w, CHANNELS[:1], y))
    np.testing.assert_allclose(est.sigma, ref, rtol=1e-7)
    assert est.model == models[0]


def test_a_zero_channel_gets_the_absolute_floor_and_an_infinite_level() -> None:
    rng = np.random.default_rng(6)
    w = np.linspace(20.0, 1500.0, 200)
    g = two_mode_frf(w)
    y = np.vstack([g[0] + 1e-3 * complex_noise(rng, w.shape), np.zeros(w.size)])
    est = estimate_noise(FrequencyData(w, CHANNELS, y))
    # an all-zero channel has no roughness: both models spread "infinitely", additive kept
    assert est.model.endswith(",additive") or est.model == "additive"
    np.testing.assert_array_equal(est.sigma[1], 1e-9)
    assert est.per_channel[1] == math.inf
    ref, _ = roughness_reference(y[:1], w, 3)
    np.testing.assert_allclose(est.sigma[0], np.maximum(ref[0], 1e-9 * np.max(np.abs(y[0]))), rtol=1e-7)
    assert est.per_channel[0] == pytest.approx(
        math.sqrt(np.sum(est.sigma[0] ** 2) / np.sum(np.abs(y[0]) ** 2)), rel=1e-12)
    assert est.level == pytest.approx(math.sqrt(np.sum(est.sigma**2) / np.sum(np.abs(y) ** 2)), rel=1e-12)


def test_std_floor_is_relative_to_each_channels_peak() -> None:
    w = np.linspace(1.0, 4.0, 4)
    y = np.array([[2.0, -2.0, 1.0j, 0.5], [0.0, 0.0, 0.0, 0.0], [0.3, 0.1, 0.1, 0.1]], dtype=complex)
    std = np.array([[1e-20, 0.5, 1e-20, 1e-20], [1e-20, 1e-20, 0.25, 1e-20], [0.2, 1e-20, 0.2, 0.2]])
    fd = FrequencyData(w, (("a", "u"), ("b", "u"), ("c", "u")), y, std=std,
                       coherence=np.full(y.shape, 0.5))
    est = estimate_noise(fd)  # std preferred over coherence
    # the floor is 1e-9 of the channel's peak (also below 1: 3e-10), 1e-9 for a zero channel
    expect = np.array([[2e-9, 0.5, 2e-9, 2e-9], [1e-9, 1e-9, 0.25, 1e-9], [0.2, 3e-10, 0.2, 0.2]])
    np.testing.assert_allclose(est.sigma, expect, rtol=1e-12)
    assert est.source == "std" and est.model == "given" and est.n_averages is None
    assert not est.sigma.flags.writeable and est.sigma.dtype == np.float64
    assert est.per_channel[1] == math.inf
    assert est.per_channel[0] == pytest.approx(math.sqrt(np.sum(expect[0] ** 2) / 9.25), rel=1e-12)
    assert est.per_channel[2] == pytest.approx(math.sqrt((0.12 + 9e-20) / 0.12), rel=1e-12)
    assert est.level == pytest.approx(math.sqrt(np.sum(expect**2) / 9.37), rel=1e-12)
    assert est.level_abs == pytest.approx(math.sqrt(np.mean(expect**2)), rel=1e-12)
    d = est.to_dict()
    assert d == {"level": est.level, "level_abs": est.level_abs,
                 "per_channel": [est.per_channel[0], None, est.per_channel[2]],
                 "source": "std", "model": "given", "n_averages": None, "n_averages_estimated": False}
    # forced "std" on the same data, and an all-zero measurement: every level unbounded
    assert estimate_noise(fd, method="std").source == "std"
    z = FrequencyData(w, (("a", "u"),), np.zeros((1, 4), dtype=complex), std=np.full((1, 4), 0.1))
    ez = estimate_noise(z)
    assert ez.level == math.inf and ez.per_channel == (math.inf,)
    assert ez.to_dict()["level"] is None and ez.to_dict()["per_channel"] == [None]
    assert ez.level_abs == pytest.approx(0.1, rel=1e-12)
    # a measurement whose sum |G|^2 is below 1 has a finite level
    sm = FrequencyData(w, (("a", "u"),), np.full((1, 4), 0.1 + 0j), std=np.full((1, 4), 0.01))
    assert estimate_noise(sm).level == pytest.approx(0.1, rel=1e-12)


def test_coherence_with_averages_clips_and_needs_no_roughness() -> None:
    # 5 points are too few for the roughness estimate, but n_averages makes it unneeded
    w = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    y = np.array([[1.0, 2.0, 0.5j, -1.0, 3.0], [4.0, 0.0, 1.0, 1.0, 2.0]], dtype=complex)
    coh = np.array([[0.5, 0.0, 1.0, 0.8, 0.99], [0.9, 0.9, 0.2, 1.0, 0.5]])
    fd = FrequencyData(w, CHANNELS, y, coherence=coh, std=np.ones(y.shape))
    est = estimate_noise(fd, n_averages=8, method="coherence")
    g2 = np.clip(coh, 1e-12, 1.0)
    sig = np.abs(y) * np.sqrt((1 - g2) / (g2 * 8))
    sig = np.maximum(sig, 1e-9 * np.max(np.abs(y), axis=1, keepdims=True))
    np.testing.assert_allclose(est.sigma, sig, rtol=1e-12)
    assert est.sigma[0, 1] == pytest.approx(2.0 * math.sqrt((1 - 1e-12) / (1e-12 * 8)), rel=1e-12)
    assert est.sigma[0, 2] == pytest.approx(3e-9, rel=1e-12)
    assert est.source == "coherence" and est.model == "coherence"
    assert est.n_averages == 8.0 and isinstance(est.n_averages, float) and est.n_averages_estimated is False
    fd2 = FrequencyData(w, CHANNELS, y, coherence=coh)
    assert estimate_noise(fd2, n_averages=8).source == "coherence"  # auto picks the column
    with pytest.raises(InvalidParameterError) as e:
        estimate_noise(fd2)  # without n_averages the roughness is needed: 9 points at degree 3
    assert e.value.field == "omega_rad_s"


def averages_reference(y: np.ndarray, coh: np.ndarray, w: np.ndarray, degree: int) -> float:
    vecs = null_vectors(w, degree)
    q = degree + 2
    shape2 = np.abs(y) ** 2 * (1 - coh) / coh
    ratios = []
    for k in range(y.shape[0]):
        d = brute_window_squares(y[k], vecs)
        s = np.array([np.dot(vecs[j] ** 2, shape2[k, j:j + q]) for j in range(vecs.shape[0])])
        ratios += list(d[s > 0] / s[s > 0])
    return math.log(2.0) / float(np.median(ratios))


def test_averages_from_roughness_match_the_construction_and_skip_coherent_windows() -> None:
    rng = np.random.default_rng(8)
    w = np.linspace(20.0, 1500.0, 300)
    g = two_mode_frf(w)
    coh = np.full(g.shape, 0.9)
    coh[0, 40:80] = 1.0  # no noise there: windows entirely inside have s = 0 and are left out
    coh[1, :] = 0.7
    sigma = np.abs(g) * np.sqrt((1 - coh) / (coh * 30.0))
    y = g + sigma * complex_noise(rng, g.shape)
    fd = FrequencyData(w, CHANNELS, y, coherence=coh)
    est = estimate_noise(fd, degree=2)
    n_ref = averages_reference(y, coh, w, 2)
    assert est.n_averages == pytest.approx(n_ref, rel=1e-9)
    assert est.n_averages_estimated is True and est.source == "coherence" and est.model == "coherence"
    shape2 = np.abs(y) ** 2 * (1 - coh) / coh
    np.testing.assert_allclose(
        est.sigma, np.maximum(np.sqrt(shape2 / n_ref), 1e-9 * np.max(np.abs(y), axis=1, keepdims=True)), rtol=1e-9)


def test_coherence_without_roughness_is_refused() -> None:
    w = np.linspace(1.0, 10.0, 12)
    cubic = (1.0 + 0.1 * w - 0.01 * w**2 + 1e-3 * w**3).astype(complex)[None, :]
    # coherence 1 everywhere: nothing to scale
    with pytest.raises(InvalidParameterError) as e:
        estimate_noise(FrequencyData(w, (("y", "u"),), cubic + 0.1j * np.sin(7 * w), coherence=np.ones((1, 12))))
    assert e.value.field == "coherence"
    assert e.value.detail == "the coherence is 1 everywhere and the data shows no roughness; give std"
    # exact cubic data: the coherence has a shape but the data no roughness (median 0)
    exact = np.zeros((1, 12), dtype=complex)
    with pytest.raises(InvalidParameterError) as e:
        estimate_noise(FrequencyData(w, (("y", "u"),), exact, coherence=np.full((1, 12), 0.5)))
    assert e.value.field == "coherence"


def test_refusals_and_bounds() -> None:
    w = np.linspace(1.0, 10.0, 9)
    fd = FrequencyData(w, (("y", "u"),), (np.sin(w) + 1j * np.cos(3 * w))[None, :])
    for bad in (0, 0.0, -2.0, math.inf, math.nan):
        with pytest.raises(InvalidParameterError) as e:
            estimate_noise(fd, n_averages=bad)
        assert e.value.field == "n_averages" and e.value.detail == "n_averages must be a positive number"
    assert estimate_noise(fd, n_averages=1e-3).source == "estimated"  # positive is enough
    with pytest.raises(InvalidParameterError) as e:
        estimate_noise(fd, method="roughness")  # type: ignore[arg-type]
    assert e.value.field == "method"
    assert e.value.detail == "method must be auto, std, coherence or estimated, not 'roughness'"
    for bad_degree in (-1, 9):
        with pytest.raises(InvalidParameterError) as e:
            estimate_noise(fd, degree=bad_degree)
        assert e.value.field == "degree" and e.value.detail == "degree must lie in 0..8"
    # exactly degree + 6 points is enough, one fewer is not
    assert estimate_noise(fd, degree=3).source == "estimated"
    with pytest.raises(InvalidParameterError) as e:
        estimate_noise(fd, degree=4)
    assert e.value.field == "omega_rad_s"
    assert e.value.detail == "estimating the noise from the data needs at least 10 frequencies; the measurement has 9"
    long = FrequencyData(np.linspace(1.0, 10.0, 14), (("y", "u"),),
                         (np.sin(np.arange(14.0)) + 1j * np.cos(np.arange(14.0) ** 2))[None, :])
    assert estimate_noise(long, degree=8).source == "estimated"
    assert estimate_noise(long, degree=0).source == "estimated"
    with pytest.raises(InvalidParameterError) as e:
        estimate_noise(fd, method="coherence")
    assert e.value.field == "coherence" and e.value.detail == "the measurement has no coherence column"
    with pytest.raises(InvalidParameterError) as e:
        estimate_noise(fd, method="std")
    assert e.value.field == "std" and e.value.detail == "the measurement has no std column"
    # forced coherence with a std column present uses the coherence
    fd2 = FrequencyData(w, (("y", "u"),), fd.response, std=np.ones((1, 9)), coherence=np.full((1, 9), 0.5))
    est = estimate_noise(fd2, method="coherence", n_averages=2)
    np.testing.assert_allclose(est.sigma, np.maximum(np.abs(fd.response) * math.sqrt(0.5), 1e-9 * np.max(np.abs(fd.response))),
                               rtol=1e-12)


def test_noise_estimate_to_dict_keys() -> None:
    e = NoiseEstimate(sigma=np.ones((1, 2)), level=0.1, level_abs=math.nan, per_channel=(0.2, math.inf),
                      source="coherence", model="coherence", n_averages=12.5, n_averages_estimated=True)
    assert e.to_dict() == {"level": 0.1, "level_abs": None, "per_channel": [0.2, None], "source": "coherence",
                           "model": "coherence", "n_averages": 12.5, "n_averages_estimated": True}


def test_piecewise_constant_data_at_degree_0_has_no_roughness_in_either_model() -> None:
    # degree 0: windows of 2 points; a spike every 5 points leaves 3 of every 5 windows exactly
    # zero (0, 0) but with local power (the spike within 2 points): both medians are 0, so no
    # division by a zero rho^2 (a RuntimeWarning, an error here), sigma is the floor, additive
    w = np.arange(1.0, 41.0)
    y = np.where(np.arange(40) % 5 == 0, 1.0, 0.0).astype(complex)
    est = estimate_noise(FrequencyData(w, (("y", "u"),), y[None, :]), degree=0)
    assert est.model == "additive"
    np.testing.assert_array_equal(est.sigma, 1e-9)
