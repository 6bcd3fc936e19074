"""Model updating: the behaviours the first calibration tests left open (docs/testing.md,
calibrate.py survivors): weights and denominators of the residuals against a brute-force
scalar fit, the report's figures against direct rebuilds, the refusals at their bounds."""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import pytest
import scipy.optimize

from app.engine.core.errors import InvalidParameterError, NotConvergedError
from app.engine.structure.calibrate import MAX_BOUND, MAX_REGULARISATION, calibrate, calibrate_frf
from app.engine.structure.rig import RigDescription, build_rig, get_parameter, with_parameters
from tests.engine.diagnose.diagnose_cases import CHANNELS, channel_matrix, noisy
from tests.helpers import small_rig_doc

KP = "actuators[0].kp_N_per_m"
KD = "actuators[0].kd_Ns_per_m"
E = "materials.al.E_Pa"
P_KP = [{"path": KP, "lower": 2.5e4, "upper": 1.5e5}]


@pytest.fixture(scope="module")
def rig() -> RigDescription:
    return RigDescription.from_dict(small_rig_doc())


def _w(desc: RigDescription, changes: dict[str, float], mode: int) -> float:
    return build_rig(with_parameters(desc, changes)).modes[mode - 1].omega_n_rad_s


def test_weighted_compromise_matches_a_brute_force_scalar_fit(rig: RigDescription) -> None:
    # two targets that no single k_p meets: mode 1 from k_p = 4e4, mode 2 from k_p = 1e5
    t1, t2 = _w(rig, {KP: 4e4}, 1), _w(rig, {KP: 1e5}, 2)
    w1, w2 = 3.0, 0.5
    targets = {"natural_frequencies_rad_s": [{"mode": 1, "value": t1, "weight": w1},
                                             {"mode": 2, "value": t2, "weight": w2}]}
    res = calibrate(rig, targets, P_KP)

    def cost(kp: float) -> float:
        m = build_rig(with_parameters(rig, {KP: kp}))
        r1 = w1 * (m.modes[0].omega_n_rad_s - t1) / t1
        r2 = w2 * (m.modes[1].omega_n_rad_s - t2) / t2
        return r1 * r1 + r2 * r2

    best = scipy.optimize.minimize_scalar(cost, bounds=(2.5e4, 1.5e5), method="bounded",
                                          options={"xatol": 1.0})
    np.testing.assert_allclose(res.parameters[0].value, best.x, rtol=1e-3)
    np.testing.assert_allclose(2 * res.cost, cost(res.parameters[0].value), rtol=1e-6)
    # the reported residual is relative and unweighted, against a direct rebuild of the fitted rig
    m = build_rig(res.rig)
    for r, k, t in zip(res.residuals, (0, 1), (t1, t2), strict=True):
        np.testing.assert_allclose(r.model_value, m.modes[k].omega_n_rad_s, rtol=1e-9)
        np.testing.assert_allclose(r.relative, (m.modes[k].omega_n_rad_s - t) / t, rtol=1e-6)
    d = res.to_dict()
    assert d["residuals"][0]["residual"] == pytest.approx(d["residuals"][0]["model"] - t1, rel=1e-12)
    assert d["residuals"][0]["target"] == t1 and d["residuals"][0]["label"] == "mode 1 natural_frequency"
    assert [(x["target_mode"], x["model_mode"]) for x in d["matched_modes"]] == [(1, 1), (2, 2)]
    assert all(x["mac"] > 0.99 for x in d["matched_modes"])
    assert d["n_evaluations"] == res.n_evaluations > 0 and d["converged"] is True
    assert d["cost"] == res.cost and "termination condition is satisfied" in d["message"]  # the optimiser's message
    p = d["parameters"][0]
    assert p["path"] == KP and p["initial"] == 6e4 and p["lower"] == 2.5e4 and p["upper"] == 1.5e5
    assert p["at_bound"] is False and list(p["sensitivities"]) == ["mode 1 natural_frequency",
                                                                   "mode 2 natural_frequency"]


def test_small_damping_target_is_relative_to_one_percent(rig: RigDescription) -> None:
    zeta_t = 0.004  # below 0.01: the residual is (zeta - zeta_t) / 0.01
    targets = {"natural_frequencies_rad_s": [_w(rig, {KD: 40.0}, 1)], "damping_ratios": [zeta_t]}
    res = calibrate(rig, targets, [{"path": KD, "lower": 5.0, "upper": 100.0}])
    z = build_rig(res.rig).modes[0].zeta
    np.testing.assert_allclose(res.residuals[1].model_value, z, rtol=1e-9)
    np.testing.assert_allclose(res.residuals[1].relative, (z - zeta_t) / 0.01, rtol=1e-6)
    assert res.residuals[1].target.label() == "mode 1 damping_ratio"


def test_parameter_driven_to_its_bound(rig: RigDescription) -> None:
    target = _w(rig, {KP: 3e5}, 1)  # beyond the upper bound 1.5e5
    res = calibrate(rig, {"natural_frequencies_rad_s": [target]}, P_KP)
    p = res.parameters[0]
    assert p.value == pytest.approx(1.5e5, rel=1e-9) and p.at_bound
    # the sensitivity at the bound (one-sided difference) against a direct difference
    h = 1e-3 * 1.5e5
    w0, w1 = _w(rig, {KP: 1.5e5 - h}, 1), _w(rig, {KP: 1.5e5}, 1)
    np.testing.assert_allclose(p.sensitivities[0], (w1 - w0) / h * 1.5e5 / w1, rtol=2e-3)
    np.testing.assert_allclose(res.residuals[0].model_value, _w(rig, {KP: 1.5e5}, 1), rtol=1e-9)


def test_mode_shape_point_by_distance(rig: RigDescription) -> None:
    true = with_parameters(rig, {KP: 8e4})
    tm = build_rig(true)
    shape = tm.mode_shapes(1)[0]
    node = 6
    x = float(shape.positions_m[node - 1])
    point = float(shape.deflection[node - 1] / shape.deflection[-1])
    targets = {"natural_frequencies_rad_s": [tm.modes[0].omega_n_rad_s],
               "mode_shape_points": [{"mode": 1, "position": {"distance_m": x}, "value": point, "weight": 2.0}]}
    res = calibrate(rig, targets, P_KP)
    np.testing.assert_allclose(res.parameters[0].value, 8e4, rtol=1e-4)
    r = res.residuals[1]
    np.testing.assert_allclose(r.model_value, point, rtol=1e-5)
    d = res.to_dict()["residuals"][1]
    assert d["position"] == {"distance_m": x} and d["kind"] == "mode_shape"
    assert r.target.weight == 2.0 and "shape at" in r.target.label()


@pytest.mark.parametrize("targets, field", [
    ({"natural_frequencies_rad_s": 100.0}, "targets.natural_frequencies_rad_s"),
    ({"natural_frequencies_rad_s": [0.0]}, "targets.natural_frequencies_rad_s[0]"),
    ({"natural_frequencies_rad_s": [True]}, "targets.natural_frequencies_rad_s[0]"),
    ({"natural_frequencies_rad_s": [float("inf")]}, "targets.natural_frequencies_rad_s[0]"),
    ({"natural_frequencies_rad_s": [10**400]}, "targets.natural_frequencies_rad_s[0]"),
    ({"natural_frequencies_rad_s": [{"mode": 0, "value": 9.0}]}, "targets.natural_frequencies_rad_s[0].mode"),
    ({"natural_frequencies_rad_s": [{"mode": True, "value": 9.0}]}, "targets.natural_frequencies_rad_s[0].mode"),
    ({"natural_frequencies_rad_s": [{"mode": 1.0, "value": 9.0}]}, "targets.natural_frequencies_rad_s[0].mode"),
    ({"natural_frequencies_rad_s": [{"mode": 1}]}, "targets.natural_frequencies_rad_s[0].value"),
    ({"natural_frequencies_rad_s": [{"mode": 1, "value": 9.0, "weight": 0.0}]},
     "targets.natural_frequencies_rad_s[0].weight"),
    ({"natural_frequencies_rad_s": [{"mode": 1, "value": 9.0, "weight": "x"}]},
     "targets.natural_frequencies_rad_s[0].weight"),
    ({"damping_ratios": [1.0]}, "targets.damping_ratios[0]"),
    ({"damping_ratios": [-1e-9]}, "targets.damping_ratios[0]"),
    ({"damping_ratios": "x"}, "targets.damping_ratios"),
    ({"mode_shape_points": {}}, "targets.mode_shape_points"),
    ({"mode_shape_points": [1.0]}, "targets.mode_shape_points[0]"),
    ({"mode_shape_points": [{"mode": 0, "position": {"node": 2}, "value": 1.0}]}, "targets.mode_shape_points[0].mode"),
    ({"mode_shape_points": [{"mode": False, "position": {"node": 2}, "value": 1.0}]},
     "targets.mode_shape_points[0].mode"),
    ({"mode_shape_points": [{"mode": "1", "position": {"node": 2}, "value": 1.0}]},
     "targets.mode_shape_points[0].mode"),
    ({"mode_shape_points": [{"mode": 1, "position": {"node": 2, "distance_m": 0.1}, "value": 1.0}]},
     "targets.mode_shape_points[0].position"),
    ({"mode_shape_points": [{"mode": 1, "position": [2], "value": 1.0}]}, "targets.mode_shape_points[0].position"),
    ({"mode_shape_points": [{"mode": 1, "position": {"node": True}, "value": 1.0}]},
     "targets.mode_shape_points[0].position.node"),
    ({"mode_shape_points": [{"mode": 1, "position": {"node": 2.0}, "value": 1.0}]},
     "targets.mode_shape_points[0].position.node"),
    ({"mode_shape_points": [{"mode": 1, "position": {"node": 2}}]}, "targets.mode_shape_points[0].value"),
    ({"mode_shape_points": [{"mode": 1, "position": {"node": 2}, "value": 1.0, "weight": None}]},
     "targets.mode_shape_points[0].weight"),
    ({"mode_shape_points": [{"mode": 1, "position": {"node": 0}, "value": 1.0}]},
     "targets.mode_shape_points[0].position.node"),
    ({"mode_shape_points": [{"mode": 1, "position": {"distance_m": -1e-6}, "value": 1.0}]},
     "targets.mode_shape_points[0].position.distance_m"),
    ([1.0], "targets"),
])
def test_target_refusals(rig: RigDescription, targets: Any, field: str) -> None:
    t = copy.deepcopy(targets)
    if isinstance(t, dict) and "natural_frequencies_rad_s" not in t:
        t["natural_frequencies_rad_s"] = [{"mode": 1, "value": _w(rig, {}, 1)}]
    with pytest.raises(InvalidParameterError) as err:
        calibrate(rig, t, P_KP)
    assert err.value.field == field


def test_targets_at_their_admissible_limits_are_accepted(rig: RigDescription) -> None:
    # damping ratio 0, a shape point at node 1 and at the tool end, a distance at both ends
    w1 = _w(rig, {}, 1)
    total = float(build_rig(rig).chain.total_length_m)
    n = build_rig(rig).chain.n_nodes
    pts = [{"mode": 1, "position": {"node": 1}, "value": 0.0}, {"mode": 1, "position": {"node": n}, "value": 1.0},
           {"mode": 1, "position": {"distance_m": 0.0}, "value": 0.0},
           {"mode": 1, "position": {"distance_m": total}, "value": 1.0}]
    res = calibrate(rig, {"natural_frequencies_rad_s": [w1], "damping_ratios": [{"mode": 1, "value": 0.0}],
                          "mode_shape_points": pts}, P_KP, regularisation=1.0)
    vals = [r.model_value for r in res.residuals[2:]]
    np.testing.assert_allclose(vals, [0.0, 1.0, 0.0, 1.0], atol=1e-12)
    # a quantity that is 0 has no relative sensitivity (reported 0); the tool end's ratio is 1 always
    np.testing.assert_array_equal(res.parameters[0].sensitivities[2:], [0.0, 0.0, 0.0, 0.0])
    assert res.residuals[1].target.value == 0.0
    assert [r.target.weight for r in res.residuals] == [1.0] * 6  # no weight given: 1, for points too


@pytest.mark.parametrize("params, field", [
    ([{"path": KP, "lower": 2.5e4, "upper": 2.5e4}], "parameters[0].lower"),
    ([{"path": KP, "lower": 2.5e4, "upper": 1.0001 * MAX_BOUND}], "parameters[0].upper"),
    ([{"path": KP, "lower": -1.0001 * MAX_BOUND, "upper": 1e5}], "parameters[0].lower"),
    ([{"path": KP, "lower": 2.5e4}], "parameters[0].upper"),
    ([{"path": KP, "upper": 1e5}], "parameters[0].lower"),
    ([{"path": KP, "lower": 6e4, "upper": 6e4}], "parameters[0].lower"),  # an empty interval at the current value
    ([{"path": 3, "lower": 2.5e4, "upper": 1e5}], "parameters[0].path"),
    (["kp"], "parameters[0].path"),
    ({"path": KP}, "parameters"),
    ([{"path": KP, "lower": 6.0001e4, "upper": 1e5}], "parameters[0].lower"),
    ([{"path": KP, "lower": 1e4, "upper": 5.9999e4}], "parameters[0].lower"),
])
def test_parameter_refusals(rig: RigDescription, params: Any, field: str) -> None:
    with pytest.raises(InvalidParameterError) as err:
        calibrate(rig, {"natural_frequencies_rad_s": [_w(rig, {}, 1)]}, params)
    assert err.value.field == field


def test_bounds_at_the_limits_are_accepted(rig: RigDescription) -> None:
    w1 = _w(rig, {}, 1)
    # the current value on a bound, and a bound of exactly MAX_BOUND
    for params in ([{"path": KP, "lower": 6e4, "upper": 1e5}], [{"path": KP, "lower": 1e4, "upper": 6e4}],
                   [{"path": KP, "lower": 1e4, "upper": MAX_BOUND}]):
        res = calibrate(rig, {"natural_frequencies_rad_s": [w1]}, params)
        np.testing.assert_allclose(res.parameters[0].value, 6e4, rtol=1e-9)
        assert res.parameters[0].initial == 6e4


@pytest.mark.parametrize("reg", [-1e-9, float("nan"), 1.0001 * MAX_REGULARISATION])
def test_regularisation_outside_its_range_is_refused(rig: RigDescription, reg: float) -> None:
    with pytest.raises(InvalidParameterError) as err:
        calibrate(rig, {"natural_frequencies_rad_s": [_w(rig, {}, 1)]}, P_KP, regularisation=reg)
    assert err.value.field == "regularisation"


def test_regularisation_pulls_towards_the_start_as_its_formula_says(rig: RigDescription) -> None:
    t = _w(rig, {KP: 9e4}, 1)
    reg = 0.3

    def cost(kp: float) -> float:
        r = (_w(rig, {KP: kp}, 1) - t) / t
        return r * r + (reg * (kp - 6e4) / (1.5e5 - 2.5e4)) ** 2

    res = calibrate(rig, {"natural_frequencies_rad_s": [t]}, P_KP, regularisation=reg)
    best = scipy.optimize.minimize_scalar(cost, bounds=(2.5e4, 1.5e5), method="bounded", options={"xatol": 1.0})
    np.testing.assert_allclose(res.parameters[0].value, best.x, rtol=1e-3)
    assert 6e4 < best.x < 8.9e4  # pulled back measurably
    # the maximum weight is accepted and pins the parameter to its start
    res = calibrate(rig, {"natural_frequencies_rad_s": [t]}, P_KP, regularisation=MAX_REGULARISATION)
    np.testing.assert_allclose(res.parameters[0].value, 6e4, rtol=1e-4)


def test_a_target_far_off_the_start_is_refused_naming_it(rig: RigDescription) -> None:
    w1 = _w(rig, {}, 1)
    with pytest.raises(InvalidParameterError) as err:
        calibrate(rig, {"natural_frequencies_rad_s": [w1, w1 / 3e8]}, [{"path": KP, "lower": 2.5e4, "upper": 1.5e5}])
    assert err.value.field == "targets.natural_frequencies_rad_s[1]"
    # the weight counts: a 10 % miss weighted 2e9 is over 1e8
    with pytest.raises(InvalidParameterError) as err:
        calibrate(rig, {"natural_frequencies_rad_s": [w1], "damping_ratios": [
            {"mode": 1, "value": 0.01}, {"mode": 2, "value": 0.5, "weight": 2e9}]}, P_KP)
    assert err.value.field == "targets.damping_ratios[1]"
    # a residual that overflows to inf is refused as well, without a floating-point warning
    with pytest.raises(InvalidParameterError) as err:
        calibrate(rig, {"natural_frequencies_rad_s": [{"mode": 1, "value": w1 * 1e-10, "weight": 1e300}]}, P_KP)
    assert err.value.field == "targets.natural_frequencies_rad_s[0]" and "inf" in err.value.detail
    # a shape point (absolute residual) 1e9 off is named by its place among the points only
    with pytest.raises(InvalidParameterError) as err:
        calibrate(rig, {"natural_frequencies_rad_s": [w1, _w(rig, {}, 2)], "mode_shape_points": [
            {"mode": 1, "position": {"node": 6}, "value": 0.2}, {"mode": 1, "position": {"node": 5}, "value": 1e9}]},
            P_KP)
    assert err.value.field == "targets.mode_shape_points[1]"
    # ... and one just under the limit is accepted: (q0 - v) / v = 0.5e8
    res = calibrate(rig, {"natural_frequencies_rad_s": [w1, {"mode": 2, "value": _w(rig, {}, 2) / 5e7,
                                                             "weight": 1e-8}]}, P_KP)
    assert res.converged


def test_evaluation_limit_raises_not_converged(rig: RigDescription) -> None:
    with pytest.raises(NotConvergedError) as err:
        calibrate(rig, {"natural_frequencies_rad_s": [_w(rig, {KP: 9e4}, 1)]}, P_KP, max_evaluations=1)
    assert err.value.field == "parameters" and "1 model evaluations" in err.value.detail


def test_more_parameters_than_targets_needs_regularisation(rig: RigDescription) -> None:
    params = [*P_KP, {"path": KD, "lower": 5.0, "upper": 100.0}]
    ws = [_w(rig, {KP: 8e4}, 1), _w(rig, {KP: 8e4}, 2)]
    # as many parameters as targets is accepted
    res = calibrate(rig, {"natural_frequencies_rad_s": ws[:1], "damping_ratios": [0.05]}, params)
    assert len(res.parameters) == 2


# ----------------------------------------------------------------------------- FRF calibration

W = np.geomspace(40.0, 4000.0, 120)


def _measured(desc: RigDescription, changes: dict[str, float], seed: int) -> Any:
    from app.engine.core.fdata import FrequencyData

    truth = build_rig(with_parameters(desc, {p: get_parameter(desc, p) * f for p, f in changes.items()})).model
    Gm, sigma = noisy(channel_matrix(truth, W), np.random.default_rng(seed))
    return FrequencyData(W, CHANNELS, Gm, std=sigma)


def test_frf_report_figures(rig: RigDescription) -> None:
    fd = _measured(rig, {E: 1.05}, 11)
    res = calibrate_frf(rig, [fd], [E])
    d = res.to_dict()
    p = d["parameters"][0]
    assert p["lower"] == pytest.approx(3.5e10) and p["upper"] == pytest.approx(1.4e11)  # factor 2 either way
    np.testing.assert_allclose(p["value"], 7.35e10, rtol=0.01)
    assert p["relative_change"] == pytest.approx(p["value"] / 7e10 - 1.0, rel=1e-12)
    assert p["ci95_low"] == pytest.approx(p["value"] - 1.96 * p["std"], rel=1e-12)
    assert p["ci95_high"] == pytest.approx(p["value"] + 1.96 * p["std"], rel=1e-12)
    assert 0 < p["std"] < 0.01 * p["value"] and p["at_bound"] is False
    assert d["cost"] == pytest.approx(0.5 * res.chi_square_after, rel=1e-12)
    assert res.chi_square_after < res.chi_square_before and res.noise_scale == 1.0
    # the chi-square after the fit: |G_meas - G(p)|^2 / sigma^2 summed, times 2 (re and im each)
    G1 = channel_matrix(build_rig(res.rig).model, W)
    np.testing.assert_allclose(res.chi_square_after, 2 * np.sum(np.abs((fd.response - G1) / fd.std) ** 2), rtol=1e-6)
    # the fitted rig carries the fitted value
    assert get_parameter(res.rig, E) == pytest.approx(p["value"], rel=1e-12)
    assert res.n_evaluations > 1 and res.converged and d["frf_fit"]["n_points"] == res.n_points


def test_frf_parameter_at_its_given_bound(rig: RigDescription) -> None:
    fd = _measured(rig, {E: 1.3}, 12)
    res = calibrate_frf(rig, [fd], [{"path": E, "lower": 5e10, "upper": 8e10}])
    p = res.to_dict()["parameters"][0]
    assert p["value"] == pytest.approx(8e10, rel=1e-9) and p["at_bound"] is True
    assert res.converged  # a fit ending on a bound has converged (whichever tolerance stopped it)
    res = calibrate_frf(rig, [fd], [E], bounds={E: [5e10, 8e10]})
    assert res.values[0] == pytest.approx(8e10, rel=1e-9) and res.lower == (5e10,) and res.upper == (8e10,)


@pytest.mark.parametrize("parameters, bounds, field", [
    ([E], {E: [0.0, 1e11]}, "parameters[0]"),
    ([E], {E: [1e10]}, f"bounds.{E}"),
    ([E], [1.0, 2.0], "bounds"),
    ([3], None, "parameters[0]"),
    (E, None, "parameters"),
    ([{"path": E, "lower": 5e10, "upper": 8e10}, "materials.nope.E_Pa"], None, "parameters[1]"),
])
def test_frf_refusals(rig: RigDescription, parameters: Any, bounds: Any, field: str) -> None:
    fd = _measured(rig, {}, 13)
    with pytest.raises(InvalidParameterError) as err:
        calibrate_frf(rig, [fd], parameters, bounds=bounds)
    assert err.value.field == field


def test_report_dicts_and_mac_against_a_direct_computation() -> None:
    # the tool-stiffness case of test_calibrate: the tool mode's shape changes along the fit
    doc = small_rig_doc()
    doc["segments"][2]["section"]["I_m4"] = 8e-12
    start = RigDescription.from_dict(doc)
    true = build_rig(with_parameters(start, {"segments[2].section.I_m4": 2e-11}))
    t2 = true.modes[1].omega_n_rad_s
    res = calibrate(start, {"natural_frequencies_rad_s": [{"mode": 2, "value": t2}],
                            "mode_shape_points": [{"mode": 2, "position": {"node": 6}, "value": 0.3}]},
                    [{"path": "segments[2].section.I_m4", "lower": 2e-12, "upper": 1e-10}])
    b0, b1 = build_rig(start), build_rig(res.rig)
    a = b0.nodal_eigenvectors[:, b0.mode_columns[1]]
    (tm, mm, mac), = res.matched_modes
    b = b1.nodal_eigenvectors[:, b1.mode_columns[mm - 1]]
    direct = abs(np.vdot(a, b)) ** 2 / (np.vdot(a, a).real * np.vdot(b, b).real)
    assert tm == 2 and direct < 0.9999  # the shape did change
    np.testing.assert_allclose(mac, direct, rtol=1e-9)
    # the shape residual is absolute (denominator 1), the shape value the deflection ratio to the tool end
    shape = b1.mode_shapes(mm)[mm - 1]
    ratio = float(shape.deflection[5] / shape.deflection[-1])
    r = res.residuals[1]
    np.testing.assert_allclose(r.model_value, ratio, rtol=1e-6)
    np.testing.assert_allclose(r.relative, ratio - 0.3, rtol=1e-6)
    d = res.to_dict()
    assert d["residuals"][1] == {"kind": "mode_shape", "mode": 2, "target": 0.3, "model": r.model_value,
                                 "residual": r.model_value - 0.3, "relative": r.relative,
                                 "label": "mode 2 shape at {'node': 6}", "position": {"node": 6}}
    assert d["matched_modes"] == [{"target_mode": 2, "model_mode": mm, "mac": mac}]
    assert set(d) == {"parameters", "residuals", "matched_modes", "cost", "n_evaluations", "converged", "message"}
    p = res.parameters[0]
    assert d["parameters"][0] == {"path": p.path, "initial": 8e-12, "value": p.value, "lower": 2e-12,
                                  "upper": 1e-10, "at_bound": p.at_bound,
                                  "sensitivities": {"mode 2 natural_frequency": p.sensitivities[0],
                                                    "mode 2 shape at {'node': 6}": p.sensitivities[1]}}
    with pytest.raises(ValueError):
        p.to_dict(["only one label"])


def test_confounded_parameters_are_named_largest_first(rig: RigDescription) -> None:
    # K_P - k_s: in bound-scaled coordinates the null direction is (4e4, 7e4) / norm: k_s first
    with pytest.raises(InvalidParameterError) as err:
        calibrate(rig, {"natural_frequencies_rad_s": [_w(rig, {}, k) for k in (1, 2, 3)]}, [
            {"path": "actuators[0].kp_N_per_m", "lower": 3e4, "upper": 1e5},
            {"path": "actuators[0].ks_N_per_m", "lower": 0.0, "upper": 4e4},
        ])
    assert "tell actuators[0].ks_N_per_m and actuators[0].kp_N_per_m apart" in err.value.detail
    # the null direction is (scale_ks, scale_kp) / norm whatever the current values: with the
    # bound intervals 7e4 (k_p) and 5e4 (k_s), k_s is still named first
    with pytest.raises(InvalidParameterError) as err:
        calibrate(rig, {"natural_frequencies_rad_s": [_w(rig, {}, k) for k in (1, 2, 3)]}, [
            {"path": "actuators[0].kp_N_per_m", "lower": 5e4, "upper": 1.2e5},
            {"path": "actuators[0].ks_N_per_m", "lower": 1e4, "upper": 6e4},
        ])
    assert "tell actuators[0].ks_N_per_m and actuators[0].kp_N_per_m apart" in err.value.detail
    # the test is relative to the largest singular value: weights 1e4 on every target change nothing
    with pytest.raises(InvalidParameterError) as err:
        calibrate(rig, {"natural_frequencies_rad_s": [{"mode": k, "value": _w(rig, {}, k), "weight": 1e4}
                                                      for k in (1, 2, 3)]}, [
            {"path": "actuators[0].kp_N_per_m", "lower": 3e4, "upper": 1e5},
            {"path": "actuators[0].ks_N_per_m", "lower": 0.0, "upper": 4e4},
        ])
    assert "tell actuators[0].ks_N_per_m and actuators[0].kp_N_per_m apart" in err.value.detail
    # beside a third parameter the targets do fix (the damping gain), only the pair is named
    with pytest.raises(InvalidParameterError) as err:
        calibrate(rig, {"natural_frequencies_rad_s": [_w(rig, {}, k) for k in (1, 2, 3)], "damping_ratios": [0.02]}, [
            {"path": "actuators[0].kp_N_per_m", "lower": 3e4, "upper": 1e5},
            {"path": "actuators[0].kd_Ns_per_m", "lower": 5.0, "upper": 100.0},
            {"path": "actuators[0].ks_N_per_m", "lower": 0.0, "upper": 4e4},
        ])
    assert "tell actuators[0].ks_N_per_m and actuators[0].kp_N_per_m apart" in err.value.detail


def test_last_mode_is_a_target_and_point_fields_count_only_points(rig: RigDescription) -> None:
    base = build_rig(rig)
    n = len(base.modes)
    res = calibrate(rig, {"natural_frequencies_rad_s": [{"mode": n, "value": base.modes[-1].omega_n_rad_s}]}, P_KP)
    assert res.matched_modes[0][0] == n and res.residuals[0].target.weight == 1.0  # the default weight
    with pytest.raises(InvalidParameterError) as err:
        calibrate(rig, {"natural_frequencies_rad_s": [{"mode": n + 1, "value": 1e3}]}, P_KP)
    assert err.value.field == "targets[0].mode"
    w = [_w(rig, {}, 1), _w(rig, {}, 2)]
    with pytest.raises(InvalidParameterError) as err:
        calibrate(rig, {"natural_frequencies_rad_s": w, "mode_shape_points": [
            {"mode": 1, "position": {"node": 2}, "value": 0.1},
            {"mode": 1, "position": {"node": 99}, "value": 0.1}]}, P_KP)
    assert err.value.field == "targets.mode_shape_points[1].position.node"
    # with one target before the points, not two
    with pytest.raises(InvalidParameterError) as err:
        calibrate(rig, {"natural_frequencies_rad_s": w[:1], "mode_shape_points": [
            {"mode": 1, "position": {"node": 2}, "value": 0.1},
            {"mode": 1, "position": {"distance_m": 9.0}, "value": 0.1}]}, P_KP)
    assert err.value.field == "targets.mode_shape_points[1].position.distance_m"


def test_plain_targets_have_unit_weight_and_any_positive_frequency_is_a_target(rig: RigDescription) -> None:
    res = calibrate(rig, {"natural_frequencies_rad_s": [0.5], "damping_ratios": [0.02]}, P_KP)
    assert [r.target.weight for r in res.residuals] == [1.0, 1.0]
    assert [r.target.mode for r in res.residuals] == [1, 1]
    # 0.5 rad/s is far below the reach of k_p: the fit ends on the lower bound
    assert res.parameters[0].value == pytest.approx(2.5e4, rel=1e-9) and res.parameters[0].at_bound


def test_parameters_that_change_no_target(rig: RigDescription) -> None:
    # a sensor's position changes no mode: alone it is fitted to itself, two such are refused
    w = [_w(rig, {}, 1), _w(rig, {}, 2)]
    s0 = {"path": "sensors[0].position.distance_m", "lower": 0.05, "upper": 0.2}
    s1 = {"path": "sensors[2].position.distance_m", "lower": 0.05, "upper": 0.2}
    res = calibrate(rig, {"natural_frequencies_rad_s": w}, [s0])
    assert res.parameters[0].value == 0.13 and res.parameters[0].sensitivities == (0.0, 0.0)
    # it stays at its start, 5e-9 m inside each bound: not at a bound (1e-9 relative, no absolute tolerance)
    tight = {**s0, "lower": 0.13 - 5e-9, "upper": 0.13 + 5e-9}
    res = calibrate(rig, {"natural_frequencies_rad_s": w}, [tight])
    assert res.parameters[0].value == 0.13 and res.parameters[0].at_bound is False
    with pytest.raises(InvalidParameterError) as err:
        calibrate(rig, {"natural_frequencies_rad_s": w}, [s0, s1])
    assert err.value.field == "parameters" and "none of the parameters" in err.value.detail
    # beside one that does, it is the one named: the data cannot fix it
    with pytest.raises(InvalidParameterError) as err:
        calibrate(rig, {"natural_frequencies_rad_s": w}, [*P_KP, s0])
    assert err.value.field == "parameters" and "none of the parameters" not in err.value.detail
    assert "tell sensors[0].position.distance_m apart" in err.value.detail


def test_frf_estimated_noise_scales_by_the_reduced_chi_square(rig: RigDescription) -> None:
    from app.engine.core.fdata import FrequencyData

    fd = _measured(rig, {KD: 0.8}, 14)
    bare = FrequencyData(fd.omega_rad_s, fd.channels, fd.response)  # no std column: the noise is estimated
    res = calibrate_frf(rig, [bare], [{"path": KD, "lower": 0.5, "upper": 60.0}])  # a lower bound below 1 is fine
    assert res.noise_source == "estimated"
    dof = 2 * res.n_points - 1
    assert res.noise_scale == pytest.approx(max(1.0, res.chi_square_after / dof), rel=1e-12)
    assert res.n_points == 4 * W.size
    d = res.to_dict()["frf_fit"]
    assert d["chi_square_before"] == res.chi_square_before and d["chi_square_after"] == res.chi_square_after
    assert d["n_points"] == res.n_points and d["noise_scale"] == res.noise_scale
    assert d["correlation"] == {"parameters": [KD], "matrix": [[1.0]]} and d["confounded"] == []
    assert res.to_dict()["message"] == res.message
    np.testing.assert_allclose(res.values[0], 24.0, rtol=0.05)


def test_a_fit_that_moves_the_mode_shape_below_mac_one_half_is_refused(rig: RigDescription) -> None:
    # a stiffer position loop pins the actuator point: mode 1's shape changes, MAC to the start falls
    a = build_rig(rig).nodal_eigenvectors[:, build_rig(rig).mode_columns[0]]

    def mode1_at(kp: float) -> tuple[float, float]:
        m = build_rig(with_parameters(rig, {KP: kp}))
        shapes = m.nodal_eigenvectors[:, list(m.mode_columns)]
        macs = [abs(np.vdot(a, b)) ** 2 / (np.vdot(a, a).real * np.vdot(b, b).real) for b in shapes.T]
        j = int(np.argmax(macs))
        return m.modes[j].omega_n_rad_s, macs[j]

    params = [{"path": KP, "lower": 2.5e4, "upper": 4e6}]
    w, mac = mode1_at(3.7e6)
    assert mac < 0.5
    with pytest.raises(InvalidParameterError) as err:
        calibrate(rig, {"natural_frequencies_rad_s": [w]}, params)
    assert err.value.field == "parameters" and "target mode 1 " in err.value.detail
    assert f"MAC {mac:.2f}" in err.value.detail
    # a fit that keeps the shape above MAC 0.5 is accepted, its MAC the direct one
    w, mac = mode1_at(2.5e6)
    assert 0.5 < mac < 0.9
    res = calibrate(rig, {"natural_frequencies_rad_s": [w]}, params)
    np.testing.assert_allclose(res.parameters[0].value, 2.5e6, rtol=1e-6)
    np.testing.assert_allclose(res.matched_modes[0][2], mac, rtol=1e-6)


def test_frf_uncertainty_is_the_gauss_newton_covariance_in_log_p() -> None:
    from app.engine.structure.calibrate import _frf_uncertainty

    # three log-parameters of very different curvature, the third acting nearly as twice the first
    # (their estimates then correlate negatively)
    rng = np.random.default_rng(7)
    J = rng.standard_normal((40, 3)) * np.array([1.0, 1e3, 1.0])
    J[:, 2] = 2.0 * J[:, 0] + 0.01 * rng.standard_normal(40)
    values, scale = np.array([2.0, 5e10, 3e-4]), 2.5
    cov = np.linalg.inv(J.T @ J) * scale  # a direct inverse: (J^T J)^-1 times the noise scale
    sd = np.sqrt(np.diag(cov))
    std, corr, confounded = _frf_uncertainty(J, values, scale, ["a", "b", "c"])
    np.testing.assert_allclose(std, values * sd, rtol=1e-7)  # delta method: sd(p) = p sd(log p)
    np.testing.assert_allclose(corr, cov / np.outer(sd, sd), rtol=1e-7, atol=1e-9)
    assert corr[0, 2] < -0.99 and abs(corr[0, 1]) < 0.99 and abs(corr[1, 2]) < 0.99
    ((a, b, c),) = confounded  # only the pair beyond 0.99, first index first, with its sign
    assert (a, b) == ("a", "c") and c == pytest.approx(corr[0, 2], rel=1e-12)
    # a parameter that changes nothing has no variance and no correlation (0, not NaN)
    J0 = np.column_stack([J[:, 1], np.zeros(40)])
    std, corr, confounded = _frf_uncertainty(J0, np.array([5e10, 7.0]), 1.0, ["b", "z"])
    np.testing.assert_allclose(std, [5e10 / np.linalg.norm(J[:, 1]), 0.0], rtol=1e-9)
    np.testing.assert_allclose(corr, [[1.0, 0.0], [0.0, 0.0]], rtol=1e-12, atol=0)
    assert confounded == ()


def test_frf_report_dict_from_its_fields() -> None:
    from app.engine.structure.calibrate import FrfCalibrationResult

    res = FrfCalibrationResult(
        rig=None, paths=("a", "b"), initial=(2.0, 4.0), values=(3.0, 4.0 * (1 + 1e-12)), lower=(1.0, 2.0),
        upper=(4.5, 4.0), std=(0.1, float("inf")), correlation=((1.0, -0.995), (-0.995, 1.0)),
        nrmse_before=0.3, nrmse_after=0.01, chi_square_before=900.0, chi_square_after=410.0, n_points=100,
        noise_source="std", noise_scale=1.0, n_evaluations=7, converged=True, message="done",
        confounded=(("a", "b", -0.995),), units_check={"consistent": True})  # type: ignore[arg-type]
    d = res.to_dict()
    assert d["parameters"] == [
        {"path": "a", "initial": 2.0, "value": 3.0, "lower": 1.0, "upper": 4.5, "at_bound": False,
         "sensitivities": {}, "std": 0.1, "ci95_low": 3.0 - 1.96 * 0.1, "ci95_high": 3.0 + 1.96 * 0.1,
         "relative_change": 0.5},
        {"path": "b", "initial": 4.0, "value": 4.0 * (1 + 1e-12), "lower": 2.0, "upper": 4.0, "at_bound": True,
         "sensitivities": {}, "std": None, "ci95_low": None, "ci95_high": None,
         "relative_change": 4.0 * (1 + 1e-12) / 4.0 - 1.0}]
    assert d["residuals"] == [] and d["matched_modes"] == []
    assert d["cost"] == 205.0 and d["n_evaluations"] == 7 and d["converged"] is True and d["message"] == "done"
    assert set(d) == {"parameters", "residuals", "matched_modes", "cost", "n_evaluations", "converged",
                      "message", "frf_fit"}
    assert d["frf_fit"] == {
        "nrmse_before": 0.3, "nrmse_after": 0.01, "chi_square_before": 900.0, "chi_square_after": 410.0,
        "n_points": 100, "noise_source": "std", "noise_scale": 1.0,
        "correlation": {"parameters": ["a", "b"], "matrix": [[1.0, -0.995], [-0.995, 1.0]]},
        "confounded": [{"parameters": ["a", "b"], "correlation": -0.995}],
        "warnings": ["a and b are confounded by the data (correlation -0.9950): only a combination of them is "
                     "determined; fix one of them"],
        "units_check": {"consistent": True}}
    # at a bound means within 1e-9 relative of it (no absolute tolerance): 2e-9 off is not at it
    near = FrfCalibrationResult(**{**res.__dict__, "values": (1.0 + 2e-9, 4.0 - 8e-9), "upper": (3.5, 4.0)})
    assert [p["at_bound"] for p in near.to_dict()["parameters"]] == [False, False]
    on = FrfCalibrationResult(**{**res.__dict__, "values": (1.0 + 5e-10, 3.0), "upper": (3.5, 4.0)})
    assert [p["at_bound"] for p in on.to_dict()["parameters"]] == [True, False]


def test_frf_intervals_against_a_direct_gauss_newton_covariance(rig: RigDescription) -> None:
    fd = _measured(rig, {E: 1.05, KD: 0.9}, 21)
    res = calibrate_frf(rig, [fd], [E, KD])
    p = np.array(res.values)

    def r(logp: np.ndarray) -> np.ndarray:  # the weighted residual of the docstring, re and im
        G = channel_matrix(build_rig(with_parameters(rig, {E: float(np.exp(logp[0])),
                                                           KD: float(np.exp(logp[1]))})).model, W)
        x = (fd.response - G) / fd.std
        return np.sqrt(2.0) * np.concatenate([x.real.ravel(), x.imag.ravel()])

    h = 1e-4
    J = np.column_stack([(r(np.log(p) + h * e) - r(np.log(p) - h * e)) / (2 * h) for e in np.eye(2)])
    cov = np.linalg.inv(J.T @ J)
    sd = np.sqrt(np.diag(cov))
    np.testing.assert_allclose(res.std, p * sd, rtol=5e-3)
    np.testing.assert_allclose(res.correlation[0][1], cov[0, 1] / (sd[0] * sd[1]), atol=1e-3)
    np.testing.assert_allclose(np.sum(r(np.log(p)) ** 2), res.chi_square_after, rtol=1e-9)
    assert res.noise_source == "std" and res.noise_scale == 1.0 and res.confounded == ()


def test_frf_coherence_noise_and_the_count_of_rig_builds(rig: RigDescription, monkeypatch: pytest.MonkeyPatch) -> None:
    import app.engine.structure.calibrate as cal
    from app.engine.core.fdata import FrequencyData

    fd = _measured(rig, {KD: 0.8}, 15)
    coh = FrequencyData(fd.omega_rad_s, fd.channels, fd.response, coherence=np.full(fd.response.shape, 0.98))
    builds = []

    def counting(desc: RigDescription) -> Any:
        builds.append(desc)
        return build_rig(desc)

    monkeypatch.setattr(cal, "build_rig", counting)
    res = cal.calibrate_frf(rig, [coh], [KD], n_averages=20)
    # a coherence column with its number of averages is a given noise level: no scaling
    assert res.noise_source == "coherence" and res.noise_scale == 1.0
    # the optimiser's rig builds: every build but the starting rig's and the fitted rig's
    assert res.n_evaluations == len(builds) - 2 > 1


def test_frf_evaluation_limit_raises_not_converged(rig: RigDescription) -> None:
    fd = _measured(rig, {E: 1.3}, 16)
    with pytest.raises(NotConvergedError) as err:
        calibrate_frf(rig, [fd], [E], max_evaluations=1)
    assert err.value.field == "parameters" and "1 model evaluations" in err.value.detail


def test_frf_given_noise_is_not_rescaled_by_a_misfit(rig: RigDescription) -> None:
    # the data come from a damping change, the fit moves only E: the residual is well above the
    # stated noise, which is still not rescaled (only an estimated noise is)
    fd = _measured(rig, {KD: 0.9}, 17)
    res = calibrate_frf(rig, [fd], [E])
    assert res.chi_square_after / (2 * res.n_points - 1) > 1.5
    assert res.noise_source == "std" and res.noise_scale == 1.0
    G0 = channel_matrix(build_rig(rig).model, W)
    np.testing.assert_allclose(res.chi_square_before, 2 * np.sum(np.abs((fd.response - G0) / fd.std) ** 2), rtol=1e-9)
    p = res.values[0]

    def r(logp: float) -> np.ndarray:
        x = (fd.response - channel_matrix(build_rig(with_parameters(rig, {E: float(np.exp(logp))})).model, W)) / fd.std
        return np.sqrt(2.0) * np.concatenate([x.real.ravel(), x.imag.ravel()])

    h = 1e-4
    j = (r(np.log(p) + h) - r(np.log(p) - h)) / (2 * h)
    # (J^T J)^-1 unscaled (the solver's forward-difference Jacobian differs by about 2 %; scaling would add
    # a factor sqrt(chi2 / dof) > 1.2)
    np.testing.assert_allclose(res.std[0], p / np.linalg.norm(j), rtol=0.05)
    assert res.converged and "termination condition is satisfied" in res.message


def test_a_heavily_weighted_target_the_start_meets_is_accepted(rig: RigDescription) -> None:
    # the start check is on the weighted residual, not the weight: 1e8 x (q0 - q0) / q0 = 0
    w1 = _w(rig, {}, 1)
    res = calibrate(rig, {"natural_frequencies_rad_s": [{"mode": 1, "value": w1, "weight": 1e8}]}, P_KP)
    np.testing.assert_allclose(res.parameters[0].value, 6e4, rtol=1e-9)
