"""Durability under concurrency and ``kill -9``, on real server processes, SQLite and PostgreSQL (issue 15).

What was measured by hand before (32 concurrent writers with nothing lost or duplicated;
``kill -9`` under write load and during a large upload with no partial row), as a test.
For each backend one uvicorn process is started on a fresh database (``tests/live.py``),
then:

1. **32 concurrent writers** (released together by a barrier): named models and
   measurements, unnamed reduced models (server-chosen names), and four writers racing
   for the same two names, while a large CSV measurement (20 MB: 5 channels x 40,000
   points with std and coherence; ``HILSTAB_DURABILITY_POINTS=88000`` for 45 MB) uploads. Every answer is < 500; every 201 is stored
   exactly once under its name and id; each raced name is one 201 and 409s naming
   ``name``; nothing is stored that was not sent.
2. **SIGKILL under write load, mid-stream**: 8 writers run and a second large upload is
   streamed slowly; the server is killed when half of its body has been sent.
3. **SIGKILL under write load, after the body**: the same, killed when the body has been
   sent and 90 % of the first upload's processing time has passed (parsing or storing).

After each kill, before anything else touches the database: SQLite's ``PRAGMA
integrity_check`` is ``ok`` and ``foreign_key_check`` empty, and on both backends every
measurement has all its level rows. Then the server is restarted on the same database and
every stored object is read back through the API and compared with what was sent
(matrices and arrays bit-equal); the large measurements are decoded from their stored
blobs and compared point by point. Every acknowledged write survived, nothing is
duplicated, no row is partial, and the restarted server reads and writes.

Bounded: 35-55 s per backend on the shared 2-core machine (three server starts of about 6 s
each, the rest the writes, uploads and read-backs).
"""

from __future__ import annotations

import io
import os
import signal
import sqlite3
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url

from app.db.arrays import unpack
from tests.live import free_port, running_server

REPO = Path(__file__).resolve().parents[2]
WRITERS = 32
#: 5 channels x 40,000 points with std and coherence: a 20 MB CSV (HILSTAB_DURABILITY_POINTS=88000: the
#: issue's 45 MB, about 15 s longer per backend).
BIG_POINTS, BIG_CHANNELS = int(os.environ.get("HILSTAB_DURABILITY_POINTS", "40000")), 5
CHUNK = 256 * 1024
#: A 4-state model with modes at 10 and 2000 rad/s: reducing it (radius 700) keeps 2 states.
BASE = {"name": "base", "A": [[0, 1, 0, 0], [-100, -0.2, 0, 0], [0, 0, 0, 1], [0, 0, -4e6, -40]],
        "B": [[0], [1], [0], [1]], "C": [[1, 0, 1, 0]], "D": [[0]]}


@dataclass
class Ledger:
    """What the clients sent and what the server acknowledged (thread-safe)."""

    sent: dict[str, tuple[str, dict[str, Any]]] = field(default_factory=dict)  # name -> (kind, body)
    acked: dict[str, tuple[str, int]] = field(default_factory=dict)  # name -> (kind, id)
    statuses: Counter[int] = field(default_factory=Counter)
    refusals: list[str] = field(default_factory=list)
    lost: int = 0  # requests without an answer (the server was killed)
    checked: set[tuple[str, int]] = field(default_factory=set)  # (kind, id) read back and compared
    lock: threading.Lock = field(default_factory=threading.Lock)

    def answer(self, name: str, kind: str, r: httpx.Response) -> None:
        with self.lock:
            self.statuses[r.status_code] += 1
            if r.status_code == 201:
                body = r.json()
                oid, stored = (body["model"]["id"], body["model"]["name"]) if kind == "reduced" else (body["id"], name)
                assert stored not in self.acked, f"{stored!r} acknowledged twice"
                self.acked[stored] = ("model" if kind == "reduced" else kind, oid)
            elif r.status_code >= 400:
                self.refusals.append(f"{r.status_code} {kind} {name}: {r.text[:200]}")


def model_body(name: str, seed: int) -> dict[str, Any]:
    """A 2-state model whose matrices are random float64 (exact in JSON)."""
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(2, 2)) - 3 * np.eye(2)
    return {"name": name, "A": a.tolist(), "B": rng.normal(size=(2, 1)).tolist(),
            "C": rng.normal(size=(1, 2)).tolist(), "D": [[float(rng.normal())]]}


def measurement_body(name: str, seed: int) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    w = np.cumsum(rng.uniform(0.5, 1.5, 40)) + 1.0
    return {"name": name, "omega_rad_s": w.tolist(),
            "channels": [{"output": "y", "input": "u", "real": rng.normal(size=40).tolist(),
                          "imag": rng.normal(size=40).tolist()}]}


@dataclass(frozen=True)
class Big:
    """A large CSV measurement and the arrays it holds."""

    omega: np.ndarray
    response: np.ndarray  # (K, F) complex
    std: np.ndarray
    coherence: np.ndarray
    csv: bytes


@pytest.fixture(scope="module")
def big() -> Big:
    rng = np.random.default_rng(45)
    w = np.cumsum(rng.uniform(0.5, 1.5, BIG_POINTS)) + 1.0
    resp = rng.normal(size=(BIG_CHANNELS, BIG_POINTS)) + 1j * rng.normal(size=(BIG_CHANNELS, BIG_POINTS))
    std = rng.uniform(1e-3, 1e-1, resp.shape)
    coh = rng.uniform(0.5, 1.0, resp.shape)
    ws = [repr(x) for x in w.tolist()]
    out = io.StringIO()
    out.write("omega_rad_s,output,input,real,imag,std,coherence\n")
    for k in range(BIG_CHANNELS):
        mid = f",y{k},u,"
        out.writelines(f"{a}{mid}{b!r},{c!r},{d!r},{e!r}\n" for a, b, c, d, e in
                       zip(ws, resp[k].real.tolist(), resp[k].imag.tolist(), std[k].tolist(), coh[k].tolist(),
                           strict=True))
    return Big(w, resp, std, coh, out.getvalue().encode())


@contextmanager
def serve(database_url: str, data_dir: Path, tag: str) -> Iterator[tuple[str, Callable[[], None]]]:
    """A uvicorn process on ``database_url``: its URL and a function that SIGKILLs it."""
    port = free_port()
    pidfile = data_dir / f"{tag}.pid"
    env = {**os.environ, "HILSTAB_DATABASE_URL": database_url, "HILSTAB_DATA_DIR": str(data_dir),
           "HILSTAB_AUTO_UPGRADE": "true", "HILSTAB_SEED_ON_START": "false", "HILSTAB_AUTH_MODE": "none",
           "HILSTAB_MAX_HEAVY_REQUESTS": str(WRITERS), "PYTHONPATH": str(REPO), "OPENBLAS_NUM_THREADS": "1"}
    # the shell writes its pid and becomes uvicorn (exec): the pid is the server's
    argv = ["/bin/sh", "-c", f'echo $$ > "{pidfile}"; exec "$0" "$@"', sys.executable, "-m", "uvicorn",
            "--factory", "app.api.app:create_app", "--host", "127.0.0.1", "--port", str(port),
            "--log-level", "warning"]
    with running_server(argv, port, env, data_dir / f"{tag}.log", cwd=REPO, timeout_s=90) as url:

        def kill() -> None:
            os.kill(int(pidfile.read_text()), signal.SIGKILL)

        yield url, kill


def _post(http: httpx.Client, ledger: Ledger, kind: str, name: str, body: dict[str, Any], path: str) -> bool:
    """One write, recorded; False when the server did not answer (killed)."""
    with ledger.lock:
        ledger.sent.setdefault(name, (kind, body))
    try:
        r = http.post(path, json=body)
    except httpx.TransportError:
        with ledger.lock:
            ledger.lost += 1
        return False
    ledger.answer(name, kind, r)
    return True


def _multipart(name: str, csv: bytes) -> tuple[bytes, bytes, str]:
    boundary = "hilstab-durability-boundary"
    head = (f'--{boundary}\r\nContent-Disposition: form-data; name="name"\r\n\r\n{name}\r\n'
            f'--{boundary}\r\nContent-Disposition: form-data; name="file"; filename="big.csv"\r\n'
            "Content-Type: text/csv\r\n\r\n").encode()
    return head, f"\r\n--{boundary}--\r\n".encode(), f"multipart/form-data; boundary={boundary}"


class Upload(threading.Thread):
    """The large CSV upload, streamed in chunks (``pause`` s between them): events when half and all are sent."""

    def __init__(self, url: str, ledger: Ledger, name: str, big: Big, pause: float) -> None:
        super().__init__(daemon=True)
        self.url, self.ledger, self.name, self.big, self.pause = url, ledger, name, big, pause
        self.half_sent, self.all_sent = threading.Event(), threading.Event()
        self.status: int | None = None
        self.processing_s: float | None = None  # body sent -> answer

    def _chunks(self) -> Iterator[bytes]:
        head, tail, _ = _multipart(self.name, self.big.csv)
        body = head + self.big.csv + tail
        for i in range(0, len(body), CHUNK):
            if i >= len(body) // 2:
                self.half_sent.set()
            yield body[i:i + CHUNK]
            if self.pause:
                time.sleep(self.pause)
        self.all_sent.set()
        self.sent_at = time.monotonic()

    def run(self) -> None:
        with self.ledger.lock:
            self.ledger.sent[self.name] = ("big", {})
        _, _, ctype = _multipart(self.name, b"")
        try:
            with httpx.Client(base_url=self.url, timeout=120) as http:
                r = http.post("/api/v1/measurements", content=self._chunks(), headers={"content-type": ctype})
        except httpx.TransportError:
            with self.ledger.lock:
                self.ledger.lost += 1
            return
        self.status = r.status_code
        self.processing_s = time.monotonic() - self.sent_at
        self.ledger.answer(self.name, "measurement", r)


def write_load(url: str, ledger: Ledger, prefix: str, stop: threading.Event, writers: int = 8) -> list[threading.Thread]:
    """``writers`` threads writing models and measurements with unique names until ``stop`` or the server dies."""

    def work(w: int) -> None:
        with httpx.Client(base_url=url, timeout=60) as http:
            i = 0
            while not stop.is_set():
                name = f"{prefix}-{w}-{i}"
                seed = hash((prefix, w, i)) % 2**32
                ok = (_post(http, ledger, "model", name, model_body(name, seed), "/api/v1/models") if i % 3
                      else _post(http, ledger, "measurement", name, measurement_body(name, seed), "/api/v1/measurements"))
                if not ok:
                    return
                i += 1

    threads = [threading.Thread(target=work, args=(w,), daemon=True) for w in range(writers)]
    for t in threads:
        t.start()
    return threads


def concurrent_writers(url: str, ledger: Ledger, base_id: int) -> None:
    """32 writers released together: named, unnamed (reduce) and same-name racers."""
    barrier = threading.Barrier(WRITERS)

    def work(w: int) -> None:
        with httpx.Client(base_url=url, timeout=120) as http:
            barrier.wait(timeout=30)
            if w < 24:
                for i in range(3):
                    name = f"c-{w}-{i}"
                    _post(http, ledger, "model", name, model_body(name, 1000 * w + i), "/api/v1/models")
                name = f"cm-{w}"
                _post(http, ledger, "measurement", name, measurement_body(name, w), "/api/v1/measurements")
            elif w < 28:
                for i in range(2):
                    _post(http, ledger, "reduced", f"unnamed-{w}-{i}", {"radius_rad_s": 700.0},
                          f"/api/v1/models/{base_id}/reduce")
            else:
                for name in ("raced-a", "raced-b"):
                    _post(http, ledger, "model", name, model_body(name, 7), "/api/v1/models")

    with ThreadPoolExecutor(WRITERS) as pool:
        for f in [pool.submit(work, w) for w in range(WRITERS)]:
            f.result(timeout=120)


def check_database(database_url: str) -> None:
    """Straight after a kill: the file is sound (SQLite) and no measurement lacks a level row (both)."""
    url = make_url(database_url)
    if url.get_backend_name() == "sqlite":
        con = sqlite3.connect(str(url.database))
        try:
            assert con.execute("PRAGMA integrity_check").fetchall() == [("ok",)]
            assert con.execute("PRAGMA foreign_key_check").fetchall() == []
        finally:
            con.close()
    eng = create_engine(database_url)
    try:
        with eng.connect() as conn:
            partial = conn.execute(text(
                "SELECT m.id FROM measurements m WHERE m.n_levels <> "
                "(SELECT COUNT(*) FROM measurement_sets s WHERE s.measurement_id = m.id)")).all()
            assert partial == [], f"measurements missing level rows: {partial}"
    finally:
        eng.dispose()


def check_big_blobs(database_url: str, mid: int, big: Big) -> None:
    """The stored large measurement, decoded from its blobs, equals what was uploaded point by point."""
    eng = create_engine(database_url)
    try:
        with eng.connect() as conn:
            rows = conn.execute(text("SELECT channels, points, omega_rad_s, response, std, coherence FROM "
                                     "measurement_sets WHERE measurement_id = :m"), {"m": mid}).all()
    finally:
        eng.dispose()
    assert len(rows) == 1
    channels, points, omega, response, std, coh = rows[0]
    k, f = BIG_CHANNELS, BIG_POINTS
    assert points == f and len(channels if isinstance(channels, list) else __import__("json").loads(channels)) == k
    assert np.array_equal(unpack(omega, (f,)), big.omega)
    assert np.array_equal(unpack(response, (k, f), "c16"), big.response)
    assert np.array_equal(unpack(std, (k, f)), big.std) and np.array_equal(unpack(coh, (k, f)), big.coherence)


def _list_all(http: httpx.Client, path: str) -> list[dict[str, Any]]:
    items: list[dict[str, Any]] = []
    while True:
        page = http.get(path, params={"limit": 500, "offset": len(items)})
        assert page.status_code == 200, page.text
        items += page.json()["items"]
        if len(items) >= page.json()["total"]:
            return items


def _check_one(http: httpx.Client, ledger: Ledger, kind: str, item: dict[str, Any], base_id: int) -> None:
    """One stored object: loadable, and equal to what was sent."""
    r = http.get(f"/api/v1/{kind}s/{item['id']}")
    assert r.status_code == 200, r.text
    got = r.json()
    sent_kind, body = ledger.sent.get(item["name"], ("reduced", {}))
    if kind == "model" and sent_kind == "reduced":
        assert got["parent_id"] == base_id and got["n_states"] == 2 and np.isfinite(np.array(got["A"])).all()
    elif kind == "model":
        assert sent_kind == "model" and all(got[k] == body[k] for k in "ABCD"), item["name"]
    elif sent_kind == "measurement":
        (ch,) = got["channels"]
        assert got["omega_rad_s"] == body["omega_rad_s"], item["name"]
        assert ch["real"] == body["channels"][0]["real"] and ch["imag"] == body["channels"][0]["imag"], item["name"]
    else:
        assert sent_kind == "big" and got["points"] == BIG_POINTS


def check_stored(url: str, ledger: Ledger, database_url: str, big: Big, base_id: int,
                 everything: bool = False) -> dict[str, int]:
    """Every acknowledged write stored once under its name and id, nothing unsent stored, every row complete.

    The objects not read back before are read and compared (all of them with ``everything``).
    """
    with httpx.Client(base_url=url, timeout=60) as http:
        stored = {"model": _list_all(http, "/api/v1/models"), "measurement": _list_all(http, "/api/v1/measurements")}
        for kind, items in stored.items():
            names = [i["name"] for i in items]
            assert len(names) == len(set(names)) and len({i["id"] for i in items}) == len(items), kind
        by_name = {(kind, i["name"]): i for kind, items in stored.items() for i in items}
        for name, (kind, oid) in ledger.acked.items():
            assert (kind, name) in by_name, f"acknowledged {kind} {name!r} (id {oid}) was lost"
            assert by_name[(kind, name)]["id"] == oid
        for (kind, name), item in by_name.items():
            if name == "base":
                continue
            reduced = kind == "model" and item.get("source") == "reduced" and item.get("parent_id") == base_id
            assert name in ledger.sent or reduced, f"stored {kind} {name!r} was never sent"
        todo = [(kind, item) for (kind, name), item in by_name.items()
                if name != "base" and (everything or (kind, item["id"]) not in ledger.checked)]
        with ThreadPoolExecutor(4) as pool:
            for c in [pool.submit(_check_one, http, ledger, kind, item, base_id) for kind, item in todo]:
                c.result(timeout=60)
    for kind, item in todo:
        if kind == "measurement" and ledger.sent.get(item["name"], ("",))[0] == "big":
            check_big_blobs(database_url, item["id"], big)
        ledger.checked.add((kind, item["id"]))
    return {kind: len(items) for kind, items in stored.items()}


def kill_under_load(url: str, kill: Callable[[], None], ledger: Ledger, big: Big, tag: str,
                    after_body_s: float | None) -> Upload:
    """Writers and a slowly streamed large upload; SIGKILL at half the body (None) or ``after_body_s`` after it."""
    stop = threading.Event()
    threads = write_load(url, ledger, tag, stop)
    upload = Upload(url, ledger, f"big-{tag}", big, pause=0.01 if after_body_s is None else 0.0)
    time.sleep(0.5)  # the writers are writing
    upload.start()
    if after_body_s is None:
        assert upload.half_sent.wait(60), "the upload did not get half way"
    else:
        assert upload.all_sent.wait(60), "the upload body was not sent"
        time.sleep(after_body_s)
    kill()
    stop.set()
    for t in (*threads, upload):
        t.join(timeout=60)
        assert not t.is_alive()
    return upload


def test_concurrent_writers_and_kill_9_lose_or_break_nothing(database_url: str, tmp_path: Path, big: Big) -> None:
    ledger = Ledger()
    with serve(database_url, tmp_path, "start-1") as (url, kill):
        with httpx.Client(base_url=url, timeout=60) as http:
            r = http.post("/api/v1/models", json=BASE)
            assert r.status_code == 201, r.text
            base_id = r.json()["id"]
        first = Upload(url, ledger, "big-complete", big, pause=0.0)
        first.start()
        concurrent_writers(url, ledger, base_id)
        first.join(timeout=120)
        assert first.status == 201 and first.processing_s is not None, ledger.refusals[-3:]
        assert max(ledger.statuses) < 500 and ledger.lost == 0, ledger.statuses
        raced = [n for n in ("raced-a", "raced-b") if n in ledger.acked]
        assert raced == ["raced-a", "raced-b"] and ledger.statuses[409] == 2 * 3, ledger.statuses
        odd = [x for x in ledger.refusals if not (x.startswith("409 model raced-") and '"field":"name"' in x)]
        assert odd == [], odd
        assert len(ledger.acked) == 24 * 4 + 4 * 2 + 2 + 1, len(ledger.acked)
        counts = check_stored(url, ledger, database_url, big, base_id)
        assert counts == {"model": 1 + 24 * 3 + 8 + 2, "measurement": 24 + 1}, counts
        mid_stream = kill_under_load(url, kill, ledger, big, "k1", after_body_s=None)
    assert mid_stream.status is None  # killed before it could answer
    check_database(database_url)
    with serve(database_url, tmp_path, "start-2") as (url, kill):
        counts = check_stored(url, ledger, database_url, big, base_id)
        assert ("measurement", "big-k1") not in [(k, n) for n, (k, _) in ledger.acked.items()]
        with httpx.Client(base_url=url, timeout=60) as http:
            assert http.get("/api/v1/measurements", params={"name": "big-k1"}).json()["total"] == 0  # half a body
        kill_under_load(url, kill, ledger, big, "k2", after_body_s=0.9 * first.processing_s)
    check_database(database_url)
    with serve(database_url, tmp_path, "start-3") as (url, _):
        after = check_stored(url, ledger, database_url, big, base_id, everything=True)
        assert after["model"] > counts["model"]  # the load wrote between the kills
        with httpx.Client(base_url=url, timeout=60) as http:  # it serves again: a write and a read
            stored_k2 = "big-k2" in {m["name"] for m in _list_all(http, "/api/v1/measurements")}
            stored_now = sum(len(_list_all(http, f"/api/v1/{k}s")) for k in ("model", "measurement"))
            unanswered = stored_now - len(ledger.acked) - 1  # stored, but the kill cut the answer (base: the 1)
            r = http.post("/api/v1/models", json=model_body("after-the-kills", 3))
            assert r.status_code == 201
            assert http.get(f"/api/v1/models/{r.json()['id']}").json()["A"] == model_body("after-the-kills", 3)["A"]
    assert max(ledger.statuses) < 500, ledger.statuses
    print(f"\n{make_url(database_url).get_backend_name()}: {sum(ledger.statuses.values())} answers "
          f"{dict(ledger.statuses)}, {ledger.lost} cut by the kills, stored {after}; large upload "
          f"{len(big.csv) / 1e6:.1f} MB processed in {first.processing_s:.1f} s; killed after its body: "
          f"{'stored whole' if stored_k2 else 'not stored'}; {unanswered} stored whose answer the kill cut")
