"""Noise estimation (app.engine.identification.noise) on data with noise of a known, stated level."""

from __future__ import annotations

import numpy as np
import pytest

from app.engine.core.errors import InvalidParameterError
from app.engine.core.fdata import FrequencyData
from app.engine.identification.noise import annihilators, estimate_noise

CHANNELS = (("y_a", "u"), ("y_t", "w"))


def two_mode_frf(w: np.ndarray) -> np.ndarray:
    """Two lightly damped modes (200 and 540 rad/s) on two channels, by formula."""
    s = 1j * w
    g1 = 1e4 / (s**2 + 2 * 0.05 * 200 * s + 200**2) + 2e4 / (s**2 + 2 * 0.02 * 540 * s + 540**2)
    g2 = 3e4 / (s**2 + 2 * 0.05 * 200 * s + 200**2) - 1e4 / (s**2 + 2 * 0.02 * 540 * s + 540**2)
    return np.vstack([g1, g2])


def complex_noise(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    """Unit complex Gaussian noise, E|e|^2 = 1."""
    return (rng.standard_normal(shape) + 1j * rng.standard_normal(shape)) / np.sqrt(2.0)


@pytest.mark.parametrize("grid", ["linear", "log"])
@pytest.mark.parametrize("kind", ["additive", "proportional"])
def test_known_sigma_is_recovered_from_roughness(grid: str, kind: str) -> None:
    rng = np.random.default_rng(11)
    w = np.linspace(20, 1500, 1500) if grid == "linear" else np.logspace(np.log10(20), np.log10(1500), 1500)
    g = two_mode_frf(w)
    if kind == "additive":
        sigma = 0.005 * np.max(np.abs(g), axis=1, keepdims=True) * np.ones(g.shape)
    else:
        sigma = 0.01 * np.abs(g)  # 1 % relative noise
    fd = FrequencyData(w, CHANNELS, g + sigma * complex_noise(rng, g.shape))
    est = estimate_noise(fd)
    assert est.source == "estimated"
    assert est.model == kind
    # the median of ~1500 exponential squares has a relative spread of ~4 %; allow 12 %
    np.testing.assert_allclose(np.median(est.sigma / sigma, axis=1), 1.0, rtol=0.12)
    true_level = np.sqrt(np.sum(sigma**2) / np.sum(np.abs(g) ** 2))
    assert est.level == pytest.approx(true_level, rel=0.12)


def test_clean_data_has_no_noise_to_find() -> None:
    w = np.linspace(20, 1500, 1500)
    g = two_mode_frf(w)
    est = estimate_noise(FrequencyData(w, CHANNELS, g))
    assert est.level < 1e-5


def test_std_column_is_used_as_given() -> None:
    rng = np.random.default_rng(2)
    w = np.linspace(20, 1500, 300)
    g = two_mode_frf(w)
    std = 0.02 * np.abs(g) + 1e-3
    fd = FrequencyData(w, CHANNELS, g + std * complex_noise(rng, g.shape), std=std)
    est = estimate_noise(fd)
    assert est.source == "std"
    np.testing.assert_allclose(est.sigma, std, rtol=1e-12)
    assert est.level == pytest.approx(np.sqrt(np.sum(std**2) / np.sum(np.abs(fd.response) ** 2)), rel=1e-12)


def test_coherence_with_known_averages_follows_bendat_piersol() -> None:
    w = np.linspace(20, 1500, 200)
    g = two_mode_frf(w)
    coh = np.full(g.shape, 0.9)
    est = estimate_noise(FrequencyData(w, CHANNELS, g, coherence=coh), n_averages=25)
    # complex error variance |H|^2 (1 - gamma^2) / (gamma^2 n_d): 2 x the magnitude variance
    expected = np.abs(g) * np.sqrt(0.1 / (0.9 * 25))
    assert est.source == "coherence" and not est.n_averages_estimated
    np.testing.assert_allclose(est.sigma, expected, rtol=1e-12)


def test_coherence_without_averages_estimates_them() -> None:
    rng = np.random.default_rng(5)
    w = np.linspace(20, 1500, 1500)
    g = two_mode_frf(w)
    coh = 0.95 - 0.3 * np.exp(-(((w - 350.0) / 80.0) ** 2))[None, :] * np.ones((2, 1))
    n_avg = 40.0
    sigma = np.abs(g) * np.sqrt((1 - coh) / (coh * n_avg))
    fd = FrequencyData(w, CHANNELS, g + sigma * complex_noise(rng, g.shape), coherence=coh)
    est = estimate_noise(fd)
    assert est.source == "coherence" and est.n_averages_estimated
    assert est.n_averages == pytest.approx(n_avg, rel=0.15)


def test_annihilators_remove_cubics_and_have_unit_norm() -> None:
    w = np.logspace(1, 3, 40)
    a = annihilators(w, degree=3)
    np.testing.assert_allclose(np.linalg.norm(a, axis=1), 1.0, rtol=1e-12)
    cubic = 2.0 - 0.3 * w + 1e-3 * w**2 - 4e-7 * w**3
    idx = np.arange(a.shape[0])[:, None] + np.arange(5)[None, :]
    scale = np.max(np.abs(cubic[idx]), axis=1)
    assert np.all(np.abs(np.sum(a * cubic[idx], axis=1)) < 1e-9 * scale)


def test_refusals_name_the_field() -> None:
    w = np.linspace(1, 10, 6)
    fd = FrequencyData(w, (("y", "u"),), np.ones((1, 6), dtype=complex))
    with pytest.raises(InvalidParameterError) as exc:
        estimate_noise(fd, method="std")
    assert exc.value.field == "std"
    with pytest.raises(InvalidParameterError) as exc:
        estimate_noise(fd)
    assert exc.value.field == "omega_rad_s"
    with pytest.raises(InvalidParameterError) as exc:
        estimate_noise(fd, n_averages=-1)
    assert exc.value.field == "n_averages"
