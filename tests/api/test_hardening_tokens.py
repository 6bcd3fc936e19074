"""Scoped hashed tokens, ``hilstab serve`` refusing an open network bind, and ``db backup/restore`` (issue 15)."""

from __future__ import annotations

import hashlib
import json
import logging
import sqlite3
from pathlib import Path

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
