"""``/api/v1/approvals``, a model's approval history and badge, on SQLite and PostgreSQL (issue 12)."""

from __future__ import annotations

import copy
import json
from datetime import UTC, datetime
from typing import Any

import pytest
from fastapi.testclient import TestClient

from app.db.arrays import pack
from app.db.tables import Controller
from app.engine.approval.checks import ControllerSpec, Subject, evaluate
from app.engine.approval.policy import parse_policy
from app.engine.core.fdata import parse_frf_csv
from app.engine.core.statespace import StateSpace
from tests import approval_truth as truth


def _post_model(client: TestClient, doc: dict[str, Any]) -> int:
    r = client.post("/api/v1/models", json=doc)
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


def _controller(client: TestClient, gain: float, model_id: int) -> int:
    with client.app.state.sessionmaker.begin() as session:
        row = Controller(name=f"dK_D {gain}", kind="static", method="pd", model_id=model_id, n_states=0, n_inputs=4,
                         n_outputs=1, D=pack(truth.controller_doc(gain)["controller"]["K"]), inputs=truth.OUTPUTS,
                         outputs=["u"], result={"verified": True}, description="extra derivative feedback")
        session.add(row)
        session.flush()
        return int(row.id)


CSV = "\n".join(truth.measurement_rows()) + "\n"


@pytest.fixture
def stored(client: TestClient) -> dict[str, int]:
    model_id = _post_model(client, truth.model_doc())
    baseline = _post_model(client, truth.model_doc(name="approved"))
    r = client.post("/api/v1/measurements", files={"file": ("sweep.csv", CSV, "text/csv")},
                    data={"name": "sweep", "units": json.dumps({"length": "mm", "force": "N", "time": "s"})})
    assert r.status_code == 201, r.text
    return {"model_id": model_id, "measurement_id": int(r.json()["id"]), "baseline_model_id": baseline,
            "controller_id": _controller(client, -10.0, model_id)}


def test_approval_is_stored_with_history_and_badge(client: TestClient, stored: dict[str, int]) -> None:
    mid = stored["model_id"]
    none = client.get(f"/api/v1/models/{mid}/badge.svg")
    assert none.status_code == 200 and none.headers["content-type"].startswith("image/svg+xml")
    assert ">none<" in none.text and "http" not in none.text.replace("http://www.w3.org/2000/svg", "")
    r = client.post("/api/v1/approvals", json={"policy": truth.base_policy(local=False), **stored})
    assert r.status_code == 201, r.text
    first = r.json()
    assert first["verdict"] == "approved" and len(first["checks"]) == 7 and all(c["passed"] for c in first["checks"])
    assert r.headers["location"] == f"/api/v1/approvals/{first['id']}"
    assert first["subject"]["model_id"] == mid and len(first["policy_sha256"]) == 64 and first["engine_version"]
    assert client.get(f"/api/v1/approvals/{first['id']}").json() == first
    stricter = truth.base_policy(local=False)
    stricter["check"][3]["min"] = 190.0
    second = client.post("/api/v1/approvals", json={"policy": stricter, **stored}).json()
    assert second["verdict"] == "rejected" and [c["passed"] for c in second["checks"]].count(False) == 1
    hist = client.get(f"/api/v1/models/{mid}/approvals").json()
    assert [h["id"] for h in hist["items"]] == [second["id"], first["id"]] and hist["total"] == 2
    assert hist["items"][0]["passed"] == 6 and hist["items"][0]["total"] == 7
    badge = client.get(f"/api/v1/models/{mid}/badge.svg")
    today = datetime.now(UTC).date().isoformat()
    assert f"rejected {today}" in badge.text and "#c62828" in badge.text
    assert badge.headers["cache-control"] == "public, max-age=300"
    again = client.get(f"/api/v1/models/{mid}/badge.svg", headers={"if-none-match": badge.headers["etag"]})
    assert again.status_code == 304
    by_policy = client.get(f"/api/v1/models/{mid}/approvals", params={"policy": "nobody's"}).json()
    assert by_policy["total"] == 0
    # append-only: no way to edit or delete
    assert client.put(f"/api/v1/approvals/{first['id']}", json={}).status_code == 405
    assert client.delete(f"/api/v1/approvals/{first['id']}").status_code == 405


def test_server_result_equals_the_engine_on_the_same_objects(client: TestClient, stored: dict[str, int]) -> None:
    delayed = "\n".join(truth.measurement_rows(delay_s=0.8e-3)) + "\n"
    r = client.post("/api/v1/measurements", files={"file": ("d.csv", delayed, "text/csv")},
                    data={"name": "delayed", "units": json.dumps({"length": "mm"})})
    ids = {**stored, "measurement_id": int(r.json()["id"])}
    doc = truth.base_policy(local=False)
    doc["check"][2]["allow"] = []
    out = client.post("/api/v1/approvals", json={"policy": doc, **ids}).json()
    assert out["verdict"] == "rejected"
    local = evaluate(parse_policy({**doc, "subject": {}}, origin="ids"), Subject(
        StateSpace.from_dict(truth.model_doc()), parse_frf_csv(delayed, {"length": "mm"}),
        ControllerSpec.from_dict(truth.controller_doc(-10.0)), StateSpace.from_dict(truth.model_doc()),
        units_source="stored with the measurement",
    )).to_dict()
    assert out["checks"] == local["checks"] and out["policy_sha256"] == local["policy_sha256"]


API_BAD = [(i, m, p) for i, m, p, api in truth.BAD_POLICIES if api] + [
    ("a file in the subject", truth._set(["subject", "model"], "m.json"), "subject.model"),
    ("unit not recognised", truth._set(["subject", "measurement_units"], {"length": "inch"}), "subject.measurement_units.length"),
    ("units contradict the stored ones", truth._set(["subject", "measurement_units"], {"length": "m"}), "subject.measurement_units"),
    ("ids disagree", truth._set(["subject", "model_id"], 999), "subject.model_id"),
]


def test_bad_policies_are_422_naming_the_field_and_store_nothing(client: TestClient, stored: dict[str, int],
                                                                 row_counts: Any) -> None:
    assert len(API_BAD) >= 15
    before = row_counts()
    for name, mutate, path in API_BAD:
        doc = truth.base_policy(local=False)
        mutate(doc)
        r = client.post("/api/v1/approvals", json={"policy": doc, **stored})
        assert r.status_code == 422, (name, r.text)
        body = r.json()
        assert set(body) == {"error", "detail", "field"} and body["field"] == f"policy.{path}", (name, body)
    # a check needing what the request does not give
    for missing, path in (("measurement_id", "check[1].kind"), ("controller_id", "check[6].kind"),
                          ("baseline_model_id", "check[5].kind")):
        ids = {k: v for k, v in stored.items() if k != missing}
        r = client.post("/api/v1/approvals", json={"policy": truth.base_policy(local=False), **ids})
        assert r.status_code == 422 and r.json()["field"] == f"policy.{path}", r.text
    r = client.post("/api/v1/approvals", json={"policy": truth.base_policy(local=False), **stored, "measurement_id": 9999})
    assert r.status_code == 404 and r.json()["field"] == "measurement_id"
    r = client.post("/api/v1/approvals", json={"policy": "not an object", **stored})
    assert r.status_code == 422 and r.json()["field"] == "policy"
    assert row_counts() == before


def test_history_and_badge_of_an_unknown_model_are_404(client: TestClient) -> None:
    for url in ("/api/v1/models/77/approvals", "/api/v1/models/77/badge.svg", "/api/v1/approvals/5"):
        r = client.get(url)
        assert r.status_code == 404 and set(r.json()) == {"error", "detail", "field"}


def test_history_limit_is_bounded(client: TestClient, stored: dict[str, int]) -> None:
    r = client.get(f"/api/v1/models/{stored['model_id']}/approvals", params={"limit": 10**6})
    assert r.status_code == 422 and r.json()["field"] == "limit"


def test_policy_document_is_kept_as_submitted(client: TestClient, stored: dict[str, int]) -> None:
    doc = truth.base_policy(local=False)
    doc["check"] = doc["check"][:1]
    out = client.post("/api/v1/approvals", json={"policy": copy.deepcopy(doc), **stored}).json()
    assert out["policy_document"] == doc


def _leaves(doc: Any, path: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    if isinstance(doc, dict):
        return [p for k, v in doc.items() for p in _leaves(v, (*path, k))] or [path]
    if isinstance(doc, list):
        return [p for k, v in enumerate(doc) for p in _leaves(v, (*path, k))] or [path]
    return [path]


#: Replacement values sent raw (NaN and Infinity as JSON tokens, 1e400 read as inf, a 400-digit integer).
JUNK = ["NaN", "Infinity", "-1e400", "1" + "0" * 400, "-3", "0", "true", "null", '"x\\u0000y"', "[]", "{}", '"y_t"']


@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)
def test_no_mutation_of_the_policy_gets_a_5xx_or_writes_on_refusal(client: TestClient, stored: dict[str, int],
                                                                    row_counts: Any) -> None:
    base = truth.base_policy(local=False)
    base["check"] = [c for c in base["check"] if c["kind"] != "diagnosis"]  # keep each accepted request fast
    problems = []
    for path in _leaves(base):
        for junk in JUNK:
            body = json.dumps({"policy": base, **stored})
            marker = "\"__JUNK__\""
            doc = copy.deepcopy(base)
            node: Any = doc
            for key in path[:-1]:
                node = node[key]
            node[path[-1]] = "__JUNK__"
            body = json.dumps({"policy": doc, **stored}).replace(marker, junk)
            before = row_counts()
            r = client.post("/api/v1/approvals", content=body, headers={"content-type": "application/json"})
            if r.status_code >= 500:
                problems.append((path, junk, r.status_code))
            elif r.status_code >= 400:
                if set(r.json()) != {"error", "detail", "field"} or row_counts() != before:
                    problems.append((path, junk, r.text))
    for junk in ["-1", "0", str(2**63), "1.5", '"3"', "null"]:
        for key in ("model_id", "measurement_id", "controller_id", "baseline_model_id"):
            body = json.dumps({"policy": base, **stored, key: "__JUNK__"}).replace('"__JUNK__"', junk)
            r = client.post("/api/v1/approvals", content=body, headers={"content-type": "application/json"})
            if r.status_code >= 500 or (r.status_code >= 400 and set(r.json()) != {"error", "detail", "field"}):
                problems.append((key, junk, r.text))
    assert not problems, problems[:5]
