"""The request guard (issue 15): hosts, cross-site writes, auth before the body, OPTIONS, heavy budget.

Regression tests of the probes: ``Host: evil.example`` answered 200; a form post from
``Origin: https://evil.example`` created a measurement; an unauthenticated 50 MB body was
parsed before the 401; ``OPTIONS`` answered ``Allow: GET`` where DELETE exists; an
abandoned identify stored a model nobody received.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any

import anyio
import pytest
from fastapi.testclient import TestClient

from app.api.guard import CANCEL_KEY, GuardMiddleware
from app.config import Settings
from tests.api.conftest import ClientFactory
from tests.api.test_identification import measurement_body, upload

TOKEN = "t" * 24


def _shape(body: dict[str, Any]) -> None:
    assert set(body) == {"error", "detail", "field"}


def test_host_allow_list(client: TestClient) -> None:
    r = client.get("/api/v1/models", headers={"Host": "evil.example"})
    assert r.status_code == 400
    _shape(r.json())
    assert r.json()["error"] == "InvalidHost" and r.json()["field"] == "Host"
    for host in ("localhost:8000", "127.0.0.1", "[::1]:8000", "testserver"):
        assert client.get("/api/v1/models", headers={"Host": host}).status_code == 200, host


def test_default_hosts_are_loopback_names(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("HILSTAB_ALLOWED_HOSTS", raising=False)
    assert Settings(DATABASE_URL="sqlite://").ALLOWED_HOSTS == ["localhost", "127.0.0.1", "::1"]


def test_cross_site_post_is_refused_and_writes_nothing(
    make_client: ClientFactory, row_counts: Callable[[], dict[str, int]],
) -> None:
    client = make_client(CORS_ORIGINS=["https://dash.example"])
    before = row_counts()
    form = {"file": ("frf.json", json.dumps(measurement_body(points=20)).encode(), "application/json")}
    for headers in ({"Origin": "https://evil.example"}, {"Sec-Fetch-Site": "cross-site"}, {"Origin": "null"}):
        r = client.post("/api/v1/measurements", files=form, headers=headers)
        assert r.status_code == 403, (headers, r.text)
        _shape(r.json())
        assert r.json()["error"] == "CrossSiteRequest"
        r = client.delete("/api/v1/models/1", headers=headers)
        assert r.status_code == 403
    assert row_counts() == before
    # the server's own pages, a trusted origin and non-browser clients may write
    for headers in ({"Origin": "http://testserver"}, {"Origin": "https://dash.example"},
                    {"Sec-Fetch-Site": "same-origin"}, {}):
        r = client.post("/api/v1/measurements", json=measurement_body(points=20, name=f"m {len(headers)}"),
                        headers=headers)
        assert r.status_code == 201, (headers, r.text)
        client.delete(f"/api/v1/measurements/{r.json()['id']}")
    # reads from another site are not writes: allowed (CORS decides what the page may see)
    assert client.get("/api/v1/models", headers={"Origin": "https://evil.example"}).status_code == 200


def test_options_and_405_name_every_method(client: TestClient) -> None:
    r = client.post("/api/v1/models", json={"name": "m", "A": [[-1]], "B": [[1]], "C": [[1]], "D": [[0]]})
    mid = r.json()["id"]
    r = client.options(f"/api/v1/models/{mid}")
    assert r.status_code == 204
    allow = {m.strip() for m in r.headers["allow"].split(",")}
    assert {"GET", "DELETE", "OPTIONS"} <= allow and "POST" not in allow
    r = client.put(f"/api/v1/models/{mid}", json={})
    assert r.status_code == 405
    _shape(r.json())
    assert {"GET", "DELETE"} <= {m.strip() for m in r.headers["allow"].split(",")}
    assert client.options("/api/v1/no-such-thing").status_code == 404


def test_non_utf8_json_is_one_shape_422(client: TestClient) -> None:
    r = client.post("/api/v1/models", content=b'{"name": "\xff\xfe"}', headers={"Content-Type": "application/json"})
    assert r.status_code == 422
    _shape(r.json())
    assert r.json()["field"] == "body"


async def _asgi_call(app: Any, method: str, path: str, headers: list[tuple[bytes, bytes]], body_chunks: list[bytes],
                     disconnect_after_body: bool = False) -> tuple[int, dict[str, str], bytes, int]:
    """Call ``app`` directly; returns status, headers, body and how many body bytes it pulled."""
    pulled = 0
    chunks = list(body_chunks)
    sent: list[dict[str, Any]] = []
    done = anyio.Event()

    async def receive() -> dict[str, Any]:
        nonlocal pulled
        if chunks:
            c = chunks.pop(0)
            pulled += len(c)
            return {"type": "http.request", "body": c, "more_body": bool(chunks)}
        if not disconnect_after_body:
            await done.wait()
        return {"type": "http.disconnect"}

    async def send(message: dict[str, Any]) -> None:
        sent.append(message)
        if message["type"] == "http.response.body" and not message.get("more_body"):
            done.set()

    scope = {"type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1", "method": method, "path": path,
             "raw_path": path.encode(), "query_string": b"", "root_path": "", "scheme": "http",
             "headers": [(b"host", b"testserver"), *headers], "client": ("127.0.0.1", 1), "server": ("testserver", 80)}
    await app(scope, receive, send)
    start = next((m for m in sent if m["type"] == "http.response.start"), None)
    status = start["status"] if start else 0
    hs = {k.decode(): v.decode() for k, v in (start["headers"] if start else [])}
    return status, hs, b"".join(m.get("body", b"") for m in sent if m["type"] == "http.response.body"), pulled


def test_unauthenticated_50mb_body_is_never_read(make_client: ClientFactory) -> None:
    client = make_client(AUTH_MODE="token", API_TOKEN=TOKEN, MAX_UPLOAD_BYTES=64 * 2**20)
    chunk = b" " * 2**20
    status, hs, body, pulled = anyio.run(
        _asgi_call, client.app, "POST", "/api/v1/models",
        [(b"content-type", b"application/json"), (b"content-length", str(50 * 2**20).encode())], [chunk] * 50)
    assert status == 401 and pulled == 0
    assert json.loads(body)["field"] == "Authorization" and hs["www-authenticate"] == "Bearer"
    # over the size limit: refused from Content-Length, also without reading
    status, _, body, pulled = anyio.run(
        _asgi_call, client.app, "POST", "/api/v1/models",
        [(b"authorization", f"Bearer {TOKEN}".encode()), (b"content-length", str(65 * 2**20).encode())], [chunk])
    assert status == 413 and pulled == 0
    r = client.get("/api/v1/models", headers={"Authorization": f"Bearer {TOKEN}"})
    assert r.status_code == 200


def test_abandoned_identify_stores_nothing(client: TestClient, row_counts: Callable[[], dict[str, int]]) -> None:
    mid = upload(client)
    before = row_counts()
    status, _, _, _ = anyio.run(
        _asgi_call, client.app, "POST", f"/api/v1/measurements/{mid}/identify",
        [(b"content-type", b"application/json")], [json.dumps({"order": 4}).encode()], True)
    assert status == 0  # nobody listens: no answer is sent
    assert row_counts() == before
    # the same request with a client that waits is stored
    r = client.post(f"/api/v1/measurements/{mid}/identify", json={"order": 4})
    assert r.status_code == 201
    assert row_counts()["models"] == before["models"] + 1


def _guard(app: Any, **settings: Any) -> GuardMiddleware:
    s = Settings(DATABASE_URL="sqlite://", ALLOWED_HOSTS=["testserver"], **settings)
    return GuardMiddleware(app, settings=s, router=None, check_token=None)  # type: ignore[arg-type]


def test_heavy_cap_time_limit_and_cancellation() -> None:
    release = anyio.Event()
    seen: list[Any] = []

    async def slow_app(scope: Any, receive: Any, send: Any) -> None:
        await receive()
        seen.append(scope[CANCEL_KEY])
        if scope["path"].endswith("/identify"):
            await release.wait()
        else:
            await anyio.sleep(0.5)
        await send({"type": "http.response.start", "status": 201, "headers": []})
        await send({"type": "http.response.body", "body": b"{}"})

    async def light_app(scope: Any, receive: Any, send: Any) -> None:
        await send({"type": "http.response.start", "status": 200, "headers": []})
        await send({"type": "http.response.body", "body": b"{}"})

    async def scenario() -> None:
        async def app(scope: Any, receive: Any, send: Any) -> None:
            await (light_app if scope["method"] == "GET" else slow_app)(scope, receive, send)

        guard = _guard(app, MAX_HEAVY_REQUESTS=1, MAX_REQUEST_SECONDS=0.2)
        results: dict[str, Any] = {}

        async def first() -> None:
            results["first"] = await _asgi_call(guard, "POST", "/api/v1/measurements/1/identify", [], [b"{}"])

        async with anyio.create_task_group() as tg:
            tg.start_soon(first)
            await anyio.sleep(0.05)
            results["second"] = await _asgi_call(guard, "POST", "/api/v1/models/1/synthesize", [], [b"{}"])
            results["light"] = await _asgi_call(guard, "GET", "/api/v1/models", [], [])
            await anyio.sleep(0.3)  # past the time limit: the first is answered 503 and cancelled...
            assert seen[0].is_set() and guard._heavy == 1  # ...and keeps its slot until its work ends
            release.set()
        status, hs, body, _ = results["second"]
        assert status == 503 and hs["retry-after"] == "5" and json.loads(body)["error"] == "ServiceBusy"
        assert results["light"][0] == 200
        status, hs, body, _ = results["first"]
        # the 503 only: the 201 the work sent afterwards was dropped
        assert status == 503 and int(hs["retry-after"]) >= 1 and json.loads(body)["error"] == "RequestTimeout"
        assert guard._heavy == 0
        # within the limit: answered, not cancelled
        status, *_ = await _asgi_call(_guard(app, MAX_REQUEST_SECONDS=5), "POST", "/api/v1/models/1/reduce", [],
                                      [b"{}"])
        assert status == 201 and not seen[-1].is_set()

    anyio.run(scenario)


def test_the_same_answers_on_both_databases(client: TestClient) -> None:
    client.post("/api/v1/models", json={"name": "m", "A": [[-1]], "B": [[1]], "C": [[1]], "D": [[0]]})
    for path, field in (("/api/v1/models?name_contains=%00", "name_contains"), ("/api/v1/models?name=a%00b", "name"),
                        ("/api/v1/measurements?name_contains=%00", "name_contains"),
                        ("/api/v1/shared-sessions/%00abc", "path")):
        r = client.get(path)
        assert r.status_code == 422, (path, r.text)
        _shape(r.json())
        assert r.json()["field"] == field
    r = client.get("/api/v1/controllers/99999999999")
    assert r.status_code == 422 and r.json()["field"] == "controller_id"
    assert client.get("/api/v1/models?name_contains=m").json()["total"] == 1
