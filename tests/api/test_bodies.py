"""Request bodies (issue 15): JSON parsed off the event loop, model sizes checked on the decoded lists.

* Every ``/api/v1`` route is an :class:`app.api.body.BodyRoute`.
* A large body that is not JSON, or not UTF-8, keeps the one error answer (422 naming ``body``).
* A model or plant over ``HILSTAB_MAX_STATES`` is a 413 naming the matrix, decided on the
  lengths of the decoded lists: tracemalloc shows the refusal allocates a fraction of what
  the same body costs once pydantic builds its floats.
* Against a live server, ``/healthz`` keeps answering while a ~30 MB JSON body is parsed.
"""

from __future__ import annotations

import json
import os
import sys
import threading
import time
import tracemalloc
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient

from app.api.body import THREAD_PARSE_BYTES, BodyRoute, parse_json_yielding
from app.api.routers import ROUTERS
from app.domains.errors import PayloadTooLargeError
from app.domains.size_limits import SizeLimits, size_limits
from app.domains.synthesis.schemas import PlantSynthesizeRequest
from tests.api.conftest import ClientFactory
from tests.live import free_port, running_server

REPO = Path(__file__).resolve().parents[2]
API = "/api/v1"
sqlite_only = pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)


def test_every_api_route_is_a_body_route() -> None:
    routes = [(router.prefix, route) for router in ROUTERS for route in router.routes]
    assert routes
    plain = [getattr(r, 'path', '?') for _, r in routes if not isinstance(r, BodyRoute)]
    assert plain == [], f"routers without route_class=BodyRoute: {plain}"


def test_yielding_parser_matches_json_loads() -> None:
    text = '{"a": [1, -2, 3.5, 1e-3, NaN, Infinity, -Infinity], "b": {"c": "\\u00e9", "d": null, "e": true}}'
    for raw in (text.encode("utf-8"), text.encode("utf-16"), text.encode("utf-32-le")):
        got, want = parse_json_yielding(raw), json.loads(raw)
        assert json.dumps(got, sort_keys=True) == json.dumps(want, sort_keys=True)
    for bad in (b'{"a": [1, 2', b'{"a": 01}', b"\xff\xfe\xfa" * 10):
        with pytest.raises(ValueError) as want_exc:
            json.loads(bad)
        with pytest.raises(type(want_exc.value)):
            parse_json_yielding(bad)


@sqlite_only
@pytest.mark.parametrize(("body", "detail"), [
    (b'{"name": "m", "A": [' + b"0.0, " * (THREAD_PARSE_BYTES // 5) + b"]", "not valid JSON"),
    (b'{"name": "\xff\xfe", "A": [' + b"0.0, " * (THREAD_PARSE_BYTES // 5) + b"0.0]}", "not valid UTF-8"),
], ids=["truncated", "not-utf8"])
def test_large_bad_body_is_422_naming_body(client: TestClient, row_counts: Any, body: bytes, detail: str) -> None:
    assert len(body) > THREAD_PARSE_BYTES  # parsed in the worker thread
    before = row_counts()
    r = client.post(f"{API}/models", content=body, headers={"content-type": "application/json"})
    assert r.status_code == 422, r.text
    assert r.json()["field"] == "body" and detail in r.json()["detail"], r.json()
    assert row_counts() == before


def _square_model_body(n: int) -> bytes:
    """An n-state model whose matrices are zeros (the int 0: ``json.loads`` shares one object)
    with an empty name, so validation fails after pydantic has built every float."""
    zeros = "[" + ", ".join(["0"] * n) + "]"
    a = "[" + ", ".join([zeros] * n) + "]"
    col = "[" + ", ".join(["[0]"] * n) + "]"
    return f'{{"name": "", "A": {a}, "B": {col}, "C": [{zeros}]}}'.encode()


def _peak_bytes(client: TestClient, body: bytes) -> tuple[int, httpx.Response]:
    tracemalloc.start()
    try:
        response = client.post(f"{API}/models", content=body, headers={"content-type": "application/json"})
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return peak, response


@sqlite_only
def test_model_over_max_states_is_refused_before_floats_are_built(make_client: ClientFactory) -> None:
    n = 1500
    body = _square_model_body(n)  # 6 MB, 2.25 million entries
    refused_peak, refused = _peak_bytes(make_client(MAX_STATES=1000), body)
    assert refused.status_code == 413, refused.text
    assert refused.json()["field"] == "A" and "1500" in refused.json()["detail"], refused.json()
    # the same body under a higher limit goes through validation (422: the empty name)
    validated_peak, validated = _peak_bytes(make_client(MAX_STATES=2000), body)
    assert validated.status_code == 422, validated.text
    floats = n * n * 24  # what pydantic's list[list[float]] costs on top of the decoded lists
    print(f"\ntracemalloc peak: refused {refused_peak / 1e6:.0f} MB, validated {validated_peak / 1e6:.0f} MB "
          f"(the floats alone {floats / 1e6:.0f} MB)")
    assert validated_peak - refused_peak > floats / 2, (refused_peak, validated_peak)


@sqlite_only
def test_wide_matrices_are_refused_on_their_columns(make_client: ClientFactory) -> None:
    client = make_client(MAX_STATES=10)
    row = [0.0] * 11
    r = client.post(f"{API}/models", json={"name": "m", "A": [[0.0]], "B": [[0.0]], "C": [row]})
    assert r.status_code == 413 and r.json()["field"] == "C", r.text
    r = client.post(f"{API}/models", json={"name": "m", "A": [[0.0]], "B": [[0.0]] * 11, "C": [[0.0]]})
    assert r.status_code == 413 and r.json()["field"] == "B", r.text


@pytest.mark.parametrize("key", ["A", "B1", "B2", "C1", "C2"])
def test_plant_over_max_states_is_413_naming_the_matrix(key: str) -> None:
    plant: dict[str, Any] = {k: [[0.0]] for k in ("A", "B1", "B2", "C1", "C2")}
    plant[key] = [[0.0]] * 11 if key in ("A", "B1", "B2") else [[0.0] * 11]
    body = {"method": "h2", "plant": plant}
    PlantSynthesizeRequest.model_validate(body)  # no limit outside a request
    with size_limits(SizeLimits(max_states=10)), pytest.raises(PayloadTooLargeError) as exc:
        PlantSynthesizeRequest.model_validate(body)
    assert exc.value.field == f"plant.{key}" and "11" in exc.value.detail
    with size_limits(SizeLimits(max_states=11)):
        PlantSynthesizeRequest.model_validate(body)


# --------------------------------------------------------------------------------------
# the event loop stays free while a large body parses (live server: real sockets, real loop)
# --------------------------------------------------------------------------------------


@pytest.fixture
def live_server(tmp_path: Path) -> Any:
    port = free_port()
    env = {**os.environ, "HILSTAB_DATABASE_URL": f"sqlite:///{tmp_path / 'hilstab.sqlite3'}",
           "HILSTAB_DATA_DIR": str(tmp_path), "HILSTAB_AUTO_UPGRADE": "true", "HILSTAB_SEED_ON_START": "false",
           "HILSTAB_AUTH_MODE": "none", "PYTHONPATH": str(REPO), "OPENBLAS_NUM_THREADS": "1"}
    argv = [sys.executable, "-m", "uvicorn", "--factory", "app.api.app:create_app", "--host", "127.0.0.1",
            "--port", str(port), "--log-level", "warning"]
    with running_server(argv, port, env, tmp_path / "server.log", cwd=REPO, timeout_s=60) as url:
        yield url


def _healthz_while_posting(url: str, body: bytes) -> tuple[list[float], dict[str, Any]]:
    """/healthz latencies (s) polled while ``body`` is posted to /models, and the POST's answer."""
    done = threading.Event()
    result: dict[str, Any] = {}

    def post() -> None:
        t0 = time.perf_counter()
        with httpx.Client(timeout=120) as c:
            r = c.post(f"{url}{API}/models", content=body, headers={"content-type": "application/json"})
        result.update(status=r.status_code, json=r.json(), seconds=time.perf_counter() - t0)
        done.set()

    latencies: list[float] = []
    with httpx.Client(timeout=30) as c:
        c.get(f"{url}/healthz")  # connection open and warm
        worker = threading.Thread(target=post)
        worker.start()
        while not done.is_set():
            t0 = time.perf_counter()
            assert c.get(f"{url}/healthz").status_code == 200
            latencies.append(time.perf_counter() - t0)
            time.sleep(0.01)
        worker.join()
    return latencies, result


def test_healthz_answers_while_a_large_body_parses(live_server: str) -> None:
    # 1000 x 2000 numbers (~38 MB): parsed in full, then a 413 on A's 2000 columns (HILSTAB_MAX_STATES=1000)
    row = "[" + ", ".join(["0.123456789012345"] * 2000) + "]"
    body = ('{"name": "big", "A": [' + ", ".join([row] * 1000) + '], "B": [[0.0]], "C": [[0.0]]}').encode()
    t0 = time.perf_counter()
    json.loads(body)
    parse_s = time.perf_counter() - t0  # what the server's event loop was held for before (json.loads on it)
    runs = []
    for _ in range(3):  # the best of three: a shared 2-core machine stalls any process now and then
        latencies, result = _healthz_while_posting(live_server, body)
        assert result["status"] == 413 and result["json"]["field"] == "A", result
        # ordering: /healthz kept answering while the body was in flight
        assert len(latencies) >= 5, (latencies, result)
        runs.append((max(latencies), sorted(latencies)[len(latencies) // 2], len(latencies), result["seconds"]))
        if max(latencies) < parse_s / 2:
            break
    worst, median, count, seconds = min(runs)
    print(f"\n{len(body) / 1e6:.0f} MB body (json.loads here: {parse_s:.2f} s) answered in {seconds:.2f} s; "
          f"{count} /healthz meanwhile, slowest {worst * 1000:.0f} ms, median {median * 1000:.0f} ms")
    # held for the whole parse, the slowest /healthz would take about parse_s
    assert worst < parse_s / 2, runs
