"""No pooled database connection held while an analysis computes (issue 15).

Before: each request kept its connection through the numerics; twenty concurrent
pd-optimum runs exhausted the pool (5 + 10) and plain reads answered 500/503. Now the
inputs are loaded, the read transaction ends, the engine computes, and a short
transaction stores the result. Each test records the pool's checked-out connections from
inside the engine call, computing in the request's thread (``ISOLATE=False``: a worker
process would record in its own memory; it never uses the pool, see test_hardening_isolate).
"""

from __future__ import annotations

from typing import Any

import pytest

import app.domains.analyses.stability_service as stability_service
import app.domains.identification.service as identification_service
from tests.api.conftest import ClientFactory
from tests.api.test_identification import upload


def _recording(monkeypatch: pytest.MonkeyPatch, module: Any, name: str, engine: Any) -> list[int]:
    seen: list[int] = []
    original = getattr(module, name)

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        seen.append(engine.pool.checkedout())
        return original(*args, **kwargs)

    monkeypatch.setattr(module, name, wrapper)
    return seen


def test_identify_computes_without_a_connection(make_client: ClientFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    client = make_client(ISOLATE=False)
    mid = upload(client, points=120)
    engine = client.app.state.engine  # type: ignore[attr-defined]
    seen = _recording(monkeypatch, identification_service, "engine_identify", engine)
    r = client.post(f"/api/v1/measurements/{mid}/identify", json={"order": 4})
    assert r.status_code == 201, r.text
    assert seen == [0]
    assert client.get(f"/api/v1/models/{r.json()['model_id']}").status_code == 200  # and it was stored


def test_cached_analysis_computes_without_a_connection(make_client: ClientFactory,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    client = make_client(ISOLATE=False)
    r = client.post("/api/v1/models", json={"name": "m", "A": [[0, 1], [-1e4, -2]], "B": [[0], [1]],
                                            "C": [[1, 0]], "D": [[0]], "inputs": ["w"], "outputs": ["y_t"]})
    assert r.status_code == 201, r.text
    engine = client.app.state.engine  # type: ignore[attr-defined]
    seen = _recording(monkeypatch, stability_service, "model_root_locus_result", engine)
    r = client.post(f"/api/v1/models/{r.json()['id']}/root-locus",
                    json={"input": "w", "output": "y_t", "gain_min": 0.0, "gain_max": 50.0, "points": 20})
    assert r.status_code in (200, 201), r.text
    assert seen and set(seen) == {0}
    assert client.get("/api/v1/analyses").json()["total"] == 1
