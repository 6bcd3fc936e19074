"""The units check (app.engine.identification.units_check) pinned where the mutation run of
docs/testing.md found it unchecked: the power-of-1000 test, the unit candidates and their
order, the decision rule of the module docstring at its margins (against the rule computed
here from direct solves), several levels, and the report's texts.

The data are the model's own response (by a dense solve per frequency), scaled, rotated or
put on another axis: every expected number follows from the construction."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.engine.core.fdata import FrequencyData
from app.engine.core.frequency import direct_response
from app.engine.core.statespace import StateSpace
from app.engine.identification.units_check import (
    UnitsCheck,
    _near_power,
    _unit_candidates,
    identified_units_check,
    units_check,
)

SI = {"length": "m", "force": "N", "time": "s"}
CHANNELS = (("y_a", "u"), ("y_t", "w"), ("y_a", "w"))
W = np.geomspace(5.0, 500.0, 120)


def model(units: dict[str, str] | None = None) -> StateSpace:
    A = [[0, 1, 0, 0], [-40000, -20, 10000, 0], [0, 0, 0, 1], [10000, 0, -291600, -21.6]]
    B = [[0, 0], [1, 0], [0, 0], [0, 2]]
    C = [[1, 0, 0, 0], [0, 0, 1, 0]]
    return StateSpace.from_arrays(A, B, C, inputs=["u", "w"], outputs=["y_a", "y_t"], units={**SI, **(units or {})})


def response(w: np.ndarray, channels=CHANNELS) -> np.ndarray:
    """(K, F) response of ``model()`` by one dense solve per frequency."""
    sys = model()
    out = np.empty((len(channels), w.size), dtype=complex)
    for f, om in enumerate(w):
        G = direct_response(sys, 1j * om)
        for k, (o, i) in enumerate(channels):
            out[k, f] = G[["y_a", "y_t"].index(o), ["u", "w"].index(i)]
    return out


def fd(values: np.ndarray, units: dict[str, str] | None = None, w: np.ndarray = W, channels=CHANNELS) -> FrequencyData:
    return FrequencyData(w, channels, values, units={**SI, **(units or {})})


def ls(gm: np.ndarray, g: np.ndarray) -> float:
    return float(np.real(np.vdot(g, gm)) / np.vdot(g, g).real)


def nr(gm: np.ndarray, g: np.ndarray) -> float:
    return float(np.linalg.norm(gm - g) / np.linalg.norm(gm))


def rule(gm: np.ndarray, g1: np.ndarray, ghz: np.ndarray, grad: np.ndarray) -> tuple[float, float, float]:
    """(factor, frequency factor, fitted factor) by the module docstring's rule."""
    e_decl = nr(gm, g1)
    a1 = ls(gm, g1)
    e1 = nr(gm, a1 * g1)
    best = (1.0, a1, e1, g1)
    for c, g in ((2 * math.pi, ghz), (1 / (2 * math.pi), grad)):
        a = ls(gm, g)
        e = nr(gm, a * g)
        if a > 0 and e < 0.5 and 2 * e < min(e1, e_decl) and e < best[2]:
            best = (c, a, e, g)
    c, a, e, g = best
    k = round(math.log10(a) / 3) if a > 0 else 0
    if k != 0 and abs(math.log10(a) - 3 * k) >= math.log10(2.0):
        k = 0
    factor = 10.0 ** (3 * k)
    if k != 0 and not all(ls(gm[r], g[r]) > 0 and abs(math.log10(ls(gm[r], g[r]) / a)) < math.log10(2.0)
                          for r in range(gm.shape[0])):
        factor = 1.0
    if factor != 1.0 and c == 1.0 and not 2 * nr(gm, a * g) < e_decl:
        factor = 1.0
    return factor, c, a


def check_against_rule(gm: np.ndarray, w: np.ndarray = W) -> UnitsCheck:
    g1, ghz, grad = response(w), response(2 * math.pi * w), response(w / (2 * math.pi))
    factor, c, a = rule(gm, g1, ghz, grad)
    uc = units_check(model(), fd(gm, w=w))
    assert uc.factor == factor
    assert uc.frequency_factor == pytest.approx(c, rel=1e-15)
    assert uc.consistent is (factor == 1.0 and c == 1.0)
    assert uc.fitted_factor == pytest.approx(a, rel=1e-9)
    e_decl = nr(gm, g1)
    assert uc.nrmse_as_declared == pytest.approx(e_decl, rel=1e-9)
    g = {1.0: g1, 2 * math.pi: ghz, 1 / (2 * math.pi): grad}[min((1.0, 2 * math.pi, 1 / (2 * math.pi)),
                                                                 key=lambda x: abs(x - c))]
    if uc.consistent:
        assert uc.nrmse_corrected == pytest.approx(e_decl, rel=1e-9)
    else:
        assert uc.nrmse_corrected == pytest.approx(nr(gm, a * g), rel=1e-6, abs=1e-12)
    return uc


def test_near_power_of_1000() -> None:
    table = {1000.0: 1, 1e-3: -1, 1e6: 2, 1e-6: -2, 1e9: 3, 1e-9: -3, 1999.0: 1, 501.0: 1, 2001.0: 0, 499.0: 0,
             1.0: 0, 1.9: 0, 0.6: 0, 0.0: 0, -1000.0: 0, math.inf: 0, math.nan: 0, 1.999e-3: -1, 5.01e-4: -1}
    for a, k in table.items():
        assert _near_power(a) == k, a
        assert isinstance(_near_power(a), int)


def test_unit_candidates_and_their_order() -> None:
    # the measurement in cand: its numbers are f(declared, cand) times the declared ones
    assert _unit_candidates(SI, 1000.0, SI, False, SI) == [{"length": "mm"}, {"force": "kN"}]
    assert _unit_candidates(SI, 1000.0, {**SI, "force": "kN"}, False, SI) == [{"force": "kN"}, {"length": "mm"}]
    assert _unit_candidates(SI, 1e6, SI, False, SI) == [{"length": "um"}, {"length": "mm", "force": "kN"}]
    assert _unit_candidates(SI, 1e6, {"length": "mm", "force": "kN", "time": "s"}, False, SI) == [
        {"length": "mm", "force": "kN"}, {"length": "um"}]
    assert _unit_candidates(SI, 1e9, SI, False, SI) == [{"length": "um", "force": "kN"}]
    assert _unit_candidates(SI, 1e12, SI, False, SI) == []
    assert _unit_candidates(SI, 1.0, SI, False, SI) == []  # no change is no candidate
    mm = {**SI, "length": "mm"}
    assert _unit_candidates(mm, 1e-3, SI, False, SI) == [{"length": "m"}]
    assert _unit_candidates(mm, 1e-3, mm, False, SI) == [{"length": "m"}]
    # the model in cand: its response grows by f(cand, meas) / f(declared, meas)
    assert _unit_candidates(SI, 1e-3, SI, True, SI) == [{"length": "mm"}, {"force": "kN"}]
    assert _unit_candidates(SI, 1e-3, {**SI, "force": "kN"}, True, SI) == [{"force": "kN"}, {"length": "mm"}]
    assert _unit_candidates(SI, 1e-3, SI, True, mm) == [{"length": "mm"}, {"force": "kN"}]
    assert _unit_candidates(mm, 1e3, SI, True, SI) == [{"length": "m"}]
    assert _unit_candidates(SI, 1e3, SI, True, SI) == []
    assert _unit_candidates(SI, 1e-6, SI, True, SI) == [{"length": "um"}, {"length": "mm", "force": "kN"}]


def test_to_dict_and_identified_check() -> None:
    uc = UnitsCheck(False, 1000.0, 2.0, 999.0, {"length": "mm"}, {"length": "m"}, {"length": "mm"}, {"force": "kN"},
                    [{"force": "kN"}], math.nan, 0.25, "msg", fix="fx", reference="ref")
    assert uc.to_dict() == {
        "consistent": False, "factor": 1000.0, "frequency_factor": 2.0, "fitted_factor": 999.0,
        "model_units": {"length": "mm"}, "measurement_units": {"length": "m"},
        "likely_measurement_units": {"length": "mm"}, "likely_model_units": {"force": "kN"},
        "alternatives": [{"force": "kN"}], "nrmse_as_declared": None, "nrmse_corrected": 0.25,
        "message": "msg", "fix": "fx", "reference": "ref",
    }
    d = UnitsCheck(True, 1.0, 1.0, 1.0, {}, {}, None, None, [], 0.5, math.inf, "m").to_dict()
    assert d["likely_measurement_units"] is None and d["likely_model_units"] is None
    assert d["nrmse_as_declared"] == 0.5 and d["nrmse_corrected"] is None
    assert d["fix"] is None and d["reference"] == "model"
    u = {"length": "mm", "force": "kN", "time": "s"}
    assert identified_units_check(u) == {
        "consistent": True, "factor": 1.0, "frequency_factor": 1.0, "fitted_factor": None,
        "model_units": u, "measurement_units": u, "likely_measurement_units": None, "likely_model_units": None,
        "alternatives": [], "nrmse_as_declared": None, "nrmse_corrected": None,
        "message": "the model is fitted in the measurement's declared units (mm/kN, time in s) and states them; "
                   "no reference model to check them against (give one to compare)",
        "fix": None, "reference": None,
    }
    assert identified_units_check({})["message"].startswith("the model is fitted in the measurement's declared units (m/N,")


def test_nothing_shared_is_nothing_to_check() -> None:
    other = fd(np.ones((1, W.size), dtype=complex), channels=(("z", "u"),), units={"length": "mm"})
    for arg in (other, [other], [other, other]):
        uc = units_check(model(), arg)
        assert uc.consistent is True and uc.factor == 1.0 and uc.frequency_factor == 1.0
        assert math.isnan(uc.fitted_factor) and math.isnan(uc.nrmse_as_declared) and math.isnan(uc.nrmse_corrected)
        assert uc.reference is None and uc.message == "no shared channel: nothing to compare"
        assert uc.model_units == SI and uc.measurement_units == {**SI, "length": "mm"}
        assert uc.likely_measurement_units is None and uc.alternatives == []
    uc = units_check(model(), [])
    assert uc.consistent is True and uc.measurement_units == {} and uc.reference is None


def test_data_1000_times_the_model_names_mm_and_the_exact_fix() -> None:
    g = response(W)
    uc = units_check(model(), fd(1000.0 * g))
    assert uc.consistent is False and uc.factor == 1000.0 and uc.frequency_factor == 1.0
    assert uc.fitted_factor == pytest.approx(1000.0, rel=1e-12)
    assert uc.nrmse_as_declared == pytest.approx(0.999, rel=1e-12) and uc.nrmse_corrected < 1e-12
    assert uc.likely_measurement_units == {"length": "mm"} and uc.alternatives == [{"force": "kN"}]
    assert uc.likely_model_units is None and uc.reference == "model"
    assert uc.fix == """--units '{"length": "mm"}'"""
    assert uc.message == (
        """units mismatch: the measurement reads 1000 times the model on every channel: it is likely in """
        """{"length": "mm"}, or {"force": "kN"}, not the declared m/N """
        f"""(NRMSE 0.999 as declared, {uc.nrmse_corrected:.3g} corrected). Fix: --units '{{"length": "mm"}}'""")


def test_the_fix_keeps_the_declared_keys_that_are_not_si() -> None:
    # model and data declared um/N, the data's numbers 1000 times the model's: kN, and the
    # fix keeps the declared um
    um = {"length": "um"}
    g = response(W)
    uc = units_check(StateSpace.from_arrays(model().A, model().B, model().C, inputs=["u", "w"],
                                            outputs=["y_a", "y_t"], units={**SI, **um}), fd(1000.0 * g, um))
    assert uc.factor == 1000.0 and uc.likely_measurement_units == {"force": "kN"} and uc.alternatives == []
    assert uc.fix == """--units '{"length": "um", "force": "kN"}'"""
    assert uc.message.endswith("""not the declared um/N (NRMSE 0.999 as declared, """
                               f"""{uc.nrmse_corrected:.3g} corrected). Fix: --units '{{"length": "um", "force": "kN"}}'""")


def test_data_1000_times_smaller_blames_the_model_units() -> None:
    uc = units_check(model(), fd(1e-3 * response(W)))
    assert uc.consistent is False and uc.factor == 1e-3
    assert uc.likely_measurement_units is None and uc.likely_model_units == {"length": "mm"}
    assert uc.alternatives == [{"force": "kN"}]
    assert uc.fix == 'store the model with "units": {"length": "mm", "force": "N", "time": "s"}'
    assert uc.message == (
        "units mismatch: the measurement reads 0.001 times the model on every channel: the model's matrices are "
        'likely in {"length": "mm"}, not its declared m/N '
        f"(NRMSE {uc.nrmse_as_declared:.3g} as declared, {uc.nrmse_corrected:.3g} corrected). "
        'Fix: store the model with "units": {"length": "mm", "force": "N", "time": "s"}')
    assert uc.nrmse_as_declared == pytest.approx(999.0, rel=1e-12)


def test_a_factor_no_unit_explains_is_still_reported() -> None:
    uc = units_check(model(), fd(1e12 * response(W)))
    assert uc.consistent is False and uc.factor == 1e12
    assert uc.likely_measurement_units is None and uc.likely_model_units is None and uc.alternatives == []
    assert uc.fix == ""
    assert uc.message == ("units mismatch: the measurement reads 1e+12 times the model on every channel "
                          f"(NRMSE {uc.nrmse_as_declared:.3g} as declared, {uc.nrmse_corrected:.3g} corrected). Fix: ")


def test_frequency_axis_in_hz_and_the_other_way_round() -> None:
    # the model's values at 2 pi w, on the axis w: Hz read as rad/s
    uc = units_check(model(), fd(0.7 * response(2 * math.pi * W)))
    assert uc.consistent is False and uc.factor == 1.0 and uc.frequency_factor == 2 * math.pi
    assert uc.fitted_factor == pytest.approx(0.7, rel=1e-12) and uc.nrmse_corrected < 1e-12
    assert uc.likely_measurement_units is None and uc.likely_model_units is None
    fix = "give the frequencies in rad/s (Hz times 2 pi), or as an f_Hz column of a wide CSV"
    assert uc.fix == fix
    assert uc.message == (
        "units mismatch: the frequency axis looks like Hz read as rad/s: the model's resonances sit 2 pi times "
        f"higher than the measured ones (NRMSE {uc.nrmse_as_declared:.3g} as declared, "
        f"{uc.nrmse_corrected:.3g} corrected). Fix: {fix}")
    w2 = np.geomspace(40.0, 15000.0, 150)
    uc = units_check(model(), fd(response(w2 / (2 * math.pi)), w=w2))
    assert uc.frequency_factor == 1 / (2 * math.pi) and uc.factor == 1.0
    fix = "give the frequencies in rad/s as omega_rad_s (not Hz)"
    assert uc.fix == fix
    assert uc.message == (
        "units mismatch: the frequency axis looks like rad/s read as Hz: the model's resonances sit 2 pi times "
        f"lower than the measured ones (NRMSE {uc.nrmse_as_declared:.3g} as declared, "
        f"{uc.nrmse_corrected:.3g} corrected). Fix: {fix}")
    # both at once: mm data on an axis in Hz
    uc = units_check(model(), fd(1000.0 * response(2 * math.pi * W)))
    assert uc.factor == 1000.0 and uc.frequency_factor == 2 * math.pi
    assert uc.fitted_factor == pytest.approx(1000.0, rel=1e-12) and uc.nrmse_corrected < 1e-12
    assert uc.fix == """--units '{"length": "mm"}'; give the frequencies in rad/s (Hz times 2 pi), or as an f_Hz column of a wide CSV"""
    assert uc.message == (
        """units mismatch: the measurement reads 1000 times the model on every channel: it is likely in """
        """{"length": "mm"}, or {"force": "kN"}, not the declared m/N; the frequency axis looks like Hz read as """
        """rad/s: the model's resonances sit 2 pi times higher than the measured ones """
        f"""(NRMSE {uc.nrmse_as_declared:.3g} as declared, {uc.nrmse_corrected:.3g} corrected). """
        """Fix: --units '{"length": "mm"}'; give the frequencies in rad/s (Hz times 2 pi), or as an f_Hz """
        """column of a wide CSV""")


@pytest.mark.parametrize("s", [0.0, 300.0, 560.0, 600.0, 3000.0])
def test_a_common_factor_must_also_halve_the_nrmse(s: float) -> None:
    # 1000 + j s: the fitted real factor is 1000 exactly; the scaled model's NRMSE is
    # s / |1000 + j s|, at least twice better than as declared only for s below about 577
    uc = check_against_rule((1000.0 + 1j * s) * response(W))
    assert uc.consistent is (s > 577.0)


@pytest.mark.parametrize("r", [0.3, 0.6, 1.0, 1.5, 1.9, 2.5, 5.0, -1.0, 1j, 0.0])
def test_every_channel_must_share_the_factor(r: complex) -> None:
    # r = 0: that channel's least-squares factor is exactly 0 (no log of it is taken)
    gm = 1000.0 * response(W)
    gm[1] *= r
    check_against_rule(gm)


@pytest.mark.parametrize("t", [0.0, 0.2, 0.45, 0.5, 0.55, 0.6, 0.7, 1.0, 3.0])
def test_a_frequency_axis_fit_must_be_good_and_twice_better(t: float) -> None:
    # the model at 2 pi w mixed with the model on the declared axis: from a clean Hz axis (t = 0)
    # to data that mostly fit the declared axis; at t = 0.55 and 0.6 the Hz fit is below 0.5 but
    # not twice better, at 0.7 neither
    uc = check_against_rule(response(2 * math.pi * W) + t * response(W))
    assert (uc.frequency_factor == 1.0) is (t > 0.52)


@pytest.mark.parametrize("t", [0.3, 0.6, 1.0])
def test_a_rad_s_axis_read_as_hz_by_the_same_rule(t: float) -> None:
    w2 = np.geomspace(40.0, 15000.0, 150)
    uc = check_against_rule(response(w2 / (2 * math.pi)) + t * response(w2), w2)
    assert (uc.frequency_factor == 1.0) is (t > 0.5)


@pytest.mark.parametrize("scale", [0.3, 0.01])
def test_the_frequency_fit_is_judged_against_the_scaled_declared_fit(scale: float) -> None:
    # scaled data: the unscaled declared NRMSE is large, the scaled one (e1) is not; the Hz fit
    # (0.49) is not twice better than e1 (0.82), so the axis is kept
    uc = check_against_rule(scale * (response(2 * math.pi * W) + 0.6 * response(W)))
    assert uc.frequency_factor == 1.0 and uc.nrmse_as_declared > 1.5


@pytest.mark.parametrize("sign", [-1.0, 1.0])
def test_a_negative_frequency_fit_is_no_fit(sign: float) -> None:
    uc = check_against_rule(sign * 1000.0 * response(2 * math.pi * W))
    assert (uc.frequency_factor == 1.0) is (sign < 0)


def test_several_levels_in_their_own_units_and_channel_order() -> None:
    g = response(W)
    perm = (CHANNELS[2], CHANNELS[0], CHANNELS[1])
    gp = response(W, perm)
    # level 1 in m/N as declared; level 2 declared mm and holding mm numbers, channels reordered;
    # a third level shares nothing and is skipped
    lv1 = fd(g)
    lv2 = fd(1000.0 * gp, {"length": "mm"}, channels=perm)
    lv3 = fd(np.ones((1, W.size), dtype=complex), channels=(("z", "u"),))
    uc = units_check(model(), [lv1, lv3, lv2])
    assert uc.consistent is True and uc.fitted_factor == pytest.approx(1.0, rel=1e-12)
    assert uc.nrmse_as_declared < 1e-12 and uc.measurement_units == SI
    assert uc.message == (f"units consistent: the model (m/N) and the measurement (m/N) agree within the tolerance "
                          f"(fitted common factor {uc.fitted_factor:.4g})")
    # the second level's numbers in mm but declared m: a factor 1000 on half the data only,
    # whose least-squares factor (weighted by |G|^2) is near 1000 / 2 ... 1000: refused per channel
    lv2m = fd(1000.0 * gp, channels=perm)
    uc = units_check(model(), [lv1, lv2m])
    a = ls(np.concatenate([g, 1000.0 * gp]), np.concatenate([g, gp]))
    assert uc.fitted_factor == pytest.approx(a, rel=1e-9)
    assert uc.consistent is True
    # both levels in mm numbers declared m: a units mismatch over both
    uc = units_check(model(), [fd(1000.0 * g), lv2m])
    assert uc.factor == 1000.0 and uc.likely_measurement_units == {"length": "mm"}
    assert uc.measurement_units == SI and uc.model_units == SI


def test_channels_in_another_order_than_the_models() -> None:
    # outputs y_t before y_a and inputs w before u in the data: rows are matched by name
    chans = (("y_t", "w"), ("y_t", "u"))
    g = response(W, chans)
    uc = units_check(model(), fd(1000.0 * g, channels=chans))
    assert uc.factor == 1000.0 and uc.nrmse_corrected < 1e-12
    uc = units_check(model(), fd(g, channels=chans))
    assert uc.consistent is True and uc.fitted_factor == pytest.approx(1.0, rel=1e-12)
    assert uc.nrmse_as_declared < 1e-12


def test_a_zero_model_or_zero_data_has_no_factor() -> None:
    # no division by a zero norm (a RuntimeWarning, an error here): the factor and NRMSE are NaN
    zero = StateSpace.from_arrays(model().A, np.zeros((4, 2)), model().C, inputs=["u", "w"], outputs=["y_a", "y_t"],
                                  units=SI)
    uc = units_check(zero, fd(response(W)))
    assert uc.consistent is True and uc.factor == 1.0 and math.isnan(uc.fitted_factor)
    assert uc.nrmse_as_declared == pytest.approx(1.0, rel=1e-12)
    uc = units_check(model(), fd(np.zeros((3, W.size), dtype=complex)))
    assert uc.consistent is True and uc.fitted_factor == 0.0
    assert math.isnan(uc.nrmse_as_declared) and uc.to_dict()["nrmse_as_declared"] is None
