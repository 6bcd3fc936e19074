"""A tool that always finds something is wrong: noise-only data must give "no effect".

Data from the model itself plus complex Gaussian noise, over many seeds, with the
noise level given (std column) and estimated from the data. The residual tests run at
alpha = 0.01 each, so about 2 % false alarms are expected; the issue asks for at most 5 %.
"""

from __future__ import annotations

import numpy as np
import pytest

from app.engine.diagnose import diagnose
from tests.engine.diagnose.diagnose_cases import channel_matrix, eq520, measurement

SEEDS = range(100, 125)


@pytest.fixture(scope="module")
def model():
    return eq520()


@pytest.mark.parametrize("with_std", [True, False])
def test_noise_only_gives_no_effect(model, with_std):
    G = channel_matrix(model, np.geomspace(20.0, 3000.0, 600))
    found, fired = [], []
    for seed in SEEDS:
        d = diagnose(model, [measurement(G, seed, with_std)]).to_dict()
        if d["effects"]:
            found.append((seed, [e["kind"] for e in d["effects"]]))
        else:
            assert d["augmented_model_id"] is None
        if not d["residual_test"]["explained"]:
            # the test may fire by chance (alpha); the search must then still find nothing
            fired.append(seed)
        else:
            assert d["verdict"].startswith("no effect")
    assert len(found) <= 0.05 * len(SEEDS), found
    assert len(fired) <= 0.08 * len(SEEDS), fired


def test_noise_only_p_values_are_uniform(model):
    # with a known sigma the size test's p-value is uniform under noise: its mean is near 1/2
    w = np.geomspace(20.0, 3000.0, 300)
    G = channel_matrix(model, w)
    p = [diagnose(model, [measurement(G, s, omega=w)]).residual_test["p_value"] for s in range(40)]
    assert 0.35 < float(np.mean(p)) < 0.65


def test_noise_only_on_a_rig_gives_no_parameter_error():
    """parameter_error (with the rig, every default parameter tried) keeps the false-alarm rate: the
    small rig's own response plus noise."""
    from app.engine.structure.rig import RigDescription, build_rig
    from tests.helpers import small_rig_doc

    desc = RigDescription.from_dict(small_rig_doc())
    rig_model = build_rig(desc).model
    w = np.geomspace(40.0, 4000.0, 200)
    G = channel_matrix(rig_model, w, channels=[(o, i) for o in rig_model.outputs[:2] for i in rig_model.inputs])
    found = []
    for seed in SEEDS:
        fd = measurement(G, seed, omega=w, channels=[(o, i) for o in rig_model.outputs[:2] for i in rig_model.inputs])
        d = diagnose(rig_model, [fd], rig=desc).to_dict()
        if d["effects"]:
            found.append((seed, [e["kind"] for e in d["effects"]]))
    assert len(found) <= 0.05 * len(SEEDS), found
