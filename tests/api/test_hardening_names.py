"""Server-chosen names under concurrency (issue 15): 16 identical unnamed identify calls at once.

Before: several answered 409 with ``"field": null`` (two transactions chose the same free
name, the second insert hit the unique constraint). Now the name is allocated atomically.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

from tests.api.conftest import ClientFactory
from tests.api.test_identification import upload


def test_sixteen_concurrent_unnamed_identify_calls_get_sixteen_names(make_client: ClientFactory) -> None:
    client = make_client(MAX_HEAVY_REQUESTS=16)
    mid = upload(client, points=120)

    def identify(k: int) -> tuple[int, str]:
        # the same request (the answer is not cached: identification stores a new model each time)
        r = client.post(f"/api/v1/measurements/{mid}/identify", json={"order": 4})
        return r.status_code, r.text

    with ThreadPoolExecutor(16) as pool:
        answers = list(pool.map(identify, range(16)))
    assert [s for s, _ in answers] == [201] * 16, [t for s, t in answers if s != 201][:2]
    names = [m["name"] for m in client.get("/api/v1/models", params={"limit": 100}).json()["items"]]
    assert len(names) == 16 and len(set(names)) == 16
    base = "rig FRF identified order 4"
    assert set(names) == {base} | {f"{base} ({k})" for k in range(2, 17)}
