"""Scoped hashed tokens, ``hilstab serve`` refusing an open network bind, and ``db backup/restore`` (issue 15)."""

from __future__ import annotations

import hashlib
import json
import logging
import sqlite3
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import create_engine, text

from app.cli.main import main
from app.cli.server import is_loopback
from tests.api.conftest import ClientFactory

ADMIN = "admin-token-0123456789"


def _cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    try:
        code = main(list(argv))
    except SystemExit as exc:
        code = int(exc.code or 0)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_token_scopes_hashes_and_revocation(
    make_client: ClientFactory, database_url: str, monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str], caplog: pytest.LogCaptureFixture,
) -> None:
    client = make_client(AUTH_MODE="token", API_TOKEN=ADMIN)
    monkeypatch.setenv("HILSTAB_DATABASE_URL", database_url)
    tokens: dict[str, str] = {}
    for scope in ("read", "write"):
        code, out, _ = _cli(capsys, "token", "create", "--name", f"ci-{scope}", "--scope", scope, "--json")
        assert code == 0
        created = json.loads(out)
        assert created["scope"] == scope and created["token"].startswith("hst_")
        assert len(created["token"]) >= 4 + 43  # 32 random bytes, url-safe base64
        tokens[scope] = created["token"]
    # a taken name is refused, exit 2
    code, _, err = _cli(capsys, "token", "create", "--name", "ci-read", "--scope", "read")
    assert code == 2 and "exists" in err
    # only the SHA-256 is stored
    eng = create_engine(database_url)
    with eng.connect() as conn:
        stored = {r[0]: r[1] for r in conn.execute(text("SELECT name, token_sha256 FROM api_tokens"))}
    eng.dispose()
    for scope, tok in tokens.items():
        assert stored[f"ci-{scope}"] == hashlib.sha256(tok.encode()).hexdigest()
        assert tok not in json.dumps(stored)
    caplog.set_level(logging.DEBUG)

    def auth(tok: str) -> dict[str, str]:
        return {"Authorization": f"Bearer {tok}"}

    model = {"name": "m", "A": [[-1]], "B": [[1]], "C": [[1]], "D": [[0]]}
    assert client.get("/api/v1/models", headers=auth(tokens["read"])).status_code == 200
    r = client.post("/api/v1/models", json=model, headers=auth(tokens["read"]))
    assert r.status_code == 403 and r.json()["error"] == "Forbidden" and "'write'" in r.json()["detail"]
    r = client.post("/api/v1/models", json=model, headers=auth(tokens["write"]))
    assert r.status_code == 201
    assert client.post("/api/v1/models", json={**model, "name": "m2"}, headers=auth(ADMIN)).status_code == 201
    assert client.get("/api/v1/models", headers=auth("hst_" + "x" * 43)).status_code == 401
    assert client.get("/api/v1/models").status_code == 401
    # list shows names, scopes and use, never a token
    code, out, _ = _cli(capsys, "token", "list", "--json")
    listed = json.loads(out)["tokens"]
    assert [t["name"] for t in listed] == ["ci-read", "ci-write"]
    assert all(t["last_used_at"] is not None for t in listed) and "hst_" not in out
    # revoked: refused at once
    code, _, _ = _cli(capsys, "token", "revoke", "ci-write")
    assert code == 0
    assert client.get("/api/v1/models", headers=auth(tokens["write"])).status_code == 401
    code, _, err = _cli(capsys, "token", "revoke", "no-such")
    assert code == 2
    # tokens never appear in logs
    for tok in (*tokens.values(), ADMIN):
        assert tok not in caplog.text


def test_serve_refuses_a_network_bind_without_auth(monkeypatch: pytest.MonkeyPatch, tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv("HILSTAB_DATA_DIR", str(tmp_path))
    monkeypatch.setenv("HILSTAB_AUTH_MODE", "none")
    code, _, err = _cli(capsys, "serve", "--host", "0.0.0.0", "--port", "1")
    assert code == 2 and "--insecure-no-auth" in err and "HILSTAB_AUTH_MODE=token" in err
    assert is_loopback("127.0.0.1") and is_loopback("127.5.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.5") and not is_loopback("example.org")


def test_sqlite_backup_restore_round_trip(make_client: ClientFactory, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    db = tmp_path / "data" / "hilstab.sqlite3"
    url = f"sqlite:///{db}"
    client = make_client(DATABASE_URL=url, AUTO_UPGRADE=True)
    for i in range(3):
        r = client.post("/api/v1/models", json={"name": f"m{i}", "A": [[-1.0 - i / 3, 0.1], [0, -2]],
                                                "B": [[1], [0.3]], "C": [[1, 0]], "D": [[0]]})
        assert r.status_code == 201

    def snapshot(path: Path) -> dict[str, list[tuple[object, ...]]]:
        con = sqlite3.connect(path)
        try:
            names = [r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table' ORDER BY name")]
            return {n: con.execute(f'SELECT * FROM "{n}" ORDER BY 1').fetchall() for n in names}
        finally:
            con.close()

    before = snapshot(db)
    monkeypatch.setenv("HILSTAB_DATABASE_URL", url)
    backup_file = tmp_path / "backup.sqlite3"
    code, _, err = _cli(capsys, "db", "backup", str(backup_file))
    assert code == 0 and "pages" in err
    assert snapshot(backup_file) == before  # every row, blobs bit-equal
    code, _, err = _cli(capsys, "db", "backup", str(backup_file))
    assert code == 2 and "exists" in err
    # the data changes, then the backup is restored
    assert client.delete("/api/v1/models/1").status_code == 204
    client.post("/api/v1/models", json={"name": "later", "A": [[-3]], "B": [[1]], "C": [[1]], "D": [[0]]})
    assert snapshot(db) != before
    code, _, _ = _cli(capsys, "db", "restore", str(backup_file))
    assert code == 0
    after = snapshot(db)
    assert {k: len(v) for k, v in after.items()} == {k: len(v) for k, v in before.items()}
    assert after == before
    blobs = [v for row in after["models"] for v in row if isinstance(v, bytes)]
    assert blobs and blobs == [v for row in before["models"] for v in row if isinstance(v, bytes)]
    # a file that is not a backup is refused
    junk = tmp_path / "junk.sqlite3"
    junk.write_bytes(b"not a database at all" * 100)
    code, _, err = _cli(capsys, "db", "restore", str(junk))
    assert code == 2 and "not a hilstab SQLite backup" in err


def test_postgresql_backup_prints_pg_dump(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv("HILSTAB_DATABASE_URL", "postgresql+psycopg://hil@db.example:5432/hilstab")
    code, out, _ = _cli(capsys, "db", "backup", "dump.pgc")
    assert code == 0 and out.startswith("pg_dump --format=custom") and "postgresql://hil@db.example:5432/hilstab" in out
    code, out, _ = _cli(capsys, "db", "restore", "dump.pgc")
    assert code == 0 and out.startswith("pg_restore --clean")


def _bearer(tok: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {tok}"}


def _is_error(r: Any, status: int, code: str, field: str | None) -> None:
    assert r.status_code == status, r.text
    body = r.json()
    assert set(body) == {"error", "detail", "field"} and body["error"] == code and body["field"] == field, body


def test_token_endpoints_scopes_401_and_403(make_client: ClientFactory, database_url: str, row_counts: Any,
                                            monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
                                            caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.DEBUG)
    client = make_client(AUTH_MODE="token", API_TOKEN=ADMIN)
    made: dict[str, dict[str, Any]] = {}
    for scope in ("read", "write", "admin"):
        r = client.post("/api/v1/tokens", json={"name": f"http-{scope}", "scope": scope}, headers=_bearer(ADMIN))
        assert r.status_code == 201, r.text
        assert r.headers["cache-control"] == "no-store" and r.headers["location"] == f"/api/v1/tokens/{r.json()['id']}"
        made[scope] = r.json()
        assert made[scope]["token"].startswith("hst_") and made[scope]["scope"] == scope
        assert made[scope]["session_id"] is None and made[scope]["revoked_at"] is None
    tok = {s: m["token"] for s, m in made.items()}
    model = {"name": "m", "A": [[-1]], "B": [[1]], "C": [[1]], "D": [[0]]}
    # read: reads, never writes, never manages tokens
    assert client.get("/api/v1/models", headers=_bearer(tok["read"])).status_code == 200
    r = client.post("/api/v1/models", json=model, headers=_bearer(tok["read"]))
    _is_error(r, 403, "Forbidden", "Authorization")
    assert "'read'" in r.json()["detail"] and "'write'" in r.json()["detail"]
    # write: writes, never manages tokens (not even reading the list)
    assert client.post("/api/v1/models", json=model, headers=_bearer(tok["write"])).status_code == 201
    for method, path, body in (("GET", "/api/v1/tokens", None), ("POST", "/api/v1/tokens", {"name": "x", "scope": "read"}),
                               ("GET", f"/api/v1/tokens/{made['read']['id']}", None),
                               ("DELETE", f"/api/v1/tokens/{made['read']['id']}", None)):
        for scope in ("read", "write"):
            r = client.request(method, path, json=body, headers=_bearer(tok[scope]))
            _is_error(r, 403, "Forbidden", "Authorization")
            assert "needs 'admin'" in r.json()["detail"], r.json()
    # no token or a wrong one: 401 with WWW-Authenticate, the same shape
    for headers in ({}, _bearer("hst_" + "x" * 43), _bearer(ADMIN + "x"), {"Authorization": f"Basic {ADMIN}"}):
        r = client.get("/api/v1/tokens", headers=headers)
        _is_error(r, 401, "Unauthorized", "Authorization")
        assert r.headers["www-authenticate"] == "Bearer"
    # admin (a made one, not only HILSTAB_API_TOKEN) manages tokens; the list never shows a token
    listed = client.get("/api/v1/tokens", headers=_bearer(tok["admin"]))
    assert listed.status_code == 200 and listed.json()["total"] == 3
    assert [t["name"] for t in listed.json()["items"]] == ["http-read", "http-write", "http-admin"]
    assert all("token" not in t for t in listed.json()["items"]) and "hst_" not in listed.text
    used = {t["name"]: t["last_used_at"] for t in listed.json()["items"]}
    assert all(used[f"http-{s}"] is not None for s in ("read", "write", "admin"))
    got = client.get(f"/api/v1/tokens/{made['write']['id']}", headers=_bearer(tok["admin"]))
    assert got.status_code == 200 and got.json()["name"] == "http-write" and "token" not in got.json()
    # refusals name the field and write nothing
    before = row_counts()
    for body, status, field in (({"name": "", "scope": "read"}, 422, "name"), ({"name": "x", "scope": "root"}, 422, "scope"),
                                ({"name": "x" * 101, "scope": "read"}, 422, "name"), ({"name": "x"}, 422, "scope"),
                                ({"name": "a\x00b", "scope": "read"}, 422, "name"),
                                ({"name": "x", "scope": "read", "extra": 1}, 422, "extra"),
                                ({"name": "http-read", "scope": "admin"}, 409, "name")):
        r = client.post("/api/v1/tokens", json=body, headers=_bearer(tok["admin"]))
        assert r.status_code == status and r.json()["field"] == field, (body, r.text)
    for path in ("/api/v1/tokens/999999", "/api/v1/tokens/0"):
        r = client.delete(path, headers=_bearer(tok["admin"]))
        assert r.status_code in (404, 422) and r.json()["field"] in ("id", "token_id"), r.text
    assert row_counts() == before
    # revoke over HTTP: refused at once, the record stays; idempotent
    r = client.delete(f"/api/v1/tokens/{made['write']['id']}", headers=_bearer(tok["admin"]))
    assert r.status_code == 200 and r.json()["revoked_at"] is not None
    again = client.delete(f"/api/v1/tokens/{made['write']['id']}", headers=_bearer(tok["admin"]))
    assert again.json()["revoked_at"] == r.json()["revoked_at"]
    _is_error(client.get("/api/v1/models", headers=_bearer(tok["write"])), 401, "Unauthorized", "Authorization")
    # the CLI sees the same table: what HTTP made and revoked, and what it makes is usable over HTTP
    monkeypatch.setenv("HILSTAB_DATABASE_URL", database_url)
    code, out, _ = _cli(capsys, "token", "list", "--json")
    cli = {t["name"]: t for t in json.loads(out)["tokens"]}
    assert code == 0 and set(cli) == {"http-read", "http-write", "http-admin"} and cli["http-write"]["revoked_at"]
    code, out, _ = _cli(capsys, "token", "create", "--name", "cli-read", "--scope", "read", "--json")
    cli_token = json.loads(out)["token"]
    assert client.get("/api/v1/models", headers=_bearer(cli_token)).status_code == 200
    assert "cli-read" in [t["name"] for t in client.get("/api/v1/tokens", headers=_bearer(ADMIN)).json()["items"]]
    code, _, _ = _cli(capsys, "token", "revoke", "http-read")
    assert code == 0
    _is_error(client.get("/api/v1/models", headers=_bearer(tok["read"])), 401, "Unauthorized", "Authorization")
    for t in (*tok.values(), cli_token, ADMIN):
        assert t not in caplog.text


def test_token_endpoints_without_auth_mode(client: Any) -> None:
    """With ``HILSTAB_AUTH_MODE=none`` (loopback only) tokens can be prepared before switching to token mode."""
    r = client.post("/api/v1/tokens", json={"name": "later", "scope": "write"})
    assert r.status_code == 201 and r.json()["token"].startswith("hst_")
    assert client.get("/api/v1/tokens").json()["items"][0]["name"] == "later"
    # a cross-site page cannot mint one (the guard's Origin check covers this route like any write)
    r = client.post("/api/v1/tokens", json={"name": "evil", "scope": "admin"}, headers={"Origin": "https://evil.example"})
    assert r.status_code == 403 and r.json()["error"] == "CrossSiteRequest"
    assert client.get("/api/v1/tokens").json()["total"] == 1
