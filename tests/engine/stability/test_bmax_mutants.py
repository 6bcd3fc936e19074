"""b_max behaviours found unpinned by mutation testing (issue 18, docs/testing.md).

Expected values come from closed forms (single modes, first-order lags, the documented
grid construction), finite differences of the response, or dense direct solves.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

import app.engine.stability.bmax as bm
from app.engine.core.errors import InvalidParameterError, NotConvergedError, UnstableModelError
from app.engine.core.frequency import direct_response
from app.engine.core.statespace import StateSpace
from app.engine.stability.bmax import (
    ChannelResponse,
    NoStabilityLimitError,
    _fmt_pole,
    _verify_minimum,
    b_max,
    check_stable,
    cutting_coefficient_to_model_units,
    force_per_length_unit,
    omega_grid,
    real_part_minima,
)


def mode(m: float, wn: float, zeta: float, units: dict[str, str] | None = None) -> StateSpace:
    return StateSpace.from_arrays([[0.0, 1.0], [-wn**2, -2 * zeta * wn]], [[0.0], [1.0 / m]], [[1.0, 0.0]],
                                  inputs=["w"], outputs=["y_t"], units=units or {})


def two_modes() -> StateSpace:
    A = np.zeros((4, 4))
    A[0, 1] = A[2, 3] = 1.0
    A[1, 0], A[1, 1] = -300.0**2, -2 * 0.02 * 300.0
    A[3, 2], A[3, 3] = -1100.0**2, -2 * 0.05 * 1100.0
    return StateSpace.from_arrays(A, [[0.0], [1.0], [0.0], [0.7]], [[1.0, 0.0, 1.0, 0.0]],
                                  inputs=["w"], outputs=["y_t"])


# -- units defaults --------------------------------------------------------------------------

def test_unit_defaults_are_newton_and_metre() -> None:
    assert force_per_length_unit({}) == "N/m"
    assert force_per_length_unit({"length": "mm"}) == "N/mm"
    assert force_per_length_unit({"force": "kN"}) == "kN/m"
    # 1 N/mm^2 = 1e6 N/m^2 when the model gives neither unit
    assert cutting_coefficient_to_model_units(2000.0, {}) == pytest.approx(2e9, rel=1e-12)
    assert cutting_coefficient_to_model_units(2000.0, {"length": "mm"}) == pytest.approx(2000.0, rel=1e-12)
    assert cutting_coefficient_to_model_units(2000.0, {"force": "kN"}) == pytest.approx(2e6, rel=1e-12)


# -- ChannelResponse -----------------------------------------------------------------------

def test_channel_response_needs_one_input_and_one_output() -> None:
    sys = StateSpace.from_arrays([[-1.0]], [[1.0, 2.0]], [[1.0]], inputs=["u", "w"], outputs=["y_t"])
    with pytest.raises(InvalidParameterError, match="single-input single-output"):
        ChannelResponse(sys)
    with pytest.raises(InvalidParameterError, match="single-input single-output"):
        ChannelResponse(StateSpace.from_arrays([[-1.0]], [[1.0]], [[1.0], [2.0]], inputs=["w"],
                                               outputs=["a", "b"]))


def fd_derivative(resp: ChannelResponse, w: np.ndarray) -> np.ndarray:
    h = 1e-6 * w
    return (resp.value(w + h) - resp.value(w - h)) / (2 * h)


@pytest.mark.parametrize("path", ["modal", "schur"])
def test_derivative_is_the_derivative_of_the_response(path: str, monkeypatch: pytest.MonkeyPatch) -> None:
    if path == "schur":
        monkeypatch.setattr(bm, "MODAL_CHECK_RTOL", -1.0)  # every modal spot check fails
    resp = ChannelResponse(two_modes())
    assert resp.ev.method == path
    w = np.array([50.0, 290.0, 306.0, 700.0, 1090.0, 1200.0, 5000.0])
    np.testing.assert_allclose(resp.derivative(w), fd_derivative(resp, w), rtol=1e-6)
    # and the value is the direct solve (4 states: the Schur recursions run over several rows)
    ref = np.array([direct_response(resp.sys, 1j * x)[0, 0] for x in w])
    np.testing.assert_allclose(resp.value(w), ref, rtol=1e-10)


def test_near_defective_pair_is_evaluated_by_the_schur_form() -> None:
    # G = 1 / ((s + a)^2 - delta): eigenvalues -a +- sqrt(delta), eigenvectors almost parallel
    a, delta = 37.0, 1e-12
    sys = StateSpace.from_arrays([[-a, 1.0], [delta, -a]], [[0.0], [1.0]], [[1.0, 0.0]],
                                 inputs=["w"], outputs=["y_t"])
    resp = ChannelResponse(sys)
    assert resp.ev.method == "schur"
    w = np.array([1.0, 30.0, a * np.sqrt(3), 200.0])
    exact = 1.0 / ((1j * w + a) ** 2 - delta)
    np.testing.assert_allclose(resp.value(w), exact, rtol=1e-10)
    assert b_max(sys).b_max == pytest.approx(4 * a**2, rel=1e-9)


# -- check_stable and its message -----------------------------------------------------------------

def pairs(real_parts: list[float], real_poles: list[float] = ()) -> StateSpace:  # type: ignore[assignment]
    blocks = [np.array([[r, 10.0 * (i + 1)], [-10.0 * (i + 1), r]]) for i, r in enumerate(real_parts)]
    blocks += [np.array([[p]]) for p in real_poles]
    A = np.zeros((sum(b.shape[0] for b in blocks),) * 2)
    i = 0
    for b in blocks:
        k = b.shape[0]
        A[i:i + k, i:i + k] = b
        i += k
    n = A.shape[0]
    return StateSpace.from_arrays(A, np.ones((n, 1)), np.ones((1, n)), inputs=["w"], outputs=["y_t"])


def test_unstable_message_names_the_caller_and_the_field() -> None:
    with pytest.raises(UnstableModelError, match=r"^b_max needs a stable model; 2 pole\(s\)") as exc:
        check_stable(pairs([0.5]))
    assert exc.value.field == "model"
    with pytest.raises(UnstableModelError, match="^a margin needs a stable model") as exc:
        check_stable(pairs([0.5]), "a margin")


def test_unstable_message_lists_real_poles_and_at_most_six_pairs() -> None:
    with pytest.raises(UnstableModelError) as exc:
        check_stable(pairs([-1.0], real_poles=[2.5]))
    assert str(exc.value).endswith("1 pole(s) have non-negative real part: 2.5")
    with pytest.raises(UnstableModelError) as exc:
        check_stable(pairs([0.1 * (i + 1) for i in range(7)]))
    shown = str(exc.value).split(": ", 1)[1]
    assert "14 pole(s)" in str(exc.value)
    entries = shown.split(", ")  # six pairs shown, comma-separated, each once
    assert len(entries) == 6
    assert all(re.fullmatch(r"0\.[1-7]±[1-7]0j", e) for e in entries), entries


def test_pole_format_treats_rounding_level_imaginary_parts_as_real() -> None:
    assert _fmt_pole(complex(1000.0, 1e-10)) == "1000"      # below 1e-12 |p|
    assert _fmt_pole(complex(1000.0, 1e-6)) == "1000±1e-06j"
    assert _fmt_pole(complex(-0.5, -3.0)) == "-0.5±3j"
    assert _fmt_pole(complex(0.5, 1.5e-12)) == "0.5±1.5e-12j"  # the floor is 1e-12 for |p| < 1


# -- the grid ------------------------------------------------------------------------------------

def documented_grid(poles: np.ndarray, per_mode: int = 61, per_decade: int = 60) -> np.ndarray:
    """The grid of omega_grid's docstring, rebuilt from it."""
    mags = np.abs(poles)
    mags = mags[mags > 0]
    lo, hi = (1e-3, 1e3) if mags.size == 0 else (1e-3 * mags.min(), 1e2 * mags.max())
    n_log = int(max(1.0, np.log10(hi / lo)) * per_decade) + 1
    parts = [np.array([0.0]), lo * (hi / lo) ** (np.arange(n_log) / (n_log - 1))]
    u = np.linspace(-1.0, 1.0, per_mode)
    for lam in poles:
        if lam.imag > 0 and -lam.real / abs(lam) < 0.7:
            for c in {abs(lam), abs(lam.imag)}:
                pts = c + (-lam.real) * 60.0 * np.sinh(4.0 * u) / np.sinh(4.0)
                parts.append(pts[pts > 0])
    return np.unique(np.concatenate(parts))


def conj_pair(wn: float, zeta: float) -> list[complex]:
    p = complex(-zeta * wn, wn * np.sqrt(1 - zeta**2))
    return [p, p.conjugate()]


@pytest.mark.parametrize("poles", [
    conj_pair(0.5, 0.02),                              # a mode below 1 rad/s
    conj_pair(300.0, 0.01) + conj_pair(2000.0, 0.05) + [-7.0],
    conj_pair(100.0, 0.8),                             # zeta >= 0.7: no points of its own
    [-7.0],                                            # a real pole: the log grid only
    [-0.3, -2.0],                                      # poles below 1 rad/s set the band
    [],
])
def test_grid_is_the_documented_one(poles: list[complex]) -> None:
    p = np.asarray(poles, dtype=np.complex128)
    w = omega_grid(p)
    expected = documented_grid(p)
    assert w.size == expected.size
    np.testing.assert_allclose(w, expected, rtol=1e-12, atol=0)


def test_grid_ignores_a_pole_at_the_origin() -> None:
    p = np.array([0.0] + conj_pair(50.0, 0.05), dtype=np.complex128)
    w = omega_grid(p)  # RuntimeWarning (log of zero) is an error in the tests
    assert w[1] == pytest.approx(0.05, rel=1e-12)
    np.testing.assert_allclose(w, documented_grid(p), rtol=1e-12)


# -- minima at the ends and at low frequency --------------------------------------------------------

def test_monotone_response_reports_the_last_grid_point() -> None:
    # G = 1/(s + 1): Re G = 1 / (1 + w^2) falls to the grid's end at 1e2 |pole|
    sys = StateSpace.from_arrays([[-1.0]], [[1.0]], [[1.0]], inputs=["w"], outputs=["y_t"])
    resp = ChannelResponse(sys)
    w, v = real_part_minima(resp, check_stable(sys))
    np.testing.assert_allclose(w, [100.0], rtol=1e-12)
    np.testing.assert_allclose(v, [1.0 / (1.0 + 100.0**2)], rtol=1e-9)
    with pytest.raises(NoStabilityLimitError, match=r"^Re G of y_t/w is never negative \(its minimum is "):
        b_max(sys)


@pytest.mark.parametrize("wn", [0.05, 0.8])
def test_mode_below_one_rad_per_second_matches_tlusty(wn: float) -> None:
    m, zeta = 3.0, 0.04
    res = b_max(mode(m, wn, zeta))
    k = m * wn**2
    assert res.b_max == pytest.approx(2 * k * zeta * (1 + zeta), rel=1e-8)
    assert res.chatter_frequency_rad_s == pytest.approx(wn * np.sqrt(1 + 2 * zeta), rel=1e-8)


# -- the result's fields --------------------------------------------------------------------------

def test_result_fields_name_the_channel_and_the_verification() -> None:
    sys = StateSpace.from_arrays(two_modes().A, np.c_[two_modes().B, two_modes().B], np.r_[two_modes().C, two_modes().C],
                                 inputs=["u", "f"], outputs=["y_a", "y_b"], units={"force": "N", "length": "mm"})
    res = b_max(sys, output="y_b", input="f", cutting_coefficient=2000.0)
    assert (res.output, res.input) == ("y_b", "f")
    assert res.cutting_coefficient == 2000.0
    assert res.depth_limit == pytest.approx(res.b_max / 2000.0, rel=1e-12)
    assert res.depth_limit_unit == "mm"
    # verified_rtol is |G_fast - G_direct| / |G| at the chatter frequency, computed here
    resp = ChannelResponse(sys.select(["y_b"], ["f"]))
    w_c = res.chatter_frequency_rad_s
    g_fast = complex(resp.value(np.array([w_c]))[0])
    g_ref = complex(direct_response(resp.sys, 1j * w_c)[0, 0])
    assert isinstance(res.verified_rtol, float)
    assert res.verified_rtol == pytest.approx(abs(g_fast - g_ref) / abs(g_ref), rel=1e-6, abs=1e-300)
    assert res.verified_rtol < 1e-10
    plain = b_max(sys, output="y_b", input="f")
    assert plain.cutting_coefficient is None and plain.depth_limit is None and plain.depth_limit_unit is None


def test_verification_figure_scales_with_the_response_not_against_it() -> None:
    # the same structure in mm/N and in m/N: the relative disagreement is unit-free
    si = mode(2.0, 400.0, 0.03, units={"force": "N", "length": "m"})
    res = b_max(si)
    resp = ChannelResponse(si)
    w_c = res.chatter_frequency_rad_s
    g_ref = complex(direct_response(resp.sys, 1j * w_c)[0, 0])
    g_fast = complex(resp.value(np.array([w_c]))[0])
    assert res.verified_rtol == pytest.approx(abs(g_fast - g_ref) / abs(g_ref), rel=1e-6, abs=1e-300)


@pytest.mark.parametrize("kf", [0.0, -3.0])
def test_cutting_coefficient_refusal_message(kf: float) -> None:
    with pytest.raises(InvalidParameterError, match="^cutting_coefficient must be > 0$"):
        b_max(mode(1.0, 100.0, 0.05), cutting_coefficient=kf)


# -- verification and neighbour checks: the field and both sides --------------------------------------

def test_verification_errors_name_the_model_field() -> None:
    sys = mode(1.0, 500.0, 0.01)
    res = b_max(sys)
    resp = ChannelResponse(sys)
    w_c = res.chatter_frequency_rad_s
    with pytest.raises(NotConvergedError, match="direct solve") as exc:
        _verify_minimum(sys, resp, w_c, res.min_real_part * (1 + 1e-6))
    assert exc.value.field == "model"
    w_off = w_c * 1.001
    with pytest.raises(NotConvergedError, match="below the refined minimum") as exc:
        _verify_minimum(sys, resp, w_off, float(direct_response(resp.sys, 1j * w_off)[0, 0].real))
    assert exc.value.field == "model"


@pytest.mark.parametrize(("wn", "factor"), [(500.0, 0.999), (500.0, 1.001), (0.5, 0.999), (0.5, 1.001)])
def test_neighbour_check_sees_a_lower_value_on_either_side(wn: float, factor: float) -> None:
    # on the falling flank (below the minimum) only omega + h is lower; on the rising flank
    # only omega - h; a mode below 1 rad/s is checked too
    sys = mode(1.0, wn, 0.01)
    res = b_max(sys)
    resp = ChannelResponse(sys)
    w_off = res.chatter_frequency_rad_s * factor
    re_off = float(direct_response(resp.sys, 1j * w_off)[0, 0].real)
    with pytest.raises(NotConvergedError, match="below the refined minimum"):
        _verify_minimum(sys, resp, w_off, re_off)
    assert _verify_minimum(sys, resp, res.chatter_frequency_rad_s, res.min_real_part) < 1e-8
