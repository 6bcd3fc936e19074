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
