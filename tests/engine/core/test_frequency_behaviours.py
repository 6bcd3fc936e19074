"""Frequency-response behaviours pinned against hand-written responses and scipy (issue 18):
feedthrough on both fast paths, the eigenvector-conditioning cut-off, the modal spot check,
and the balancing switch.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

import app.engine.core.frequency as fr
from app.engine.core.frequency import (
    FrequencyEvaluator,
    balanced,
    evaluator,
    frequency_response,
    response,
)
from app.engine.core.statespace import StateSpace

W = np.array([1.0, 50.0, 99.0, 100.0, 101.0, 400.0, 5000.0])


def two_input_mode(D: list[list[float]]) -> StateSpace:
    """x'' + 2 x' + 1e4 x = 3 u1 - 2 u2; y1 = x, y2 = x' (so G is known in closed form)."""
    A = [[0.0, 1.0], [-1e4, -2.0]]
    B = [[0.0, 0.0], [3.0, -2.0]]
    C = [[1.0, 0.0], [0.0, 1.0]]
    return StateSpace.from_arrays(A, B, C, D, inputs=["u1", "u2"], outputs=["y1", "y2"])


def hand_response(D: np.ndarray) -> np.ndarray:
    s = 1j * W
    den = s**2 + 2 * s + 1e4
    x = np.array([3.0 / den, -2.0 / den])  # per input
    g = np.empty((2, 2, W.size), dtype=complex)
    g[0, 0], g[0, 1] = x[0], x[1]
    g[1, 0], g[1, 1] = s * x[0], s * x[1]
    return g + D[:, :, None]


@pytest.mark.parametrize("method", ["modal", "schur", "auto"])
def test_feedthrough_enters_with_its_sign_on_every_path(method: str) -> None:
    D = np.array([[0.25, -0.5], [0.0, 1.5e-3]])
    got = frequency_response(two_input_mode(D.tolist()), W, method=method)
    np.testing.assert_allclose(got, hand_response(D), rtol=1e-12, atol=1e-15)


def test_response_object_keeps_the_feedthrough_per_channel() -> None:
    D = np.array([[0.25, -0.5], [0.0, 1.5e-3]])
    r = response(two_input_mode(D.tolist()), W, outputs=["y2"], inputs=["u2"])
    np.testing.assert_allclose(r.response[0, 0], hand_response(D)[1, 1], rtol=1e-12)
    d = r.to_dict()["channels"][0]
    np.testing.assert_allclose(np.array(d["real"]) + 1j * np.array(d["imag"]), hand_response(D)[1, 1], rtol=1e-12)


@pytest.mark.parametrize(("delta", "method"), [(1e-9, "schur"), (0.5, "modal")])
def test_eigenvector_conditioning_cut_off(delta: float, method: str) -> None:
    # A = [[-1, 1], [0, -1 - delta]]: cond(V) ~ 2 / delta
    A = np.array([[-1.0, 1.0], [0.0, -1.0 - delta]])
    lam, V = np.linalg.eig(A)
    assert (np.linalg.cond(V) > fr.MODAL_COND_LIMIT) == (method == "schur")
    sys = StateSpace.from_arrays(A, [[0.0], [1.0]], [[1.0, 0.0]])
    ev = evaluator(sys)
    assert ev.method == method
    # either way the response is right: G = 1 / ((s + 1)(s + 1 + delta))
    s = 1j * W
    np.testing.assert_allclose(ev.at(W)[0, 0], 1.0 / ((s + 1) * (s + 1 + delta)), rtol=1e-9)


def test_modal_spot_check_detects_a_wrong_modal_form() -> None:
    sys = balanced(two_input_mode([[0.0, 0.0], [0.0, 0.0]]))
    lam, V = np.linalg.eig(sys.A)
    right = np.linalg.solve(V, sys.B.astype(complex))
    good = FrequencyEvaluator("modal", sys.D, poles=lam, left=sys.C @ V, right=right)
    assert fr._modal_is_accurate(sys, good)
    bad = FrequencyEvaluator("modal", sys.D, poles=lam, left=sys.C @ V * (1 + 1e-8), right=right)
    assert not fr._modal_is_accurate(sys, bad)


def test_auto_falls_back_to_schur_when_the_spot_check_fails(monkeypatch: pytest.MonkeyPatch) -> None:
    sys = two_input_mode([[0.1, 0.0], [0.0, 0.0]])
    assert evaluator(sys).method == "modal"
    monkeypatch.setattr(fr, "MODAL_CHECK_RTOL", -1.0)
    ev = evaluator(sys)
    assert ev.method == "schur"
    np.testing.assert_allclose(ev.at(W), hand_response(np.array([[0.1, 0.0], [0.0, 0.0]])), rtol=1e-12,
                               atol=1e-15)


def test_balanced_model_is_scipys_balancing_and_keeps_g() -> None:
    # an FE-like model: displacement states in m, velocity states scaled by 1e9
    A = np.array([[0.0, 1e-9, 0.0, 0.0], [-4e13, -1e2, 2e13, 0.0], [0.0, 0.0, 0.0, 1e-9],
                  [1e13, 0.0, -9e13, -50.0]])
    sys = StateSpace.from_arrays(A, [[0.0], [1e9], [0.0], [0.0]], [[0.0, 0.0, 1.0, 0.0]])
    bal = balanced(sys)
    ref, _ = scipy.linalg.matrix_balance(A, permute=False)
    np.testing.assert_allclose(bal.A, ref, rtol=1e-15, atol=0)
    assert np.linalg.norm(bal.A) < 1e-3 * np.linalg.norm(A)
    # the modal sum cancels above the resonances (sum |terms| / |G| reaches 1.5e5 at 1e4 rad/s),
    # so its round-off is eps * cond(V) (3.9, balanced) * 1.5e5 = 1.2e-10 there; the direct
    # solve is good to eps * Skeel's cond (~7): rtol 1e-9. B or C left unscaled would be O(1).
    for w in (1e3, 4e3, 1e4):
        x = np.linalg.solve(1j * w * np.eye(4) - A, sys.B)
        np.testing.assert_allclose(frequency_response(sys, [w])[0, 0, 0], (sys.C @ x)[0, 0], rtol=1e-9)


def test_already_balanced_model_is_returned_unchanged() -> None:
    sys = StateSpace.from_arrays([[-1.0, 2.0], [-2.0, -1.0]], [[1.0], [0.0]], [[1.0, 0.0]])
    assert balanced(sys) is sys


def test_partly_balanced_model_is_still_balanced() -> None:
    # one state needs scaling, the other does not: the switch must not skip it
    A = np.array([[-1.0, 1e6, 0.0], [1e-6, -2.0, 0.0], [0.0, 0.0, -3.0]])
    sys = StateSpace.from_arrays(A, [[1.0], [1.0], [1.0]], [[1.0, 1.0, 1.0]])
    _, (scale, _) = scipy.linalg.matrix_balance(A, permute=False, separate=True)
    assert np.any(scale == 1.0) and not np.all(scale == 1.0)
    np.testing.assert_allclose(balanced(sys).A, scipy.linalg.matrix_balance(A, permute=False)[0], rtol=1e-15)
