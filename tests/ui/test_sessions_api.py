"""/api/v1/sessions and /api/v1/shared-sessions on SQLite and PostgreSQL (issue 11)."""

from __future__ import annotations

from fastapi.testclient import TestClient

STATE = {"page": "design", "rig_id": 1, "kd_Ns_per_m": 749.94, "zeta_min": 0.03, "b_max_floor": 7100,
         "overlays": [{"kind": "model", "id": 2}], "notes": "pinning at high K_D"}


def test_create_get_list_update_delete(client: TestClient) -> None:
    r = client.post("/api/v1/sessions", json={"name": "tune seed rig", "state": STATE})
    assert r.status_code == 201, r.text
    body = r.json()
    assert set(body) == {"id", "url"} and body["url"] == f"/ui/sessions/{body['id']}"
    assert r.headers["location"] == f"/api/v1/sessions/{body['id']}"
    sid = body["id"]
    got = client.get(f"/api/v1/sessions/{sid}").json()
    assert got["state"] == STATE and got["name"] == "tune seed rig" and got["shared"] is False
    client.post("/api/v1/sessions", json={"name": "other", "state": {"page": "library"}})
    listed = client.get("/api/v1/sessions").json()
    assert listed["total"] == 2 and [s["name"] for s in listed["items"]] == ["tune seed rig", "other"]
    assert listed["items"][0]["page"] == "design"
    assert client.get("/api/v1/sessions", params={"name_contains": "SEED"}).json()["total"] == 1
    new = {**STATE, "kd_Ns_per_m": 168.06}
    put = client.put(f"/api/v1/sessions/{sid}", json={"name": "renamed", "state": new})
    assert put.status_code == 200 and put.json()["state"] == new and put.json()["name"] == "renamed"
    assert client.get(f"/api/v1/sessions/{sid}").json()["state"]["kd_Ns_per_m"] == 168.06
    assert client.delete(f"/api/v1/sessions/{sid}").status_code == 204
    gone = client.get(f"/api/v1/sessions/{sid}")
    assert gone.status_code == 404 and gone.json()["field"] == "id"


def test_share_link_is_unguessable_and_read_only(client: TestClient) -> None:
    sid = client.post("/api/v1/sessions", json={"name": "s", "state": STATE}).json()["id"]
    first = client.post(f"/api/v1/sessions/{sid}/share")
    assert first.status_code == 201 and first.headers["cache-control"] == "no-store"
    a = first.json()["url"]
    b = client.post(f"/api/v1/sessions/{sid}/share").json()["url"]
    assert a != b and a.startswith("/ui/shared/")  # a new link on every call (tokens are stored hashed only)
    token = a.rsplit("/", 1)[1]
    assert len(token) >= 40 and str(sid) != token and first.json()["token"] == token
    other = client.post("/api/v1/sessions", json={"name": "t", "state": STATE}).json()["id"]
    assert client.post(f"/api/v1/sessions/{other}/share").json()["url"] not in (a, b)
    assert client.get(f"/api/v1/shared-sessions/{b.rsplit('/', 1)[1]}").status_code == 200
    view = client.get(f"/api/v1/shared-sessions/{token}").json()
    assert view["state"] == STATE and view["read_only"] is True and "id" not in view
    assert client.get(f"/api/v1/sessions/{sid}").json()["shared"] is True
    for method in ("PUT", "DELETE"):
        r = client.request(method, f"/api/v1/shared-sessions/{token}", json={"name": "x", "state": {}})
        assert r.status_code == 403, r.text
        assert r.json() == {"error": "ReadOnlySession", "detail": r.json()["detail"], "field": "token"}
    assert client.get(f"/api/v1/sessions/{sid}").json()["state"] == STATE
    bad = client.get(f"/api/v1/shared-sessions/{token[:-1]}x")
    assert bad.status_code == 404 and bad.json()["field"] == "token"
    client.delete(f"/api/v1/sessions/{sid}")
    assert client.get(f"/api/v1/shared-sessions/{token}").status_code == 404


def test_refusals_name_the_field_and_write_nothing(client: TestClient, row_counts) -> None:
    before = row_counts()
    cases = [
        ({"name": "", "state": {}}, 422, "name"),
        ({"name": "x"}, 422, "state"),
        ({"name": "x", "state": [1, 2]}, 422, "state"),
        ({"name": "x", "state": {"page": "nowhere"}}, 422, "state.page"),
        ({"name": "x", "state": {"page": "design"}}, 422, "state.rig_id"),
        ({"name": "x", "state": {"page": "model", "model_id": "3"}}, 422, "state.model_id"),
        ({"name": "x", "state": {"page": "synthesize", "model_id": 0}}, 422, "state.model_id"),
        ({"name": "x", "state": {"notes": "a" * 300_000}}, 413, "state"),
        ({"name": "x", "state": {}, "extra": 1}, 422, "extra"),
        ({"name": "x\u0000", "state": {}}, 422, "name"),
    ]
    for body, status, field in cases:
        r = client.post("/api/v1/sessions", json=body)
        assert r.status_code == status, (body, r.text)
        assert r.json()["field"] == field, (body, r.json())
    sid = client.post("/api/v1/sessions", json={"name": "ok", "state": {}}).json()["id"]
    r = client.put(f"/api/v1/sessions/{sid}", json={"name": "ok", "state": {"page": 3}})
    assert r.status_code == 422 and r.json()["field"] == "state.page"
    assert client.get(f"/api/v1/sessions/{sid}").json()["state"] == {}
    for path in ("/api/v1/sessions/999999", "/api/v1/sessions/999999/share"):
        r = client.get(path) if not path.endswith("share") else client.post(path)
        assert r.status_code == 404 and r.json()["field"] == "id"
    assert client.put("/api/v1/sessions/999999", json={"name": "a", "state": {}}).status_code == 404
    assert client.get("/api/v1/sessions", params={"limit": 100000}).json()["field"] == "limit"
    client.delete(f"/api/v1/sessions/{sid}")
    assert row_counts() == before


def test_ui_session_pages_are_shells_and_shared_pages_restore_on_the_server(client: TestClient) -> None:
    sid = client.post("/api/v1/sessions", json={"name": "restore me </script>", "state": STATE}).json()["id"]
    # /ui/sessions/{id}: only the id; session.js loads the session from the API (the same in every auth mode)
    page = client.get(f"/ui/sessions/{sid}")
    assert page.status_code == 200 and 'src="/ui/static/js/session.js"' in page.text
    assert f'{{"page": "session", "session_id": {sid}, "read_only": false}}' in page.text
    assert "restore me" not in page.text and STATE["notes"] not in page.text
    missing = client.get("/ui/sessions/987654321")  # a missing session: the same shell (the API's 404 shows in the page)
    assert missing.status_code == 200 and missing.text.replace("987654321", str(sid)) == page.text
    assert client.get("/ui/sessions/0").json()["field"] == "session_id"
    # /ui/shared/{token}: the link is the credential, the page restores its session on the server
    url = client.post(f"/api/v1/sessions/{sid}/share").json()["url"]
    shared = client.get(url)
    assert shared.status_code == 200 and '"read_only": true' in shared.text and f'"session_id": {sid}' not in shared.text
    assert 'src="/ui/static/js/design.js"' in shared.text and STATE["notes"] in shared.text
    assert "</script>\"" not in shared.text and "restore me <\\/script>" in shared.text  # the bootstrap JSON is escaped
    assert client.get("/ui/shared/not-a-valid-token-at-all").status_code == 404
    for path in ("/ui/", "/ui/diagnose", "/ui/models/1", "/ui/models/1/synthesize", "/ui/rigs/1/design"):
        r = client.get(path)
        assert r.status_code == 200 and "text/html" in r.headers["content-type"], path
        assert "http://" not in r.text.replace("http://127.0.0.1", "") and "https://" not in r.text, path
    js = client.get("/ui/static/plotly.min.js")
    assert js.status_code == 200 and js.headers["content-type"].startswith("text/javascript") and len(js.content) > 1e6
    assert client.get("/ui/static/../routes.py").status_code == 404
    assert client.get("/ui/static/js/nope.js").status_code == 404


def test_no_page_or_script_names_another_host() -> None:
    from pathlib import Path

    import app.ui

    root = Path(app.ui.__file__).parent
    files = [p for p in root.rglob("*") if p.suffix in (".html", ".js", ".css")]
    assert len(files) >= 10
    for p in files:
        text = p.read_text()
        assert "http://" not in text and "https://" not in text and "//cdn" not in text, p
