"""Rig calibration from a measured FRF (issue 13): two hidden parameters recovered, with intervals
that contain them, the confounded pair K_P / k_s named, and units checked first."""

from __future__ import annotations

import numpy as np
import pytest

from app.engine.core.errors import InvalidParameterError
from app.engine.core.fdata import FrequencyData
from app.engine.structure.calibrate import calibrate_frf
from app.engine.structure.rig import RigDescription, build_rig, get_parameter, with_parameters
from tests.engine.diagnose.diagnose_cases import CHANNELS, channel_matrix, noisy
from tests.helpers import small_rig_doc

W = np.geomspace(40.0, 4000.0, 200)
E, KD = "materials.al.E_Pa", "actuators[0].kd_Ns_per_m"


def measured(desc: RigDescription, changes: dict[str, float], seed: int, with_std: bool = True) -> FrequencyData:
    truth = build_rig(with_parameters(desc, {p: get_parameter(desc, p) * f for p, f in changes.items()})).model
    Gm, sigma = noisy(channel_matrix(truth, W), np.random.default_rng(seed))
    return FrequencyData(W, CHANNELS, Gm, std=sigma if with_std else None)


@pytest.mark.parametrize("with_std", [True, False])
def test_two_parameters_recovered(with_std: bool) -> None:
    desc = RigDescription.from_dict(small_rig_doc())
    fd = measured(desc, {E: 1.06, KD: 0.85}, 3, with_std)
    out = calibrate_frf(desc, [fd], [E, KD]).to_dict()
    by = {p["path"]: p for p in out["parameters"]}
    for path, f in ((E, 1.06), (KD, 0.85)):
        true = f * get_parameter(desc, path)
        np.testing.assert_allclose(by[path]["value"], true, rtol=0.01)
        assert by[path]["ci95_low"] <= true <= by[path]["ci95_high"], (path, by[path], true)
    fit = out["frf_fit"]
    assert fit["nrmse_after"] < 0.2 * fit["nrmse_before"]
    assert fit["noise_source"] == ("std" if with_std else "estimated")
    assert fit["confounded"] == [] and fit["units_check"]["consistent"] is True
    corr = np.array(fit["correlation"]["matrix"])
    np.testing.assert_allclose(np.diag(corr), 1.0)
    assert np.all(np.abs(corr) <= 1.0 + 1e-9)


def test_kp_and_ks_are_named_confounded() -> None:
    desc = RigDescription.from_dict(small_rig_doc())
    fd = measured(desc, {"actuators[0].kp_N_per_m": 1.05}, 4)
    out = calibrate_frf(desc, [fd], ["actuators[0].kp_N_per_m", "actuators[0].ks_N_per_m"]).to_dict()
    pairs = [c["parameters"] for c in out["frf_fit"]["confounded"]]
    assert pairs == [["actuators[0].kp_N_per_m", "actuators[0].ks_N_per_m"]]
    assert "confounded" in out["frf_fit"]["warnings"][0]


def test_refusals() -> None:
    desc = RigDescription.from_dict(small_rig_doc())
    fd = measured(desc, {}, 5)
    with pytest.raises(InvalidParameterError) as e:
        calibrate_frf(desc, [fd], [])
    assert e.value.field == "parameters"
    with pytest.raises(InvalidParameterError) as e:
        calibrate_frf(desc, [fd], ["materials.nope.E_Pa"])
    assert e.value.field == "parameters[0]"
    with pytest.raises(InvalidParameterError) as e:
        calibrate_frf(desc, [fd], [E], bounds={KD: [1.0, 2.0]})
    assert e.value.field == "bounds"
    mm = FrequencyData(W, CHANNELS, fd.response * 1e3, std=fd.std * 1e3)  # numbers in mm, declared m
    with pytest.raises(InvalidParameterError) as e:
        calibrate_frf(desc, [mm], [E])
    assert e.value.field == "measurement_id" and e.value.detail.startswith("units mismatch")
