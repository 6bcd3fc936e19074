"""Joint refinement of every accepted effect, physical parameters included (issue 13).

A measurement of the seed rig with the aluminium's modulus 4 % higher AND a 0.3 ms loop delay
(the truth hidden from the algorithm, 1 % noise with a std column): the greedy order alone biased
the modulus, fitted the delay around the bias and added spurious effects. Refined jointly after each
acceptance, and each accepted effect re-tested, both are recovered, the error reaches the noise and
nothing else is added; the 95 % interval of each contains its truth.
"""

from __future__ import annotations

import numpy as np
import pytest

from app.engine.diagnose import diagnose
from app.engine.structure.rig import build_rig, get_parameter, load_preset, with_parameters
from tests.engine.diagnose.diagnose_cases import OMEGA, channel_matrix, measurement

PATH = "materials.aluminium.E_Pa"
REL = 0.04
TAU_S = 0.3e-3


@pytest.fixture(scope="module")
def report():
    desc = load_preset("seed-rig")
    model = build_rig(desc).model
    truth = build_rig(with_parameters(desc, {PATH: (1 + REL) * get_parameter(desc, PATH)})).model
    G = channel_matrix(truth, OMEGA) * np.exp(-1j * OMEGA * TAU_S)
    fd = measurement(G, 31)
    floor = np.sqrt(np.sum(np.abs(fd.response - G) ** 2) / np.sum(np.abs(fd.response) ** 2))
    return diagnose(model, [fd], rig=desc).to_dict(), floor


def test_parameter_error_and_delay_both_recovered(report) -> None:
    d, floor = report
    by = {e["kind"]: e for e in d["effects"]}
    assert sorted(by) == ["parameter_error", "time_delay"], [e["evidence"] for e in d["effects"]]
    p = by["parameter_error"]["parameters"]
    assert p["parameter"] == PATH
    assert abs(p["relative_change"] - REL) <= 0.01 * REL
    assert abs(by["time_delay"]["parameters"]["tau_s"] - TAU_S) <= 0.05 * TAU_S
    assert d["error_after"]["nrmse"] <= 1.2 * floor
    assert d["verdict"].startswith("explained")


def test_intervals_contain_the_truth(report) -> None:
    d, _ = report
    by = {e["kind"]: e for e in d["effects"]}
    rc = by["parameter_error"]["confidence"]["relative_change"]
    assert rc["ci95_low"] <= REL <= rc["ci95_high"]
    tc = by["time_delay"]["confidence"]["tau_s"]
    assert tc["ci95_low"] <= TAU_S <= tc["ci95_high"]
    # the interval is not vacuous: narrower than a tenth of the change it measures
    assert rc["ci95_high"] - rc["ci95_low"] < 0.1 * REL


# ---------------------------------------------------------------------------------------------
# several rig parameters at once, and a pair the data cannot tell apart

PAIR = {"materials.aluminium.E_Pa": 0.04, "actuators[0].kd_Ns_per_m": -0.10}
KS, KP = "actuators[0].ks_N_per_m", "actuators[0].kp_N_per_m"


def _log_sensitivities(desc, paths, sigma):
    """Noise-weighted d G / d log p of every parameter, by rebuilds and python-control's response
    (independent of the diagnosis' own sensitivities)."""
    G0 = channel_matrix(build_rig(desc).model, OMEGA)
    h = 1e-4
    cols = []
    for p in paths:
        G = channel_matrix(build_rig(with_parameters(desc, {p: get_parameter(desc, p) * np.exp(h)})).model, OMEGA)
        d = ((G - G0) / h / sigma).ravel()
        cols.append(np.concatenate([d.real, d.imag]))
    J = np.array(cols).T
    return J / np.linalg.norm(J, axis=0)


def test_the_jacobian_separates_the_pair_and_confounds_kp_with_ks() -> None:
    desc = load_preset("seed-rig")
    G0 = channel_matrix(build_rig(desc).model, OMEGA)
    sigma = 0.01 * np.abs(G0) + 0.002 * np.max(np.abs(G0), axis=1, keepdims=True)  # as diagnose_cases.noisy
    Js = _log_sensitivities(desc, [*PAIR, KS, KP], sigma)
    cos = Js.T @ Js
    assert abs(cos[0, 1]) < 0.2  # the modulus and K_D move the response in different directions
    assert abs(cos[2, 3]) > 0.9999  # K_P and k_s enter only as K_P - k_s


def _rig_measurement(changes: dict[str, float], tau_s: float, seed: int):
    desc = load_preset("seed-rig")
    truth = build_rig(with_parameters(desc, {p: (1 + r) * get_parameter(desc, p) for p, r in changes.items()})).model
    G = channel_matrix(truth, OMEGA) * np.exp(-1j * OMEGA * tau_s)
    fd = measurement(G, seed)
    floor = np.sqrt(np.sum(np.abs(fd.response - G) ** 2) / np.sum(np.abs(fd.response) ** 2))
    return desc, fd, floor


@pytest.fixture(scope="module")
def pair_report():
    desc, fd, floor = _rig_measurement(PAIR, TAU_S, 31)
    return diagnose(build_rig(desc).model, [fd], rig=desc).to_dict(), floor


def test_two_separable_parameters_and_a_delay_are_all_recovered(pair_report) -> None:
    d, floor = pair_report
    kinds = sorted(e["kind"] for e in d["effects"])
    assert kinds == ["parameter_error", "parameter_error", "time_delay"], [e["evidence"] for e in d["effects"]]
    got = {e["parameters"]["parameter"]: e for e in d["effects"] if e["kind"] == "parameter_error"}
    assert set(got) == set(PAIR)
    for path, rel in PAIR.items():
        p = got[path]["parameters"]
        assert abs(p["relative_change"] - rel) <= 0.01 * abs(rel), (path, p["relative_change"])
        c = got[path]["confidence"]["relative_change"]
        assert c["ci95_low"] <= rel <= c["ci95_high"], (path, c)
        assert p.get("unique", True)
    tau = next(e for e in d["effects"] if e["kind"] == "time_delay")["parameters"]["tau_s"]
    assert abs(tau - TAU_S) <= 0.05 * TAU_S
    assert d["error_after"]["nrmse"] <= 1.2 * floor
    assert d["verdict"].startswith("explained")


def test_the_seed_rig_drops_the_parameter_that_soaked_up_the_delay(pair_report) -> None:
    """Round 1 (no delay in the model yet) groups a third rig parameter with the two true ones: it soaks
    up part of the delay's phase. Once the delay is accepted and all refitted, it is no longer significant:
    the re-test drops it and the answer lists it in ``dropped`` (and ``rejected``)."""
    d, _ = pair_report
    assert d["dropped"], "nothing was dropped"
    for r in d["dropped"]:
        assert r["kind"] == "parameter_error" and r["parameters"]["parameter"] not in PAIR, r
        assert r["reason"].startswith("dropped after the joint refit") and r in d["rejected"]
    final = {e["parameters"].get("parameter") for e in d["effects"]}
    assert not final & {r["parameters"]["parameter"] for r in d["dropped"]}


@pytest.fixture(scope="module")
def confounded_report():
    desc, fd, floor = _rig_measurement({KS: 0.05}, 0.0, 32)
    d = diagnose(build_rig(desc).model, [fd], rig=desc,
                 rig_parameters=[KS, KP, "materials.aluminium.E_Pa"]).to_dict()
    return d, floor, desc


def test_a_confounded_pair_is_reported_not_split(confounded_report) -> None:
    d, floor, desc = confounded_report
    moved = [e for e in d["effects"] if e["kind"] == "parameter_error"]
    assert len(moved) == 1, [e["evidence"] for e in d["effects"]]
    p = moved[0]["parameters"]
    # which of the two is moved is the data's coin toss; the pair and the combination are not
    other = {KS: KP, KP: KS}[p["parameter"]]
    assert p["unique"] is False
    assert [c["parameter"] for c in p["confounded_with"]] == [other]
    a = p["confounded_with"][0]["coefficient"]
    np.testing.assert_allclose(a, -1.0, rtol=1e-2)  # K_P - k_s (or k_s - K_P)
    true = {KP: get_parameter(desc, KP), KS: 1.05 * get_parameter(desc, KS)}
    np.testing.assert_allclose(p["combination_value"], true[p["parameter"]] + a * true[other], rtol=2e-3)
    assert any("confounded" in n and other in n for n in d["notes"])
    assert d["error_after"]["nrmse"] <= 1.2 * floor
