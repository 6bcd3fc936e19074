"""Inputs that used to escape as TypeError/OverflowError/AssertionError/RuntimeWarning (a 500
in the API) are refused with an EngineError naming the field.

Found by ``tests/api/test_no_server_errors.py``; each case here pins one fix at the depth
where it was made (rig description, calibration, identification, reduction).
"""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np
import pytest

from app.engine.core.errors import EngineError
from app.engine.core.fdata import FrequencyData
from app.engine.core.statespace import StateSpace
from app.engine.identification.identify import identify
from app.engine.structure.calibrate import MAX_REGULARISATION, calibrate
from app.engine.structure.modal import reduce
from app.engine.structure.rig import RigDescription
from tests.engine.structure.test_rig import small_rig


def _set(doc: dict[str, Any], path: list[Any], value: Any) -> dict[str, Any]:
    out = copy.deepcopy(doc)
    cur = out
    for k in path[:-1]:
        cur = cur[k]
    cur[path[-1]] = value
    return out


@pytest.mark.parametrize(("path", "value", "field"), [
    (["segments", 0, "elements"], math.nan, "segments[0].elements"),
    (["segments", 1, "elements"], math.inf, "segments[1].elements"),
    (["segments", 0, "elements"], 2.5, "segments[0].elements"),
    (["segments", 0, "length_m"], 10**400, "segments[0].length_m"),
    (["materials", "steel", "E_Pa"], -(10**400), "materials.steel.E_Pa"),
    (["mode_criterion"], {"base_parts": None}, "mode_criterion.base_parts"),
    (["mode_criterion"], {"tool_parts": 7}, "mode_criterion.tool_parts"),
    (["mode_criterion"], {"tool_parts": "tool"}, "mode_criterion.tool_parts"),
    (["mode_criterion"], {"base_parts": [1]}, "mode_criterion.base_parts"),
])
def test_bad_rig_documents_name_the_field(path: list[Any], value: Any, field: str) -> None:
    doc = small_rig()
    if path[0] == "mode_criterion":
        doc["mode_criterion"] = value
    else:
        assert isinstance(doc[path[0]], list | dict)  # the path exists in the document
        doc = _set(doc, path, value)
    with pytest.raises(EngineError) as info:
        RigDescription.from_dict(doc)
    assert info.value.field == field, info.value.detail


def test_a_whole_float_element_count_is_still_accepted() -> None:
    doc = small_rig()
    n = doc["segments"][0]["elements"]
    desc = RigDescription.from_dict(_set(doc, ["segments", 0, "elements"], float(n)))
    assert desc.segments[0].elements == n


@pytest.fixture(scope="module")
def rig() -> RigDescription:
    return RigDescription.from_dict(small_rig())


PARAM = [{"path": "materials.al.E_Pa", "lower": 6.0e10, "upper": 8.5e10}]


def _first_material_path(rig: RigDescription) -> str:
    return f"materials.{rig.materials[0].name}.E_Pa"


@pytest.mark.parametrize(("targets", "params", "kwargs", "field"), [
    # integers beyond int64 made np.isfinite raise TypeError
    ({"natural_frequencies_rad_s": [-(2**63) - 1]}, None, {}, "targets.natural_frequencies_rad_s[0]"),
    ({"damping_ratios": [10**400]}, None, {}, "targets.damping_ratios[0]"),
    # (a finite but absurd lower bound now reaches the trial-rig check instead of a TypeError)
    ({"natural_frequencies_rad_s": [200.0]}, [{"lower": -(2**63) - 1}], {}, "parameters"),
    ({"natural_frequencies_rad_s": [200.0]}, [{"upper": 10**400}], {}, "parameters[0].upper"),
    ({"mode_shape_points": [{"mode": 1, "position": {"node": 3}, "value": 10**400}]}, None, {},
     "targets.mode_shape_points[0].value"),
    # a null node reached an assert deep in the mode-shape evaluation
    ({"mode_shape_points": [{"mode": 1, "position": {"node": None}, "value": 0.5}]}, None, {},
     "targets.mode_shape_points[0].position.node"),
    ({"mode_shape_points": [{"mode": 1, "position": {"node": 2.5}, "value": 0.5}]}, None, {},
     "targets.mode_shape_points[0].position.node"),
    # targets absurdly far from the rig overflowed the optimiser
    ({"natural_frequencies_rad_s": [1e-300]}, None, {}, "targets.natural_frequencies_rad_s[0]"),
    ({"natural_frequencies_rad_s": [200.0, 1e-320]}, None, {}, "targets.natural_frequencies_rad_s[1]"),
    ({"natural_frequencies_rad_s": [200.0],
      "mode_shape_points": [{"mode": 1, "position": {"node": 3}, "value": 1e308}]}, None, {},
     "targets.mode_shape_points[0]"),
    ({"natural_frequencies_rad_s": [{"mode": 1, "value": 200.0, "weight": 1e300}]}, None, {},
     "targets.natural_frequencies_rad_s[0]"),
    ({"natural_frequencies_rad_s": [200.0]}, None, {"regularisation": 1e308}, "regularisation"),
    # bounds of 1e100 overflowed the optimiser's scaled steps
    ({"natural_frequencies_rad_s": [200.0], "damping_ratios": [0.02]}, [{"upper": 1e100}],
     {"regularisation": 0.1}, "parameters[0].upper"),
    ({"natural_frequencies_rad_s": [200.0], "damping_ratios": [0.02]}, [{"lower": -1e308}],
     {"regularisation": 0.1}, "parameters[0].lower"),
])
def test_bad_calibration_requests_name_the_field(rig: RigDescription, targets: Any, params: Any,
                                                 kwargs: dict[str, Any], field: str) -> None:
    base = {"path": _first_material_path(rig), "lower": 1e9, "upper": 1e12}
    parameters = [{**base, **p} for p in params] if params else [base]
    with pytest.raises(EngineError) as info:
        calibrate(rig, targets, parameters, max_evaluations=3, **kwargs)
    assert info.value.field == field, info.value.detail


def test_the_largest_regularisation_is_accepted(rig: RigDescription) -> None:
    base = {"path": _first_material_path(rig), "lower": 1e9, "upper": 1e12}
    res = calibrate(rig, {"natural_frequencies_rad_s": [200.0]}, [base], regularisation=MAX_REGULARISATION,
                    max_evaluations=20)
    # a huge pull towards the start keeps the parameter where it was (relative to its range)
    fitted = res.parameters[0]
    assert abs(fitted.value - fitted.initial) / (base["upper"] - base["lower"]) < 1e-3


def _oscillator_fd() -> FrequencyData:
    wn, zeta = 546.0, 0.0145
    omega = np.geomspace(100.0, 2000.0, 60)
    s = 1j * omega
    g = 1.0 / (s**2 + 2 * zeta * wn * s + wn**2)
    return FrequencyData(omega, (("y_t", "w"),), g[None, :], coherence=np.full((1, omega.size), 0.99))


@pytest.mark.parametrize("n_averages", [1e-320, 0.5, math.inf])
def test_identify_refuses_fewer_than_one_average(n_averages: float) -> None:
    with pytest.raises(EngineError) as info:
        identify(_oscillator_fd(), 2, n_averages=n_averages)
    assert info.value.field == "n_averages"


def test_identify_with_one_average_still_fits() -> None:
    res = identify(_oscillator_fd(), 2, n_averages=1.0)
    poles = np.sort_complex(res.model.poles())
    wn, zeta = 546.0, 0.0145
    want = -zeta * wn + 1j * wn * math.sqrt(1 - zeta**2)
    np.testing.assert_allclose(poles[-1], want, rtol=1e-3)


INTEGRATOR = StateSpace.from_arrays(np.array([[0.0]]), np.array([[1.0]]), np.array([[1.0]]), None, ["w"], ["y_t"])


@pytest.mark.parametrize(("radius", "band", "field"), [
    (700.0, 1e-320, "band_rad_s"),
    (1e-320, None, "radius_rad_s"),
])
def test_reduction_refuses_a_band_on_which_the_response_overflows(radius: float, band: float | None,
                                                                   field: str) -> None:
    with pytest.raises(EngineError) as info:
        reduce(INTEGRATOR, radius, "modal", None, band)
    assert info.value.field == field, info.value.detail


def test_reduction_of_an_integrator_on_a_sane_band_is_exact() -> None:
    res = reduce(INTEGRATOR, 1.0, "modal", None, 10.0)
    # nothing is discarded: the reduced model reproduces 1/s exactly on the report's grid
    assert all(ch.max_relative < 1e-12 for ch in res.error_report.channels)
