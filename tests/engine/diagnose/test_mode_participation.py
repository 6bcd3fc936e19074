"""``mode_participation`` (issue 13): a mode excited and seen in other proportions than the model says.

The truths are built here from the eigen-decomposition of the model (numpy), independently of the
effect's code, and evaluated with python-control; 1 % noise with a std column.
"""

from __future__ import annotations

import control
import numpy as np
import pytest

from app.engine.core.statespace import StateSpace
from app.engine.diagnose import diagnose
from tests.engine.diagnose.diagnose_cases import CHANNELS, OMEGA, channel_matrix, eq520, measurement
from tests.helpers import published_models


def eq514() -> StateSpace:
    """eq. 5.14 (the FE model reduced to 4 states) with w on the tool-tip row, as eq. 5.20 labels it
    (the printed B_u and B_w swapped: see the published models' caution)."""
    d = published_models()["eq_5_14_fe_reduced"]
    return StateSpace.from_arrays(d["A"], np.column_stack([d["B_w_as_printed"], d["B_u_as_printed"]]), np.eye(4),
                                  inputs=["u", "w"], outputs=["y_a", "y_t", "dy_a", "dy_t"])


def nrmse_of(sys: StateSpace, fd) -> float:
    cs = control.ss(sys.A, sys.B, sys.C, sys.D)
    g = np.asarray(cs(1j * fd.omega_rad_s)).reshape(sys.C.shape[0], sys.B.shape[1], -1)
    G = np.array([g[sys.outputs.index(o), sys.inputs.index(i)] for o, i in fd.channels])
    return float(np.linalg.norm(fd.response - G) / np.linalg.norm(fd.response))


def test_fe_model_against_the_identified_response() -> None:
    """The source's own case: eq. 5.14 against the response of eq. 5.20."""
    fd = measurement(channel_matrix(eq520(), OMEGA), 3)
    d = diagnose(eq514(), [fd]).to_dict(inline_model=True)
    assert "mode_participation" in [e["kind"] for e in d["effects"]], [e["evidence"] for e in d["effects"]]
    assert d["error_after"]["nrmse"] <= 0.6 * d["error_before"]["nrmse"]
    # the augmented model is exact: its own response (python-control) gives the reported error
    aug = StateSpace.from_dict(d["augmented_model"])
    assert abs(nrmse_of(aug, fd) - d["error_after"]["nrmse"]) < 1e-6 + 1e-3 * d["error_after"]["nrmse"]
    mp = next(e for e in d["effects"] if e["kind"] == "mode_participation")
    assert set(mp["parameters"]["input_participation"]) == {"u", "w"}
    assert set(mp["parameters"]["output_participation"]) == {"y_a", "y_t"}


def scaled_mode(sys: StateSpace, mode: int, beta: dict[str, float], alpha: dict[str, float]) -> np.ndarray:
    """(K, F) response of ``sys`` with mode ``mode`` (0: lowest) seen beta times and excited alpha times."""
    lam, V = np.linalg.eig(sys.A)
    W = np.linalg.inv(V)
    upper = [k for k in np.argsort(np.abs(lam)) if lam[k].imag > 0]
    k = upper[mode]
    s = 1j * OMEGA
    G = channel_matrix(sys, OMEGA)
    out = []
    for n, (o, i) in enumerate(CHANNELS):
        R = (sys.C[sys.outputs.index(o)] @ V[:, k]) * (W[k] @ sys.B[:, sys.inputs.index(i)])
        term = R / (s - lam[k]) + np.conj(R) / (s - np.conj(lam[k]))
        out.append(G[n] + (beta[o] * alpha[i] - 1.0) * term)
    return np.array(out)


@pytest.mark.parametrize("seed", [1, 2])
def test_hidden_participation_is_recovered(seed: int) -> None:
    beta = {"y_a": 1.0, "y_t": 0.8}
    alpha = {"u": 1.3, "w": 1.0}
    fd = measurement(scaled_mode(eq520(), 1, beta, alpha), 40 + seed)
    d = diagnose(eq520(), [fd], effects=["mode_participation", "mode_shift", "sensor_gain"]).to_dict()
    assert [e["kind"] for e in d["effects"]] == ["mode_participation"], [e["evidence"] for e in d["effects"]]
    p = d["effects"][0]["parameters"]
    assert p["mode_index"] == 1
    b, a = p["output_participation"], p["input_participation"]
    # what the data determine: the ratios between outputs and between inputs (one gauge)
    np.testing.assert_allclose(b["y_t"] / b["y_a"], 0.8, rtol=0.03)
    np.testing.assert_allclose(a["u"] / a["w"], 1.3, rtol=0.03)
    assert d["verdict"].startswith("explained")
