"""Model updating: recovery of known parameters from synthetic modal data, and refusals."""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import pytest

from app.engine.core.errors import InvalidParameterError
from app.engine.structure.calibrate import calibrate
from app.engine.structure.rig import RigDescription, build_rig, with_parameters

from .test_rig import small_rig


@pytest.fixture(scope="module")
def rig() -> RigDescription:
    return RigDescription.from_dict(small_rig())


def freqs(desc: RigDescription, count: int = 3) -> list[float]:
    return build_rig(desc).natural_frequencies_rad_s[:count]


PARAMS = [
    {"path": "materials.al.E_Pa", "lower": 6.0e10, "upper": 8.5e10},
    {"path": "actuators[0].kp_N_per_m", "lower": 2.5e4, "upper": 1.5e5},
]


def test_recovers_known_parameters_from_exact_targets(rig: RigDescription) -> None:
    true = with_parameters(rig, {"materials.al.E_Pa": 7.42e10, "actuators[0].kp_N_per_m": 5.1e4})
    res = calibrate(rig, {"natural_frequencies_rad_s": freqs(true)}, PARAMS)
    assert res.converged
    np.testing.assert_allclose([p.value for p in res.parameters], [7.42e10, 5.1e4], rtol=1e-5)
    # least_squares stops at xtol 1e-8 (relative step) with a forward-difference Jacobian; the
    # frequencies move as sqrt(E), sqrt(k_p): the residual is bounded by about 1e-8 * 0.6 * cond
    # plus the difference error, at the edge of 1e-8 (tests/api/test_rigs.py saw 1.03e-8): 1e-6
    assert max(abs(r.relative) for r in res.residuals) < 1e-6
    assert res.rig.material("al").E_Pa == pytest.approx(7.42e10, rel=1e-5)
    assert rig.material("al").E_Pa == 7.0e10  # the starting rig is untouched


def test_recovers_parameters_from_noisy_targets(rig: RigDescription) -> None:
    rng = np.random.default_rng(7)
    true = with_parameters(rig, {"materials.al.E_Pa": 6.6e10, "actuators[0].kp_N_per_m": 9.0e4})
    measured = np.array(freqs(true)) * (1 + 1e-4 * rng.standard_normal(3))
    res = calibrate(rig, {"natural_frequencies_rad_s": measured.tolist()}, PARAMS)
    np.testing.assert_allclose([p.value for p in res.parameters], [6.6e10, 9.0e4], rtol=5e-3)
    assert max(abs(r.relative) for r in res.residuals) < 5e-4


def test_nothing_to_find_leaves_the_rig_as_it_is(rig: RigDescription) -> None:
    res = calibrate(rig, {"natural_frequencies_rad_s": freqs(rig)}, PARAMS)
    # exact: the start is the solution, the gradient is zero and least_squares returns x0; the
    # residual is the same eigen-solve of the same matrices as the targets (0 here)
    np.testing.assert_allclose([p.value for p in res.parameters], [7.0e10, 6.0e4], rtol=1e-7)
    assert max(abs(r.relative) for r in res.residuals) < 1e-10


def test_modes_are_matched_by_shape_when_they_change_order() -> None:
    doc = small_rig()
    doc["segments"][2]["section"]["I_m4"] = 8e-12
    start = RigDescription.from_dict(doc)
    before = build_rig(start)
    assert before.modes[1].kind == "tool_bending"  # the tool mode is mode 2 at the start
    true = build_rig(with_parameters(start, {"segments[2].section.I_m4": 5e-11}))
    tool = next(m for m in true.modes if m.kind == "tool_bending")
    assert tool.index == 3  # ... and has moved above a base-flexure mode in the target rig
    res = calibrate(start, {"natural_frequencies_rad_s": [{"mode": 2, "value": tool.omega_n_rad_s},
                                                          {"mode": 1, "value": true.modes[0].omega_n_rad_s}]},
                    [{"path": "segments[2].section.I_m4", "lower": 2e-12, "upper": 1e-10}])
    np.testing.assert_allclose(res.parameters[0].value, 5e-11, rtol=1e-6)
    matched = {t: m for t, m, _ in res.matched_modes}
    assert matched[2] == 3 and matched[1] == 1


def test_damping_and_mode_shape_targets(rig: RigDescription) -> None:
    true = with_parameters(rig, {"actuators[0].kd_Ns_per_m": 45.0, "materials.steel.density_kg_per_m3": 8100.0})
    tm = build_rig(true)
    shape = tm.mode_shapes(1)[0]
    node = 6
    point = shape.deflection[node - 1] / shape.deflection[-1]  # relative to the tool end, as specified
    targets = {
        "natural_frequencies_rad_s": [tm.modes[0].omega_n_rad_s],
        "damping_ratios": [tm.modes[0].zeta],
        "mode_shape_points": [{"mode": 1, "position": {"node": node}, "value": float(point)}],
    }
    res = calibrate(rig, targets, [
        {"path": "actuators[0].kd_Ns_per_m", "lower": 5.0, "upper": 100.0},
        {"path": "materials.steel.density_kg_per_m3", "lower": 7500.0, "upper": 8500.0},
    ])
    np.testing.assert_allclose([p.value for p in res.parameters], [45.0, 8100.0], rtol=1e-4)
    kinds = [r.target.kind for r in res.residuals]
    assert kinds == ["natural_frequency", "damping_ratio", "mode_shape"]


def test_sensitivities_follow_beam_scaling_laws() -> None:
    # one material, no actuator springs: every omega scales as sqrt(E / rho) exactly
    doc = small_rig()
    doc["segments"][0]["material"] = "steel"
    doc["actuators"][0].update({"ks_N_per_m": 0.0, "kp_N_per_m": 0.0, "kd_Ns_per_m": 0.0, "tau_D_s": 0.0})
    desc = RigDescription.from_dict(doc)
    f = freqs(desc, 2)
    params = [
        {"path": "materials.steel.E_Pa", "lower": 1.5e11, "upper": 2.5e11},
        {"path": "materials.steel.density_kg_per_m3", "lower": 7000.0, "upper": 9000.0},
    ]
    # E and rho enter only as E / rho: without regularisation the request is refused
    with pytest.raises(InvalidParameterError) as err:
        calibrate(desc, {"natural_frequencies_rad_s": f}, params)
    assert err.value.field == "parameters"
    res = calibrate(desc, {"natural_frequencies_rad_s": f}, params, regularisation=1e-2)
    sens = np.array([p.sensitivities for p in res.parameters])  # (parameter, target)
    np.testing.assert_allclose(sens[0], 0.5, rtol=1e-4)
    np.testing.assert_allclose(sens[1], -0.5, rtol=1e-4)
    d = res.to_dict()
    assert set(d["parameters"][0]["sensitivities"]) == {"mode 1 natural_frequency", "mode 2 natural_frequency"}


def _targets(n: int) -> dict[str, Any]:
    return {"natural_frequencies_rad_s": [100.0 * (k + 1) for k in range(n)]}


@pytest.mark.parametrize("targets, params, field", [
    (_targets(1), PARAMS, "parameters"),  # more parameters than targets
    (_targets(2), [{"path": "materials.copper.E_Pa", "lower": 1.0, "upper": 2.0}], "parameters[0].path"),
    (_targets(2), [{"path": "segments[0].material", "lower": 1.0, "upper": 2.0}], "parameters[0].path"),
    (_targets(2), [{"path": "materials.al.E_Pa", "lower": 8e10, "upper": 6e10}], "parameters[0].lower"),
    (_targets(2), [{"path": "materials.al.E_Pa", "lower": 8e10, "upper": 9e10}], "parameters[0].lower"),
    (_targets(2), [PARAMS[0], PARAMS[0]], "parameters[1].path"),
    (_targets(2), [], "parameters"),
    ({}, PARAMS[:1], "targets"),
    ({"natural_frequencies_rad_s": [-5.0]}, PARAMS[:1], "targets.natural_frequencies_rad_s[0]"),
    ({"natural_frequencies_rad_s": [{"mode": 99, "value": 5.0}]}, PARAMS[:1], "targets[0].mode"),
    ({"damping_ratios": [1.5]}, PARAMS[:1], "targets.damping_ratios[0]"),
    ({"eigenvalues": [1.0]}, PARAMS[:1], "targets.eigenvalues"),
])
def test_ill_posed_requests_are_refused(rig: RigDescription, targets: Any, params: Any, field: str) -> None:
    with pytest.raises(InvalidParameterError) as err:
        calibrate(rig, copy.deepcopy(targets), copy.deepcopy(params))
    assert err.value.field == field


def test_regularisation_makes_an_underdetermined_fit_acceptable(rig: RigDescription) -> None:
    true = with_parameters(rig, {"actuators[0].kp_N_per_m": 7.0e4})
    res = calibrate(rig, {"natural_frequencies_rad_s": freqs(true, 1)}, PARAMS, regularisation=1e-3)
    assert abs(res.residuals[0].relative) < 1e-3


@pytest.mark.parametrize("point, field", [
    ({"mode": 1, "position": {"node": 99}, "value": 0.1}, "targets.mode_shape_points[0].position.node"),
    ({"mode": 1, "position": {"distance_m": 5.0}, "value": 0.1}, "targets.mode_shape_points[0].position.distance_m"),
    ({"mode": 1, "position": {"distance_m": "far"}, "value": 0.1},
     "targets.mode_shape_points[0].position.distance_m"),
    ({"mode": 1, "position": {"x": 1}, "value": 0.1}, "targets.mode_shape_points[0].position"),
])
def test_mode_shape_points_outside_the_structure_are_refused(rig: RigDescription, point: Any, field: str) -> None:
    with pytest.raises(InvalidParameterError) as err:
        calibrate(rig, {"natural_frequencies_rad_s": [100.0], "mode_shape_points": [point]}, PARAMS[:1])
    assert err.value.field == field


def test_parameters_entering_only_in_combination_are_refused(rig: RigDescription) -> None:
    # K_P and k_s enter every eigenvalue only as K_P - k_s
    with pytest.raises(InvalidParameterError) as err:
        calibrate(rig, {"natural_frequencies_rad_s": freqs(rig, 3)}, [
            {"path": "actuators[0].kp_N_per_m", "lower": 3e4, "upper": 1e5},
            {"path": "actuators[0].ks_N_per_m", "lower": 0.0, "upper": 4e4},
        ])
    assert err.value.field == "parameters"
    assert "kp_N_per_m" in err.value.detail and "ks_N_per_m" in err.value.detail
    # with a regularisation weight the same request is accepted
    res = calibrate(rig, {"natural_frequencies_rad_s": freqs(rig, 3)}, [
        {"path": "actuators[0].kp_N_per_m", "lower": 3e4, "upper": 1e5},
        {"path": "actuators[0].ks_N_per_m", "lower": 0.0, "upper": 4e4},
    ], regularisation=1e-3)
    assert max(abs(r.relative) for r in res.residuals) < 1e-6
