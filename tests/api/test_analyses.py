"""The cached-analysis helper and /api/v1/analyses: identical requests return the stored result."""

from __future__ import annotations

import math

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import text

from app.domains.analyses.service import Subjects, cached_analysis, request_hash
from app.engine import ENGINE_VERSION
from app.engine.core.errors import InvalidParameterError


def make_model(client: TestClient, name: str = "m") -> int:
    r = client.post("/api/v1/models", json={"name": name, "A": [[-1.0]], "B": [[1.0]], "C": [[1.0]]})
    assert r.status_code == 201
    return int(r.json()["id"])


def test_identical_requests_return_the_stored_result(client: TestClient) -> None:
    mid = make_model(client)
    calls = []

    def compute() -> dict[str, float]:
        calls.append(1)
        return {"b_max": 184.6, "omega_rad_s": 546.0}

    sm = client.app.state.sessionmaker
    with sm.begin() as session:
        first = cached_analysis(session, "bmax", Subjects(model_id=mid), {"kd": 10.0, "points": 400}, compute)
    with sm.begin() as session:
        # same parameters in another key order: the same request
        second = cached_analysis(session, "bmax", Subjects(model_id=mid), {"points": 400, "kd": 10.0}, compute)
    assert len(calls) == 1
    assert first.cached is False and second.cached is True
    assert second.id == first.id and second.result == {"b_max": 184.6, "omega_rad_s": 546.0}
    assert second.engine_version == ENGINE_VERSION and first.duration_ms >= 0.0
    meta = second.meta()
    assert meta["analysis_id"] == first.id and meta["cached"] is True
    with sm.begin() as session:
        third = cached_analysis(session, "bmax", Subjects(model_id=mid), {"kd": 11.0, "points": 400}, compute)
    assert len(calls) == 2 and third.id != first.id

    listing = client.get("/api/v1/analyses", params={"model_id": mid}).json()
    assert listing["total"] == 2
    detail = client.get(f"/api/v1/analyses/{first.id}").json()
    assert detail["kind"] == "bmax" and detail["request"] == {"kd": 10.0, "points": 400}
    assert detail["result"]["b_max"] == 184.6 and detail["model_id"] == mid
    assert client.get("/api/v1/analyses", params={"kind": "other"}).json()["total"] == 0
    assert client.delete(f"/api/v1/analyses/{first.id}").status_code == 204
    assert client.get(f"/api/v1/analyses/{first.id}").status_code == 404


def test_the_key_covers_kind_subjects_and_engine_version() -> None:
    base = request_hash("bmax", Subjects(model_id=1), {"kd": 10.0})
    assert base == request_hash("bmax", Subjects(model_id=1), {"kd": 10.0})
    assert base != request_hash("rootlocus", Subjects(model_id=1), {"kd": 10.0})
    assert base != request_hash("bmax", Subjects(model_id=2), {"kd": 10.0})
    assert base != request_hash("bmax", Subjects(model_id=1, measurement_id=1), {"kd": 10.0})
    assert base != request_hash("bmax", Subjects(model_id=1), {"kd": 10.0}, engine_version="9.9")


def test_engine_errors_store_nothing(client: TestClient, row_counts) -> None:
    mid = make_model(client)
    before = row_counts()

    def compute() -> dict[str, float]:
        raise InvalidParameterError("kd must be positive", field="kd")

    with pytest.raises(InvalidParameterError):
        with client.app.state.sessionmaker.begin() as session:
            cached_analysis(session, "bmax", Subjects(model_id=mid), {"kd": -1.0}, compute)
    assert row_counts() == before


def test_non_finite_results_are_refused(client: TestClient, row_counts) -> None:
    mid = make_model(client)
    before = row_counts()
    with pytest.raises(ValueError, match="non-finite"):
        with client.app.state.sessionmaker.begin() as session:
            cached_analysis(session, "bmax", Subjects(model_id=mid), {}, lambda: {"b_max": math.nan})
    assert row_counts() == before


def test_non_finite_request_numbers_are_422_naming_the_field(client: TestClient, row_counts) -> None:
    from app.engine.core.errors import NonFiniteError

    mid = make_model(client)
    before = row_counts()
    calls = []
    for request, field in (({"kd": math.inf}, "kd"), ({"speeds": [1.0, math.nan]}, "speeds[1]"),
                           ({"milling": {"K_t": -math.inf}}, "milling.K_t")):
        with pytest.raises(NonFiniteError) as exc:
            with client.app.state.sessionmaker.begin() as session:
                cached_analysis(session, "bmax", Subjects(model_id=mid), request, lambda: calls.append(1) or {})
        assert exc.value.field == field and exc.value.code == "NonFiniteValue"
    assert calls == [] and row_counts() == before


def test_unknown_analysis_is_404(client: TestClient) -> None:
    r = client.get("/api/v1/analyses/12345")
    assert r.status_code == 404 and r.json()["error"] == "NotFound"


def test_a_race_between_identical_requests_stores_one_row(client: TestClient, row_counts, monkeypatch) -> None:
    """The loser of the race hits the unique (kind, hash) constraint and returns the winner's row."""
    from app.domains.analyses import repository

    mid = make_model(client)
    sm = client.app.state.sessionmaker
    with sm.begin() as session:
        winner = cached_analysis(session, "bmax", Subjects(model_id=mid), {"kd": 1.0}, lambda: {"b": 1.0})
    real_find = repository.find
    calls = {"n": 0}

    def find_misses_once(session, kind, h):
        calls["n"] += 1
        return None if calls["n"] == 1 else real_find(session, kind, h)

    monkeypatch.setattr(repository, "find", find_misses_once)
    with sm.begin() as session:
        loser = cached_analysis(session, "bmax", Subjects(model_id=mid), {"kd": 1.0}, lambda: {"b": 2.0})
        # the transaction is still usable after the savepoint rolled back
        assert session.execute(text("SELECT 1")).scalar() == 1
    assert loser.cached is True and loser.id == winner.id and loser.result == {"b": 1.0}
    assert row_counts()["analysis_results"] == 1
