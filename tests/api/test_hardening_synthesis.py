"""Synthesis under size (issue 15): the 186-state seed rig and the 100-state h2 case.

Before: the seed rig's synthesis answered 500 (LinAlgError in the scaling) and an h2 design
on 100 states grew the server past 9 GB. Now every method is verified or refused with a
413 naming the field and the limit, before any LMI is built, and nothing is stored.
"""

from __future__ import annotations

import os
from collections.abc import Callable

import numpy as np
import psutil
import pytest
from fastapi.testclient import TestClient

from tests.api.conftest import ClientFactory


def _seed_rig_model(client: TestClient) -> int:
    r = client.post("/api/v1/rigs", json={"preset": "seed-rig"})
    assert r.status_code == 201, r.text
    r = client.post(f"/api/v1/rigs/{r.json()['id']}/build", json={})
    assert r.status_code == 200, r.text
    assert r.json()["n_states"] == 186
    return int(r.json()["model_id"])


def test_seed_rig_every_method_is_refused_by_name_or_verified(
    client: TestClient, row_counts: Callable[[], dict[str, int]],
) -> None:
    mid = _seed_rig_model(client)
    before = row_counts()
    for method in ("bmax", "h2", "hinf", "lqr", "mixed"):
        r = client.post(f"/api/v1/models/{mid}/synthesize", json={"method": method})
        assert r.status_code == 413, (method, r.text)
        body = r.json()
        assert body["error"] == "PayloadTooLarge" and body["field"] == "model_id"
        assert "186 states" in body["detail"] and "HILSTAB_MAX_REQUEST_MEMORY_MB" in body["detail"]
        assert "2048 MB" in body["detail"]
    assert row_counts() == before
    # the seed rig reduced to its first modes is designed for and verified (the scaling works on it)
    r = client.post(f"/api/v1/models/{mid}/reduce", json={"radius_rad_s": 700.0,
                                                            "states_as_outputs": ["y_a", "y_t", "dy_a", "dy_t"]})
    assert r.status_code == 201, r.text
    red = r.json()["model"]
    assert red["n_states"] == 4
    r = client.post(f"/api/v1/models/{red['id']}/synthesize", json={"method": "bmax"})
    assert r.status_code == 201, r.text
    body = r.json()
    assert body["verified"] is True
    assert all(p[0] < 0 for p in body["closed_loop_poles"])


def _chain(n: int) -> dict[str, object]:
    """n states: n/2 masses in a chain (unit masses, springs 1e4-2e4 N/m, light damping)."""
    m = n // 2
    rng = np.random.default_rng(100)
    k = 1e4 * (1 + rng.random(m))
    K = np.zeros((m, m))
    for i in range(m):
        K[i, i] += k[i]
        if i + 1 < m:
            K[i, i] += k[i + 1]
            K[i, i + 1] -= k[i + 1]
            K[i + 1, i] -= k[i + 1]
    Cd = 1e-3 * K + 0.5 * np.eye(m)
    A = np.block([[np.zeros((m, m)), np.eye(m)], [-K, -Cd]])
    B = np.zeros((n, 2))
    B[m, 0] = B[n - 1, 1] = 1.0
    C = np.zeros((2, n))
    C[0, m - 1] = C[1, 0] = 1.0
    return {"A": A.tolist(), "B": B.tolist(), "C": C.tolist(), "D": np.zeros((2, 2)).tolist(),
            "inputs": ["u", "w"], "outputs": ["y_t", "y_a"]}


def test_h2_on_100_states_is_refused_up_front(make_client: ClientFactory,
                                              row_counts: Callable[[], dict[str, int]]) -> None:
    client = make_client(MAX_REQUEST_MEMORY_MB=4096)
    r = client.post("/api/v1/models", json={"name": "chain-100", **_chain(100)})
    assert r.status_code == 201, r.text
    mid = r.json()["id"]
    before = row_counts()
    rss0 = psutil.Process(os.getpid()).memory_info().rss
    r = client.post(f"/api/v1/models/{mid}/synthesize", json={
        "method": "h2", "roles": {"control": "u", "disturbance": ["w"], "performance": ["y_t"]}})
    grown_mb = (psutil.Process(os.getpid()).memory_info().rss - rss0) / 2**20
    assert r.status_code == 413, r.text
    body = r.json()
    assert body["field"] == "model_id" and "4096 MB" in body["detail"] and "output feedback" in body["detail"]
    assert grown_mb < 100  # refused from the sizes: no LMI was built (the unbounded run grew past 9 GB)
    assert row_counts() == before


@pytest.mark.parametrize(("roles", "field"), [
    ({"control": "no_such_input"}, "roles.control"),
    ({"performance": ["y_q"]}, "roles.performance"),
    ({"actuator": "u"}, "roles.actuator"),
])
def test_a_bad_role_on_a_model_over_the_budget_is_a_422_naming_it(
    make_client: ClientFactory, row_counts: Callable[[], dict[str, int]], roles: dict[str, object], field: str,
) -> None:
    # validation before cost: the 100-state chain is over the budget (413 above), but a request
    # naming a channel the model does not have is refused for that, whatever the model's size
    client = make_client(MAX_REQUEST_MEMORY_MB=64)
    r = client.post("/api/v1/models", json={"name": "chain-100", **_chain(100)})
    mid = r.json()["id"]
    before = row_counts()
    r = client.post(f"/api/v1/models/{mid}/synthesize", json={"method": "h2", "roles": roles})
    assert r.status_code == 422, r.text
    assert r.json()["field"] == field
    assert row_counts() == before
    ok = client.post(f"/api/v1/models/{mid}/synthesize", json={"method": "h2", "roles": {"control": "u"}})
    assert ok.status_code == 413 and ok.json()["field"] == "model_id", ok.text


@pytest.mark.parametrize("memory_mb", [64])
def test_a_small_budget_refuses_a_design_that_fits_the_default(make_client: ClientFactory, memory_mb: int) -> None:
    client = make_client(MAX_REQUEST_MEMORY_MB=memory_mb)
    r = client.post("/api/v1/models", json={"name": "chain-20", **_chain(20)})
    mid = r.json()["id"]
    r = client.post(f"/api/v1/models/{mid}/synthesize", json={
        "method": "hinf", "roles": {"control": "u", "disturbance": ["w"], "performance": ["y_t"]}})
    assert r.status_code == 413 and r.json()["field"] == "model_id", r.text
    assert f"{memory_mb} MB" in r.json()["detail"]
    # the generalised-plant endpoint is budgeted on plant.A
    A = np.array(_chain(20)["A"])
    plant = {"A": A.tolist(), "B1": np.eye(20)[:, [19]].tolist(), "B2": np.eye(20)[:, [10]].tolist(),
             "C1": np.eye(20)[[9], :].tolist(), "C2": np.eye(20)[[9], :].tolist()}
    r = client.post("/api/v1/synthesize", json={"method": "hinf", "plant": plant})
    assert r.status_code == 413 and r.json()["field"] == "plant.A", r.text
