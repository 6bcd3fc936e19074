"""Compute budgets of the analyses (issue 15): estimated from their sizes before computing.

Over ``HILSTAB_MAX_REQUEST_MEMORY_MB`` or ``HILSTAB_MAX_REQUEST_SECONDS`` an analysis is a
413 ``PayloadTooLarge`` naming the field the client can lower (``points``, ``order``...),
or the subject itself (``model_id``, ``rig_id``, ``measurement_id``) when even its smallest
request is over, and nothing is stored. The estimates (:mod:`app.engine.core.cost`) bound
the memory the engine really allocates, and leave the README's analyses far inside the
default budgets.
"""

from __future__ import annotations

import tracemalloc
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.config import Settings
from app.domains import budget
from app.engine.core import cost
from benchmarks.bench_frequency import lightly_damped
from benchmarks.costs import fd_of, scaled_seed_rig
from tests.api.conftest import ClientFactory
from tests.api.test_identification import upload
from tests.api.test_rigs import small_doc
from tests.api.test_stability import eq_5_20_body, store


def _refused(r: Any, field: str) -> None:
    assert r.status_code == 413, r.text
    body = r.json()
    assert set(body) == {"error", "detail", "field"} and body["error"] == "PayloadTooLarge"
    assert body["field"] == field, body
    assert "HILSTAB_MAX_REQUEST_" in body["detail"]


def _rig(client: TestClient, body: dict[str, Any]) -> int:
    r = client.post("/api/v1/rigs", json=body)
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


def test_model_analyses_over_budget_name_the_field(
    make_client: ClientFactory, row_counts: Callable[[], dict[str, int]],
) -> None:
    client = make_client(MAX_REQUEST_SECONDS=5.0, MAX_REQUEST_MEMORY_MB=16)
    mid = store(client, eq_5_20_body())
    before = row_counts()
    _refused(client.post(f"/api/v1/models/{mid}/frequency-response",
                         json={"omega_min": 1.0, "omega_max": 1e4, "points": 100_000}), "points")
    _refused(client.post(f"/api/v1/models/{mid}/root-locus",
                         json={"input": "w", "output": "y_t", "gain_max": 1.0, "points": 5000}), "points")
    assert row_counts() == before
    # within the budget the same analyses run
    r = client.post(f"/api/v1/models/{mid}/root-locus", json={"input": "w", "output": "y_t", "points": 20})
    assert r.status_code == 200, r.text
    assert client.post(f"/api/v1/models/{mid}/frequency-response",
                       json={"omega_rad_s": [100.0, 200.0]}).status_code == 200


def test_a_model_too_large_for_any_request_names_the_model(
    make_client: ClientFactory, row_counts: Callable[[], dict[str, int]],
) -> None:
    client = make_client(MAX_REQUEST_SECONDS=2.0)
    mid = store(client, {**lightly_damped(250).to_dict(), "name": "500 states"})
    before = row_counts()
    _refused(client.post(f"/api/v1/models/{mid}/stability", json={"output": "y_t", "input": "w"}), "model_id")
    _refused(client.post(f"/api/v1/models/{mid}/root-locus",
                         json={"input": "w", "output": "y_t", "points": 2}), "model_id")
    _refused(client.post(f"/api/v1/models/{mid}/reduce", json={"radius_rad_s": 700.0}), "model_id")
    assert row_counts() == before


def test_identification_over_budget_names_order_max_order_or_the_measurement(
    make_client: ClientFactory, row_counts: Callable[[], dict[str, int]],
) -> None:
    client = make_client(MAX_REQUEST_SECONDS=5.0)
    mid = upload(client, points=400)
    before = row_counts()
    _refused(client.post(f"/api/v1/measurements/{mid}/identify", json={"order": 40}), "order")
    _refused(client.post(f"/api/v1/measurements/{mid}/identify", json={"order": "auto", "max_order": 40}),
             "max_order")
    assert row_counts() == before
    tight = make_client(MAX_REQUEST_SECONDS=2.0)
    big = upload(tight, points=25_000, name="big")
    before = row_counts()
    _refused(tight.post(f"/api/v1/measurements/{big}/identify", json={"order": 2}), "measurement_id")
    assert row_counts() == before
    assert client.post(f"/api/v1/measurements/{mid}/identify", json={"order": 4}).status_code == 201


def test_rig_analyses_over_budget_name_the_field(
    make_client: ClientFactory, row_counts: Callable[[], dict[str, int]],
) -> None:
    client = make_client(MAX_REQUEST_SECONDS=2.0)
    small = _rig(client, small_doc())
    seed = _rig(client, {"preset": "seed-rig"})
    large = _rig(client, scaled_seed_rig(3).to_dict())  # 550 states
    before = row_counts()
    _refused(client.post(f"/api/v1/rigs/{seed}/pd-optimum", json={"points": 401}), "points")
    _refused(client.post(f"/api/v1/rigs/{small}/root-locus", json={"points": 5000}), "points")
    _refused(client.post(f"/api/v1/rigs/{large}/pd-optimum", json={"points": 3}), "rig_id")
    _refused(client.post(f"/api/v1/rigs/{seed}/calibrate", json={
        "targets": {"natural_frequencies_rad_s": [200.0]}, "max_evaluations": 2000,
        "parameters": [{"path": "materials.steel.E_Pa", "lower": 1.9e11, "upper": 2.3e11}]}), "max_evaluations")
    _refused(client.post(f"/api/v1/rigs/{seed}/design-sweep", json={"points": 401}), "points")
    _refused(client.post(f"/api/v1/rigs/{large}/build"), "rig_id")
    assert row_counts() == before
    assert make_client().post(f"/api/v1/rigs/{small}/build").status_code == 200


def test_diagnosis_over_the_memory_budget_names_the_measurement(
    make_client: ClientFactory, row_counts: Callable[[], dict[str, int]],
) -> None:
    client = make_client(MAX_REQUEST_MEMORY_MB=16)
    mid = store(client, {**eq_5_20_body(), "C": np.eye(4)[:2].tolist(), "outputs": ["y_a", "y_t"]})
    meas = upload(client, points=400)  # 4 channels x 400 frequencies
    before = row_counts()
    r = client.post(f"/api/v1/models/{mid}/diagnose", json={"measurement_id": meas})
    _refused(r, "measurement_id")
    assert "MEMORY_MB" in r.json()["detail"] and "job" in r.json()["detail"]
    assert row_counts() == before


def test_the_readme_analyses_are_far_inside_the_default_budgets() -> None:
    s = Settings(DATABASE_URL="sqlite://")
    seed = 186  # the seed rig's closed loop
    for estimate in (  # the README tour's analyses (and the seed rig's defaults)
        cost.rig_build(seed), cost.rig_root_locus(seed, 200), cost.pd_optimum(seed, 41), cost.reduce(seed),
        cost.calibrate(seed, 200), cost.calibrate(seed, 200, 600, 4), cost.kd_sweep(seed, 121),
        cost.frequency_response(2, 3, 1, 1), cost.frequency_response(seed, 1000, 4, 2),
        cost.stability(4, 500, 400), cost.identify(4, 600, 4), cost.identify(8, 600, 2, auto=True),
        cost.identify(20, 400, 4, auto=True), cost.diagnose(4, 400, 4), cost.root_locus(4, 200),
    ):
        assert estimate.seconds < s.MAX_REQUEST_SECONDS / 2 and estimate.memory_mb < s.MAX_REQUEST_MEMORY_MB / 2, \
            estimate
    # b_max and the lobes of the seed rig's model itself, and a 1000-state FRF: within the budgets
    for estimate in (cost.stability(seed), cost.frequency_response(1000, 2000, 4, 2)):
        assert not budget.over(s, estimate), estimate


def _peak_mb(fn: Callable[[], Any]) -> float:
    fn()  # warm-up: imports and first-call caches are not the analysis's memory
    tracemalloc.start()
    try:
        fn()
        return tracemalloc.get_traced_memory()[1] / 2**20
    finally:
        tracemalloc.stop()


def test_the_memory_estimates_bound_what_the_engine_allocates() -> None:
    from app.engine.core.frequency import response
    from app.engine.identification.identify import identify
    from app.engine.stability.analysis import model_root_locus_analysis, stability_analysis
    from app.engine.structure.modal import reduce

    sys_ = lightly_damped(15)
    n = sys_.n_states
    small = lightly_damped(2)  # b_max's many small allocations are slow under tracemalloc
    w = np.geomspace(10.0, 1e4, 20_000)
    fd = fd_of(lightly_damped(1), 300)
    for peak, estimate in (
        (_peak_mb(lambda: response(sys_, w)), cost.frequency_response(n, len(w), 2, 2)),
        (_peak_mb(lambda: model_root_locus_analysis(sys_, "w", "y_t", 0.0, 1e-3, 30)), cost.root_locus(n, 30)),
        (_peak_mb(lambda: stability_analysis(small, "y_t", "w")), cost.stability(small.n_states)),
        (_peak_mb(lambda: reduce(sys_, 2000.0, "balanced")), cost.reduce(n)),
        (_peak_mb(lambda: identify(fd, 2)), cost.identify(2, 300, 4)),
    ):
        assert peak <= estimate.memory_mb, (estimate.what, peak, estimate.memory_mb)


@pytest.mark.parametrize("n", [10, 200, 1000])
def test_estimates_grow_with_the_sizes_that_drive_them(n: int) -> None:
    assert cost.root_locus(n, 400).seconds > cost.root_locus(n, 200).seconds
    assert cost.frequency_response(n, 2000, 2, 2).memory_mb > cost.frequency_response(n, 1000, 2, 2).memory_mb
    assert cost.identify(12, 1000, 4).seconds > 3 * cost.identify(6, 1000, 4).seconds
    assert cost.calibrate(n, 100).seconds > cost.calibrate(n, 10).seconds
    # a dense decomposition: doubling the states costs about 8x once the n**3 term dominates
    assert cost.reduce(2 * n).seconds / cost.reduce(n).seconds > (1.0 if n < 100 else 6.0)
