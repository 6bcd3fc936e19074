"""Fit figures (app.engine.identification.fitmetrics) against hand computation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.engine.core.errors import DimensionMismatchError, UnknownChannelError
from app.engine.core.fdata import FrequencyData
from app.engine.core.frequency import direct_response
from app.engine.core.statespace import StateSpace
from app.engine.identification.fitmetrics import fit_metrics, model_response_on
from app.engine.identification.noise import estimate_noise


def small_fd(std: np.ndarray | None = None) -> FrequencyData:
    w = np.array([1.0, 2.0, 3.0])
    g = np.array([[1.0 + 0j, 1j, -1.0], [2.0 + 0j, 2.0 + 0j, 2.0 + 0j]])
    return FrequencyData(w, (("y1", "u"), ("y2", "u")), g, std=std)


def test_figures_match_hand_computation() -> None:
    fd = small_fd()
    model = fd.response.copy()
    model[0] = fd.response[0] * 2.0                      # +6.0206 dB, no phase error
    model[1] = fd.response[1] * np.exp(1j * np.pi / 6)   # 30 degrees, no dB error
    m = fit_metrics(fd, model)
    c0, c1 = m.per_channel
    # channel 1: |e|^2 = |G|^2 = 1 at each point -> nrmse 1; mean of G is (0 + 1j) / 3
    assert c0.nrmse == pytest.approx(1.0, rel=1e-12)
    yc = fd.response[0] - np.mean(fd.response[0])
    assert c0.fit_percent == pytest.approx(100 * (1 - math.sqrt(3.0 / np.sum(np.abs(yc) ** 2))), rel=1e-12)
    assert c0.db_rms == pytest.approx(20 * math.log10(2.0), rel=1e-12)
    assert c0.phase_rms_deg == pytest.approx(0.0, abs=1e-12)
    # channel 2: |e| = 2 |1 - exp(j pi/6)| = 2 * 2 sin(pi/12); constant channel -> fit percent -inf
    e2 = (2 * 2 * math.sin(math.pi / 12)) ** 2
    assert c1.nrmse == pytest.approx(math.sqrt(3 * e2 / 12.0), rel=1e-12)
    assert c1.fit_percent == -math.inf
    assert c1.db_rms == pytest.approx(0.0, abs=1e-12)
    assert c1.phase_rms_deg == pytest.approx(30.0, rel=1e-12)
    # overall: (3 + 3 e2) / (3 + 12)
    assert m.nrmse == pytest.approx(math.sqrt((3 + 3 * e2) / 15.0), rel=1e-12)
    assert m.db_rms == pytest.approx(math.sqrt(3 * (20 * math.log10(2)) ** 2 / 6), rel=1e-12)
    assert m.phase_rms_deg == pytest.approx(math.sqrt(3 * 30.0**2 / 6), rel=1e-12)
    assert m.n_data == 12
    d = m.to_dict()
    assert [(c["output"], c["input"]) for c in d["per_channel"]] == [("y1", "u"), ("y2", "u")]
    assert set(d["per_channel"][0]) >= {"output", "input", "nrmse", "db_rms", "phase_rms_deg"}


def test_information_criteria_by_hand() -> None:
    std = np.full((2, 3), 0.5)
    fd = small_fd(std)
    model = fd.response + 0.5  # |e| = 0.5 everywhere
    noise = estimate_noise(fd)
    m = fit_metrics(fd, model, n_params=3, noise=noise)
    chi2 = 2 * 6 * (0.5 / 0.5) ** 2
    assert m.chi2 == pytest.approx(chi2, rel=1e-12)
    assert m.chi2_per_dof == pytest.approx(chi2 / (12 - 3), rel=1e-12)
    assert m.aic == pytest.approx(chi2 + 6, rel=1e-12)
    assert m.bic == pytest.approx(chi2 + 3 * math.log(12), rel=1e-12)
    assert m.noise_nrmse == pytest.approx(math.sqrt(6 * 0.25 / 15.0), rel=1e-12)
    m2 = fit_metrics(fd, model, n_params=3)
    assert m2.aic == pytest.approx(12 * math.log(6 * 0.25 / 12) + 6, rel=1e-12)
    assert m2.chi2 is None


def test_model_response_on_matches_direct_solves_by_name() -> None:
    A = [[0, 1, 0, 0], [-400, -2, 100, 0], [0, 0, 0, 1], [100, 0, -900, -3]]
    B = [[0, 0], [1, 0], [0, 0], [0, 2]]
    C = [[1, 0, 0, 0], [0, 0, 1, 0]]
    sys = StateSpace.from_arrays(A, B, C, inputs=["u", "w"], outputs=["y_a", "y_t"])
    w = np.array([5.0, 20.0, 31.0])
    # channels in another order, one the model lacks
    fd = FrequencyData(w, (("y_t", "u"), ("y_a", "w"), ("y_x", "u")), np.ones((3, 3), dtype=complex))
    g = model_response_on(sys, fd)
    for f, om in enumerate(w):
        ref = direct_response(sys, 1j * om)
        assert g[0, f] == pytest.approx(ref[1, 0], rel=1e-10)
        assert g[1, f] == pytest.approx(ref[0, 1], rel=1e-10)
    assert np.all(np.isnan(g[2]))
    m = fit_metrics(fd, g)
    assert [(c.output, c.input) for c in m.per_channel] == [("y_t", "u"), ("y_a", "w")]


def test_refusals() -> None:
    fd = small_fd()
    with pytest.raises(DimensionMismatchError):
        fit_metrics(fd, np.ones((2, 2)))
    sys = StateSpace.from_arrays([[-1.0]], [[1.0]], [[1.0]], inputs=["v"], outputs=["z"])
    with pytest.raises(UnknownChannelError):
        model_response_on(sys, fd)
