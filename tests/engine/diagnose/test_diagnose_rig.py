"""Diagnosis of the 186-state FE seed-rig model (issue 6: an effect on a large FE model)."""

from __future__ import annotations

import numpy as np
import pytest

from app.engine.diagnose import diagnose
from app.engine.structure.rig import build_rig, load_preset
from tests.engine.diagnose.diagnose_cases import (
    OMEGA,
    channel_matrix,
    measurement,
    shifted_mode_response,
)


@pytest.fixture(scope="module")
def rig_model():
    rm = build_rig(load_preset("seed-rig"))
    assert rm.model.n_states == 186
    return rm.model


def test_mode_shift_and_delay_on_the_fe_model(rig_model):
    tau = 0.4e-3
    Gt = shifted_mode_response(rig_model, 1, 520.0, 0.02) * np.exp(-1j * OMEGA * tau)
    fd = measurement(Gt, 11)
    d = diagnose(rig_model, [fd]).to_dict()
    by = {e["kind"]: e for e in d["effects"]}
    assert sorted(by) == ["mode_shift", "time_delay"], [e["evidence"] for e in d["effects"]]
    assert by["mode_shift"]["parameters"]["mode_index"] == 1
    np.testing.assert_allclose(by["mode_shift"]["parameters"]["omega_rad_s"], 520.0, rtol=0.002)
    np.testing.assert_allclose(by["time_delay"]["parameters"]["tau_s"], tau, rtol=0.02)
    floor = np.sqrt(np.sum(np.abs(fd.response - Gt) ** 2) / np.sum(np.abs(fd.response) ** 2))
    assert d["error_after"]["nrmse"] <= 1.03 * floor
    # the impact on b_max is computed on the augmented 186 + 8 state model
    assert d["impact"]["b_max_before"] is not None and d["impact"]["b_max_after"] is not None
    assert d["impact"]["n_states_after"] == 186 + 2 * 4


def test_noise_only_on_the_fe_model(rig_model):
    G = channel_matrix(rig_model, OMEGA)
    for seed in (1, 2, 3):
        d = diagnose(rig_model, [measurement(G, seed)]).to_dict()
        assert d["effects"] == []


def test_parameter_error_names_the_rig_parameter(rig_model):
    from app.engine.structure.rig import with_parameters

    desc = load_preset("seed-rig")
    e0 = desc.to_dict()["materials"]["aluminium"]["E_Pa"]
    truth = build_rig(with_parameters(desc, {"materials.aluminium.E_Pa": 1.06 * e0})).model
    G = channel_matrix(truth, OMEGA)
    fd = measurement(G, 12)
    d = diagnose(rig_model, [fd], rig=desc, rig_parameters=[
        "materials.steel.E_Pa", "materials.aluminium.E_Pa", "actuators[0].kp_N_per_m"]).to_dict()
    kinds = [e["kind"] for e in d["effects"]]
    assert kinds == ["parameter_error"], [e["evidence"] for e in d["effects"]]
    p = d["effects"][0]["parameters"]
    assert p["parameter"] == "materials.aluminium.E_Pa"
    np.testing.assert_allclose(p["value"], 1.06 * e0, rtol=0.002)
    assert abs(p["value"] - 1.06 * e0) < 4 * d["effects"][0]["confidence"]["value"]["std"] + 1e-4 * e0
    floor = np.sqrt(np.sum(np.abs(fd.response - G) ** 2) / np.sum(np.abs(fd.response) ** 2))
    assert d["error_after"]["nrmse"] <= 1.03 * floor
    # the other parameters were tried and are reported with their scores
    tried = {r["parameters"]["parameter"] for r in d["rejected"] if r["kind"] == "parameter_error"}
    assert tried == {"materials.steel.E_Pa", "actuators[0].kp_N_per_m"}


def test_parameter_error_is_not_tried_on_a_model_that_is_not_the_rigs_build(rig_model):
    desc = load_preset("seed-rig")
    other = type(rig_model).from_arrays(rig_model.A * 1.01, rig_model.B, rig_model.C, rig_model.D,
                                        rig_model.inputs, rig_model.outputs, rig_model.units)
    G = channel_matrix(rig_model, OMEGA)
    d = diagnose(other, [measurement(G, 3)], rig=desc, effects=["parameter_error"], max_effects=1).to_dict()
    assert d["effects"] == [] and "not the rig's FE build" in " ".join(d["notes"])
