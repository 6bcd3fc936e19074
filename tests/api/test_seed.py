"""The reference models a fresh database offers, and the B-label decision for eq. 5.14."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from fastapi.testclient import TestClient

from app.domains.models.seed import reference_models, seed_reference_models

REFERENCE = Path(__file__).resolve().parents[3] / "shared" / "reference" / "published_models.json"


def b_limit(sys, omega: np.ndarray) -> float:
    """-1 / (2 min Re g_yt,w) by one dense solve per frequency (independent of app.engine.core.frequency)."""
    yt, w = sys.outputs.index("y_t"), sys.inputs.index("w")
    re = [(sys.C @ np.linalg.solve(1j * om * np.eye(4) - sys.A, sys.B))[yt, w].real for om in omega]
    return -1.0 / (2.0 * min(re))


def test_shipped_copy_matches_the_shared_reference() -> None:
    shipped = json.loads((Path(__file__).resolve().parents[2] / "app" / "data" / "published_models.json").read_text())
    if REFERENCE.exists():
        assert shipped == json.loads(REFERENCE.read_text())
    assert shipped["eq_5_14_fe_reduced"]["A"][2][0] == -135526


def test_labelling_decision_for_eq_5_14() -> None:
    """With B swapped, eq. 5.14 and eq. 5.20 agree on b (about 185, published 180); as printed they do not."""
    models = {m.name: m.sys for m in reference_models()}
    omega = np.linspace(300.0, 800.0, 20001)  # the tool-mode band, where Re g_yt,w has its minimum
    swapped = b_limit(models["eq-5.14-fe-reduced"], omega)
    printed = b_limit(models["eq-5.14-as-printed"], omega)
    identified = b_limit(models["eq-5.20-identified"], omega)
    np.testing.assert_allclose(swapped, 184.6, rtol=2e-3)
    np.testing.assert_allclose(identified, 185.4, rtol=2e-3)
    np.testing.assert_allclose(printed, 259.3, rtol=2e-3)
    assert abs(swapped - identified) / identified < 0.01
    assert abs(swapped - 180.0) / 180.0 < 0.03
    np.testing.assert_array_equal(models["eq-5.14-fe-reduced"].B[:, 1], [0, 0, 1.55, 54.5])  # B_w at the tool tip


def test_closed_loop_frequencies_match_the_published_ones() -> None:
    for m in reference_models():
        wn = np.unique(np.round(np.abs(np.linalg.eigvals(m.sys.A)), 6))
        np.testing.assert_allclose(wn, [204.0, 546.0], rtol=0.015)


def test_seed_through_the_api(client: TestClient) -> None:
    with client.app.state.sessionmaker.begin() as session:
        assert seed_reference_models(session) == ["eq-5.14-fe-reduced", "eq-5.14-as-printed", "eq-5.20-identified"]
    with client.app.state.sessionmaker.begin() as session:
        assert seed_reference_models(session) == []
    page = client.get("/api/v1/models", params={"source": "seed"}).json()
    assert page["total"] == 3
    first = client.get(f"/api/v1/models/{page['items'][0]['id']}").json()
    assert first["inputs"] == ["u", "w"] and first["outputs"] == ["y_a", "y_t", "dy_a", "dy_t"]
    assert first["states"] == ["y_a", "y_t", "dy_a", "dy_t"]
    assert first["units"] == {"length": "mm", "force": "N", "time": "s"}
    assert "SWAPPED" in first["description"] and "uncertain" in first["description"]
    assert first["C"] == np.eye(4).tolist()
