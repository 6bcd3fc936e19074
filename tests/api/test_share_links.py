"""Share links of design sessions on the token machinery (issue 15).

A share link is an ``api_tokens`` row (scope ``read``, ``session_id`` set) holding only the
SHA-256 of its token. It opens its own session read-only (``GET
/api/v1/shared-sessions/{token}``, ``/ui/shared/{token}``), even with
``HILSTAB_AUTH_MODE=token`` and no bearer token, and nothing else: not another session, not
any other read, not as a bearer token. Revoking it or deleting the session stops it. The raw
token is in the create answer only: never in the database, nor in the logs (captured
records, and a live uvicorn's access log).
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import sys
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import create_engine, inspect, text

from app.api.auth import RedactTokens, redact
from app.config import Settings
from app.db import migrate
from app.db.session import make_engine
from tests.api.conftest import ClientFactory
from tests.live import free_port, running_server

ADMIN = "admin-token-for-share-links-0123"
STATE = {"page": "library", "notes": "shared view"}
REPO = Path(__file__).resolve().parents[2]


def _auth(tok: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {tok}"}


def _db_text(url: str) -> str:
    """Every row of the token and session tables, as text (to look for a raw token)."""
    eng = create_engine(url)
    try:
        with eng.connect() as conn:
            rows = [tuple(r) for t in ("api_tokens", "design_sessions") for r in conn.execute(text(f"SELECT * FROM {t}"))]
    finally:
        eng.dispose()
    return json.dumps(rows, default=str)


def _share(client: TestClient, sid: int, headers: dict[str, str]) -> dict[str, Any]:
    r = client.post(f"/api/v1/sessions/{sid}/share", headers=headers)
    assert r.status_code == 201, r.text
    assert r.headers["cache-control"] == "no-store"
    body = r.json()
    assert body["url"] == f"/ui/shared/{body['token']}" and body["token"].startswith("hss_")
    assert len(body["token"]) >= 4 + 43 and body["session_id"] == sid and body["revoked_at"] is None
    return body


def test_a_share_link_opens_its_session_and_nothing_else(make_client: ClientFactory, database_url: str,
                                                         caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.DEBUG)
    client = make_client(AUTH_MODE="token", API_TOKEN=ADMIN)
    admin = _auth(ADMIN)
    sid_a = client.post("/api/v1/sessions", json={"name": "a", "state": STATE}, headers=admin).json()["id"]
    sid_b = client.post("/api/v1/sessions", json={"name": "b", "state": {"page": "diagnose"}}, headers=admin).json()["id"]
    link = _share(client, sid_a, admin)
    tok = link["token"]
    other = _share(client, sid_b, admin)["token"]
    # its own session, without any bearer token: the API and the page
    r = client.get(f"/api/v1/shared-sessions/{tok}")
    assert r.status_code == 200 and r.json()["name"] == "a" and r.json()["state"] == STATE and "id" not in r.json()
    assert client.get(f"/api/v1/shared-sessions/{other}").json()["name"] == "b"  # each link its own session
    page = client.get(f"/ui/shared/{tok}")
    assert page.status_code == 200 and '"read_only": true' in page.text and "shared view" in page.text
    # nothing else: not as a bearer token, not another session's reads, not a write
    for path in ("/api/v1/sessions", f"/api/v1/sessions/{sid_a}", f"/api/v1/sessions/{sid_b}", "/api/v1/models",
                 "/api/v1/tokens", f"/api/v1/sessions/{sid_a}/shares", f"/api/v1/shared-sessions/{tok}/x"):
        r = client.get(path, headers=_auth(tok))
        assert r.status_code == 401 and r.json()["error"] == "Unauthorized" and r.json()["field"] == "Authorization", path
    for method, path in (("POST", "/api/v1/sessions"), ("PUT", f"/api/v1/sessions/{sid_a}"),
                         ("DELETE", f"/api/v1/sessions/{sid_a}"), ("POST", f"/api/v1/sessions/{sid_a}/share")):
        r = client.request(method, path, json={"name": "x", "state": {}}, headers=_auth(tok))
        assert r.status_code == 401, (method, path, r.text)
    for method in ("PUT", "DELETE"):  # through its own path: the read-only refusal, nothing changed
        r = client.request(method, f"/api/v1/shared-sessions/{tok}", json={"name": "x", "state": {}})
        assert r.status_code == 403 and r.json()["error"] == "ReadOnlySession" and r.json()["field"] == "token"
    assert client.get(f"/api/v1/sessions/{sid_a}", headers=admin).json()["state"] == STATE
    # an API token in the share path opens nothing (and a read token there is a 404, not a session)
    read = client.post("/api/v1/tokens", json={"name": "r", "scope": "read"}, headers=admin).json()["token"]
    assert client.get(f"/api/v1/shared-sessions/{read}").status_code == 401
    r = client.get(f"/api/v1/shared-sessions/{read}", headers=_auth(read))
    assert r.status_code == 404 and r.json()["field"] == "token"
    # listed (per session and among the tokens), with its use, never its token
    shares = client.get(f"/api/v1/sessions/{sid_a}/shares", headers=admin)
    assert shares.status_code == 200 and shares.json()["total"] == 1 and tok not in shares.text
    (item,) = shares.json()["items"]
    assert item["id"] == link["id"] and item["last_used_at"] is not None and "token" not in item and "url" not in item
    listed = client.get("/api/v1/tokens", params={"share_links": "true"}, headers=admin).json()
    assert sorted(t["session_id"] for t in listed["items"]) == [sid_a, sid_b]
    assert [t["name"] for t in client.get("/api/v1/tokens", params={"share_links": "false"},
                                          headers=admin).json()["items"]] == ["r"]
    assert client.get(f"/api/v1/sessions/{sid_a}", headers=admin).json()["shared"] is True
    # only the hash is stored
    stored = _db_text(database_url)
    assert tok not in stored and other not in stored and hashlib.sha256(tok.encode()).hexdigest() in stored
    # another session's path cannot revoke it; revoking stops it at once
    r = client.delete(f"/api/v1/sessions/{sid_b}/shares/{link['id']}", headers=admin)
    assert r.status_code == 404 and r.json()["field"] == "share_id"
    r = client.delete(f"/api/v1/sessions/{sid_a}/shares/{link['id']}", headers=admin)
    assert r.status_code == 200 and r.json()["revoked_at"] is not None
    assert client.get(f"/api/v1/shared-sessions/{tok}").status_code == 401
    r = client.get(f"/api/v1/shared-sessions/{tok}", headers=admin)
    assert r.status_code == 404 and r.json()["field"] == "token"
    assert client.get(f"/ui/shared/{tok}").status_code == 404
    assert client.get(f"/api/v1/sessions/{sid_a}", headers=admin).json()["shared"] is False
    assert client.get(f"/api/v1/shared-sessions/{other}").status_code == 200  # the other link still works
    # deleting the session deletes its links
    assert client.delete(f"/api/v1/sessions/{sid_b}", headers=admin).status_code == 204
    assert client.get(f"/api/v1/shared-sessions/{other}").status_code == 401
    assert client.get("/api/v1/tokens", params={"share_links": "true"}, headers=admin).json()["total"] == 1
    server_log = "\n".join(r.getMessage() for r in caplog.records if r.name != "httpx")  # httpx: the test's client
    assert "shared-sessions" not in server_log or "<share-token>" in server_log
    for t in (tok, other, read, ADMIN):
        assert t not in server_log


def test_share_link_refusals_name_the_field_and_write_nothing(client: TestClient, row_counts: Any) -> None:
    sid = client.post("/api/v1/sessions", json={"name": "s", "state": STATE}).json()["id"]
    link = _share(client, sid, {})
    before = row_counts()
    for method, path, status, field in (
        ("POST", "/api/v1/sessions/999999/share", 404, "id"),
        ("GET", "/api/v1/sessions/999999/shares", 404, "id"),
        ("DELETE", f"/api/v1/sessions/999999/shares/{link['id']}", 404, "id"),
        ("DELETE", f"/api/v1/sessions/{sid}/shares/999999", 404, "share_id"),
        ("GET", f"/api/v1/sessions/{sid}/shares?limit=100000", 422, "limit"),
        ("GET", "/api/v1/shared-sessions/hss_short", 404, "token"),
        ("GET", f"/api/v1/shared-sessions/{link['token'][:-2]}xy", 404, "token"),
    ):
        r = client.request(method, path)
        assert r.status_code == status and r.json()["field"] == field, (method, path, r.text)
    assert row_counts() == before
    # revoking twice keeps the first time
    first = client.delete(f"/api/v1/sessions/{sid}/shares/{link['id']}").json()["revoked_at"]
    assert client.delete(f"/api/v1/sessions/{sid}/shares/{link['id']}").json()["revoked_at"] == first


def test_redaction_blanks_share_tokens_in_log_records() -> None:
    tok = "hss_" + "A" * 43
    assert redact(f"GET /ui/shared/{tok} HTTP/1.1") == "GET /ui/shared/<share-token> HTTP/1.1"
    assert redact(f"/api/v1/shared-sessions/{tok}?x=1") == "/api/v1/shared-sessions/<share-token>?x=1"
    assert redact("/api/v1/sessions/3/shares/4") == "/api/v1/sessions/3/shares/4"
    record = logging.LogRecord("uvicorn.access", logging.INFO, __file__, 1, '%s - "%s %s HTTP/%s" %d',
                               ("127.0.0.1:5", "GET", f"/ui/shared/{tok}", "1.1", 200), None)
    assert RedactTokens().filter(record) and tok not in record.getMessage() and "<share-token>" in record.getMessage()


def test_the_access_log_of_a_live_server_never_shows_a_token(tmp_path: Path) -> None:
    """uvicorn's access log prints every path; a share link's token is blanked out, bearer tokens never appear."""
    port = free_port()
    env = {**os.environ, "HILSTAB_DATA_DIR": str(tmp_path), "HILSTAB_DATABASE_URL": "", "HILSTAB_AUTO_UPGRADE": "true",
           "HILSTAB_SEED_ON_START": "false", "HILSTAB_AUTH_MODE": "token", "HILSTAB_API_TOKEN": ADMIN,
           "PYTHONPATH": str(REPO)}
    argv = [sys.executable, "-m", "uvicorn", "--factory", "app.api.app:create_app", "--host", "127.0.0.1",
            "--port", str(port), "--log-level", "debug", "--access-log"]
    log = tmp_path / "server.log"
    with running_server(argv, port, env, log, cwd=REPO, timeout_s=60) as base, \
            httpx.Client(base_url=base, timeout=30, headers=_auth(ADMIN)) as http:
        sid = http.post("/api/v1/sessions", json={"name": "live", "state": STATE}).json()["id"]
        link = http.post(f"/api/v1/sessions/{sid}/share").json()
        tok = link["token"]
        bearer = http.post("/api/v1/tokens", json={"name": "w", "scope": "write"}).json()["token"]
        with httpx.Client(base_url=base, timeout=30) as anon:
            assert anon.get(f"/api/v1/shared-sessions/{tok}").status_code == 200
            assert anon.get(link["url"]).status_code == 200
            assert anon.put(f"/api/v1/shared-sessions/{tok}", json={"name": "x", "state": {}}).status_code == 403
            assert anon.get("/api/v1/models", headers=_auth(bearer)).status_code == 200
            assert anon.get("/api/v1/models", headers=_auth(tok)).status_code == 401
    text_ = log.read_text()
    assert "/ui/shared/<share-token>" in text_ and "/api/v1/shared-sessions/<share-token>" in text_, text_[-2000:]
    for t in (tok, bearer, ADMIN):
        assert t not in text_


def test_migration_moves_plain_share_tokens_to_hashes(tmp_path: Path) -> None:
    """A link made before 0016 keeps working; the plain-text column is gone; downgrade and upgrade again."""
    url = f"sqlite:///{tmp_path / 'm.sqlite3'}"
    engine = make_engine(url)
    migrate.upgrade(engine, "0015_tokens")
    old = "plainOldShareToken_" + "x" * 24
    with engine.begin() as conn:
        conn.execute(text("INSERT INTO design_sessions (name, state, share_token, created_at, updated_at) VALUES "
                          "('old', '{\"page\": \"library\"}', :t, '2026-12-01 00:00:00', '2026-12-01 00:00:00')"),
                     {"t": old})
    migrate.upgrade(engine)
    assert "share_token" not in {c["name"] for c in inspect(engine).get_columns("design_sessions")}
    with engine.connect() as conn:
        (row,) = conn.execute(text("SELECT name, scope, token_sha256, session_id FROM api_tokens")).all()
    assert tuple(row) == ("share:session-1:migrated", "read", hashlib.sha256(old.encode()).hexdigest(), 1)
    engine.dispose()
    assert old not in _db_text(url)
    from app.api.app import create_app

    with TestClient(create_app(Settings(DATABASE_URL=url, DATA_DIR=tmp_path, SEED_ON_START=False))) as client:
        r = client.get(f"/api/v1/shared-sessions/{old}")
        assert r.status_code == 200 and r.json()["name"] == "old"
        assert client.get("/api/v1/sessions/1").json()["shared"] is True
    engine = make_engine(url)
    migrate.upgrade(engine)  # idempotent at head
    from alembic import command

    command.downgrade(migrate.alembic_config(url), "0015_tokens")
    with engine.connect() as conn:
        assert conn.execute(text("SELECT COUNT(*) FROM api_tokens")).scalar_one() == 0
        assert conn.execute(text("SELECT share_token FROM design_sessions")).scalar_one() is None
    migrate.upgrade(engine)
    assert migrate.current_revision(engine) == migrate.head_revision()
    engine.dispose()


def test_hilstab_token_lists_and_revokes_share_links(make_client: ClientFactory, database_url: str,
                                                      monkeypatch: pytest.MonkeyPatch,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    from app.cli.main import main

    client = make_client()
    sid = client.post("/api/v1/sessions", json={"name": "cli", "state": STATE}).json()["id"]
    link = _share(client, sid, {})
    monkeypatch.setenv("HILSTAB_DATABASE_URL", database_url)
    assert main(["token", "list"]) == 0
    out = capsys.readouterr().out
    assert link["name"] in out and f"read (session {sid})" in out and link["token"] not in out
    assert main(["token", "revoke", link["name"]]) == 0
    capsys.readouterr()
    assert client.get(f"/api/v1/shared-sessions/{link['token']}").status_code == 404
    assert client.get(f"/api/v1/sessions/{sid}/shares").json()["items"][0]["revoked_at"] is not None
