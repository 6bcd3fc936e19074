"""b_max against Tlusty's single-mode formula, analytic minima and the published models."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.engine.core.errors import UnknownChannelError, UnstableModelError
from app.engine.core.frequency import direct_response
from app.engine.core.statespace import StateSpace
from app.engine.stability.bmax import (
    NoStabilityLimitError,
    b_max,
    cutting_coefficient_to_model_units,
)
from tests.helpers import PUBLISHED_MODELS

REFERENCE = PUBLISHED_MODELS  # the shipped copy of ../shared/reference/published_models.json


def single_mode(m: float, k: float, zeta: float, units: dict[str, str] | None = None) -> StateSpace:
    wn = np.sqrt(k / m)
    c = 2 * zeta * wn * m
    return StateSpace.from_arrays(
        [[0, 1], [-k / m, -c / m]], [[0], [1 / m]], [[1, 0]], inputs=["w"], outputs=["y_t"], units=units
    )


@settings(max_examples=60, deadline=None)
@given(
    zeta=st.floats(0.001, 0.3),
    m=st.floats(0.01, 100.0),
    wn=st.floats(10.0, 1e5),
)
def test_single_mode_matches_tlusty(zeta: float, m: float, wn: float) -> None:
    k = m * wn**2
    r = b_max(single_mode(m, k, zeta))
    np.testing.assert_allclose(r.b_max, 2 * k * zeta * (1 + zeta), rtol=1e-6)
    np.testing.assert_allclose(r.chatter_frequency_rad_s, wn * np.sqrt(1 + 2 * zeta), rtol=1e-6)
    np.testing.assert_allclose(r.min_real_part, -1 / (4 * k * zeta * (1 + zeta)), rtol=1e-6)


def test_double_pole_jordan_block_uses_exact_minimum() -> None:
    # G = 1 / (s + a)^2 realised as a Jordan block (defective A: the Schur path).
    # Re G = (a^2 - w^2) / (a^2 + w^2)^2 has its minimum -1 / (8 a^2) at w = a sqrt(3).
    a = 37.0
    sys = StateSpace.from_arrays([[-a, 1.0], [0.0, -a]], [[0.0], [1.0]], [[1.0, 0.0]],
                                 inputs=["w"], outputs=["y_t"])
    r = b_max(sys)
    np.testing.assert_allclose(r.chatter_frequency_rad_s, a * np.sqrt(3), rtol=1e-9)
    np.testing.assert_allclose(r.b_max, 4 * a**2, rtol=1e-12)


def test_two_modes_against_brute_force_direct_solves() -> None:
    # two coupled modes; the global minimum checked by direct dense solves on a fine grid
    M = np.diag([1.0, 0.3])
    K = np.array([[4e5, -1e5], [-1e5, 2e5]])
    C = 1e-4 * K + 0.5 * M
    n = 2
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-np.linalg.solve(M, K), -np.linalg.solve(M, C)]])
    B = np.vstack([np.zeros((n, 1)), np.linalg.solve(M, [[0.0], [1.0]])])
    Cm = np.array([[0.0, 1.0, 0.0, 0.0]])
    sys = StateSpace.from_arrays(A, B, Cm, inputs=["w"], outputs=["y_t"])
    r = b_max(sys)
    grid = np.linspace(r.chatter_frequency_rad_s * 0.999, r.chatter_frequency_rad_s * 1.001, 2001)
    re = np.array([direct_response(sys, 1j * w)[0, 0].real for w in grid])
    coarse = np.linspace(1.0, 3000.0, 30001)
    re_coarse = np.array([direct_response(sys, 1j * w)[0, 0].real for w in coarse])
    assert r.min_real_part <= re.min() + 1e-15
    assert r.min_real_part <= re_coarse.min() + 1e-15
    np.testing.assert_allclose(r.min_real_part, re.min(), rtol=1e-10)
    assert len(r.local_minima_rad_s) >= 2


def published(which: str, labelling: str = "swapped") -> StateSpace:
    data = json.loads(REFERENCE.read_text())
    e = data[which]
    if which == "eq_5_14_fe_reduced":
        bu, bw = e["B_u_as_printed"], e["B_w_as_printed"]
        if labelling == "swapped":
            bu, bw = bw, bu
    else:
        bu, bw = e["B_u"], e["B_w"]
    return StateSpace.from_arrays(e["A"], np.c_[bu, bw], np.eye(4), inputs=["u", "w"],
                                  outputs=["y_a", "y_t", "dy_a", "dy_t"],
                                  units={"length": "mm", "force": "N"})


@pytest.mark.parametrize(
    "which,labelling,low,high",
    [
        ("eq_5_14_fe_reduced", "swapped", 160.0, 200.0),
        ("eq_5_20_identified", "as printed", 160.0, 200.0),
        # the printed labelling is finite but further off the published 180 N/mm
        ("eq_5_14_fe_reduced", "printed", 200.0, 300.0),
    ],
)
def test_published_models_give_finite_b_max_near_180(which: str, labelling: str, low: float,
                                                     high: float) -> None:
    sys = published(which, labelling)
    r = b_max(sys)
    assert np.isfinite(r.b_max) and low < r.b_max < high
    assert r.b_max_unit == "N/mm"
    # the tool bending mode (about 546 rad/s) sets the chatter frequency
    assert 500 < r.chatter_frequency_rad_s < 600
    ref = direct_response(sys.select(["y_t"], ["w"]), 1j * r.chatter_frequency_rad_s)[0, 0].real
    np.testing.assert_allclose(-1 / (2 * ref), r.b_max, rtol=1e-10)


def test_depth_limit_in_model_units() -> None:
    sys = published("eq_5_20_identified")
    kf = cutting_coefficient_to_model_units(2000.0, sys.units)  # N/mm^2 in an mm, N model
    assert kf == pytest.approx(2000.0)
    r = b_max(sys, cutting_coefficient=kf)
    assert r.depth_limit == pytest.approx(r.b_max / 2000.0)
    assert r.depth_limit_unit == "mm"
    # SI model: same physics, b in N/m, depth in m
    assert cutting_coefficient_to_model_units(2000.0, {"length": "m", "force": "N"}) == pytest.approx(2e9)


def test_refuses_unstable_model_naming_poles() -> None:
    sys = StateSpace.from_arrays([[0, 1], [-1e4, 3.0]], [[0], [1]], [[1, 0]], inputs=["w"], outputs=["y_t"])
    with pytest.raises(UnstableModelError, match=r"1\.5±"):
        b_max(sys)


def test_refuses_channel_never_negative() -> None:
    # first-order low pass: Re G = a / (a^2 + w^2) > 0
    sys = StateSpace.from_arrays([[-5.0]], [[1.0]], [[1.0]], inputs=["w"], outputs=["y_t"])
    with pytest.raises(NoStabilityLimitError) as exc:
        b_max(sys)
    assert exc.value.field == "output"


def test_refuses_unknown_channel() -> None:
    sys = published("eq_5_20_identified")
    with pytest.raises(UnknownChannelError) as exc:
        b_max(sys, output="y_x")
    assert exc.value.field == "output"
    with pytest.raises(UnknownChannelError) as exc:
        b_max(sys, input="f")
    assert exc.value.field == "input"
