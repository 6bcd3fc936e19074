"""/api/v1/measurements on SQLite and PostgreSQL: CSV and JSON uploads, every bad input, round trips."""

from __future__ import annotations

import json
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.domains.measurements import service as meas_service

SUMMARY_KEYS = {"id", "name", "outputs", "inputs", "points", "omega_min_rad_s", "omega_max_rad_s"}


def csv_text(rows: list[str], header: str = "omega_rad_s,output,input,real,imag") -> str:
    return header + "\n" + "\n".join(rows) + "\n"


def two_channel_csv(points: int = 5, extra: str = "") -> str:
    rows = []
    for out in ("y_a", "y_t"):
        for k in range(points):
            w = 10.0 * (k + 1)
            rows.append(f"{w},{out},w,{1.0 / w},{-0.5 / w}{extra}")
    return csv_text(rows, "omega_rad_s,output,input,real,imag" + (",coherence" if extra else ""))


def upload(client: TestClient, text: str, name: str = "meas", **data: str) -> Any:
    return client.post("/api/v1/measurements", files={"file": ("m.csv", text.encode(), "text/csv")},
                       data={"name": name, **data})


def test_csv_upload_returns_the_contract_summary(client: TestClient) -> None:
    r = upload(client, two_channel_csv(), units=json.dumps({"length": "mm"}))
    assert r.status_code == 201, r.text
    body = r.json()
    assert SUMMARY_KEYS <= set(body)
    assert body["outputs"] == ["y_a", "y_t"] and body["inputs"] == ["w"]
    assert body["points"] == 5 and body["omega_min_rad_s"] == 10.0 and body["omega_max_rad_s"] == 50.0
    assert body["units"]["length"] == "mm"
    assert r.headers["location"] == f"/api/v1/measurements/{body['id']}"


def test_get_returns_the_frequency_response_channel_shape(client: TestClient) -> None:
    mid = upload(client, two_channel_csv(extra=",0.9")).json()["id"]
    r = client.get(f"/api/v1/measurements/{mid}")
    assert r.status_code == 200
    body = r.json()
    assert body["omega_rad_s"] == [10.0, 20.0, 30.0, 40.0, 50.0]
    ch = body["channels"][1]
    assert ch["output"] == "y_t" and ch["input"] == "w"
    w = np.array(body["omega_rad_s"])
    np.testing.assert_allclose(ch["real"], 1.0 / w, rtol=1e-15)
    np.testing.assert_allclose(ch["magnitude"], np.abs((1 - 0.5j) / w), rtol=1e-14)
    np.testing.assert_allclose(ch["phase_deg"], np.degrees(np.arctan2(-0.5, 1.0)), rtol=1e-12)
    assert ch["coherence"] == [0.9] * 5 and ch["std"] is None
    assert body["levels"] is None


def test_magnitude_phase_columns(client: TestClient) -> None:
    text = csv_text(["1,y,u,2.0,90", "2,y,u,1.0,-180"], "omega_rad_s,output,input,magnitude,phase_deg")
    mid = upload(client, text).json()["id"]
    ch = client.get(f"/api/v1/measurements/{mid}").json()["channels"][0]
    # magnitude * cos/sin(phase in rad): pi/180 rounded leaves e.g. sin(pi) = 1.2e-16 per unit
    # magnitude (mag <= 2 here, a few ulp): 1e-15
    np.testing.assert_allclose(ch["real"], [0.0, -1.0], atol=1e-15)
    np.testing.assert_allclose(ch["imag"], [2.0, 0.0], atol=1e-15)


def test_json_body_and_excitation_levels(client: TestClient) -> None:
    body = {
        "name": "levels", "units": {"length": "mm"},
        "levels": [
            {"excitation_level": 2.0, "omega_rad_s": [1.0, 2.0],
             "channels": [{"output": "y_t", "input": "w", "real": [0.2, 0.1], "imag": [0.0, -0.1]}]},
            {"excitation_level": 1.0, "omega_rad_s": [1.0, 2.0, 3.0],
             "channels": [{"output": "y_t", "input": "w", "real": [0.3, 0.2, 0.1], "imag": [0.0, 0.0, 0.0],
                           "std": [0.01, 0.01, 0.02]}]},
        ],
    }
    r = client.post("/api/v1/measurements", json=body)
    assert r.status_code == 201, r.text
    assert r.json()["n_levels"] == 2 and r.json()["excitation_levels"] == [1.0, 2.0]
    got = client.get(f"/api/v1/measurements/{r.json()['id']}").json()
    assert [lvl["excitation_level"] for lvl in got["levels"]] == [1.0, 2.0]
    assert got["omega_rad_s"] == [1.0, 2.0, 3.0]  # the first (lowest) level at the top
    assert got["levels"][0]["channels"][0]["std"] == [0.01, 0.01, 0.02]


def test_csv_excitation_level_column(client: TestClient) -> None:
    rows = [f"{w},y_t,w,{1 / w},0,{lvl}" for lvl in (0.5, 1.5) for w in (1.0, 2.0)]
    r = upload(client, csv_text(rows, "omega_rad_s,output,input,real,imag,excitation_level"))
    assert r.status_code == 201, r.text
    assert r.json()["excitation_levels"] == [0.5, 1.5]


def test_large_measurement_round_trips_bit_exactly(client: TestClient) -> None:
    rng = np.random.default_rng(5)
    w = np.cumsum(rng.uniform(0.01, 1.0, 4000)) + 1e-3
    g = rng.standard_normal((4, w.size)) + 1j * rng.standard_normal((4, w.size))
    g[0, 0] = complex(-0.0, 5e-324)
    std = rng.uniform(1e-6, 1e-2, (4, w.size))
    chans = [("y_a", "u"), ("y_a", "w"), ("y_t", "u"), ("y_t", "w")]
    body = {"name": "big", "omega_rad_s": w.tolist(), "channels": [
        {"output": o, "input": i, "real": g[k].real.tolist(), "imag": g[k].imag.tolist(), "std": std[k].tolist()}
        for k, (o, i) in enumerate(chans)]}
    r = client.post("/api/v1/measurements", json=body)
    assert r.status_code == 201, r.text[:300]
    got = client.get(f"/api/v1/measurements/{r.json()['id']}").json()
    assert np.array(got["omega_rad_s"]).tobytes() == w.tobytes()
    for k, ch in enumerate(got["channels"]):
        assert np.array(ch["real"]).tobytes() == g[k].real.tobytes()
        assert np.array(ch["imag"]).tobytes() == g[k].imag.tobytes()
        assert np.array(ch["std"]).tobytes() == std[k].tobytes()
    with client.app.state.sessionmaker() as session:
        (fd,) = meas_service.load_frequency_data(session, r.json()["id"])
    assert fd.response.tobytes() == g.tobytes() and fd.channels == tuple(chans)


def test_list_filter_and_delete(client: TestClient, row_counts) -> None:
    for k in range(3):
        assert upload(client, two_channel_csv(), name=f"run-{k}").status_code == 201
    page = client.get("/api/v1/measurements", params={"limit": 2}).json()
    assert page["total"] == 3 and [m["name"] for m in page["items"]] == ["run-0", "run-1"]
    assert client.get("/api/v1/measurements", params={"name_contains": "RUN-2"}).json()["total"] == 1
    mid = page["items"][0]["id"]
    assert client.delete(f"/api/v1/measurements/{mid}").status_code == 204
    assert client.get(f"/api/v1/measurements/{mid}").status_code == 404
    counts = row_counts()
    assert counts["measurements"] == 2 and counts["measurement_sets"] == 2


def test_delete_with_identified_model_is_409(client: TestClient, row_counts) -> None:
    mid = upload(client, two_channel_csv()).json()["id"]
    from app.domains.models.service import store_model
    from app.engine.core.statespace import StateSpace

    with client.app.state.sessionmaker.begin() as session:
        store_model(session, StateSpace.from_arrays([[-1.0]], [[1.0]], [[1.0]]), "identified",
                    source="identified", measurement_id=mid)
    before = row_counts()
    r = client.delete(f"/api/v1/measurements/{mid}")
    assert r.status_code == 409 and r.json()["error"] == "Conflict"
    assert row_counts() == before


def test_unknown_measurement_is_404(client: TestClient) -> None:
    assert client.get("/api/v1/measurements/77").status_code == 404
    assert client.delete("/api/v1/measurements/77").json()["error"] == "NotFound"


def test_duplicate_name_is_409(client: TestClient, row_counts) -> None:
    assert upload(client, two_channel_csv(), name="same").status_code == 201
    before = row_counts()
    r = upload(client, two_channel_csv(), name="same")
    assert r.status_code == 409 and r.json()["field"] == "name"
    assert row_counts() == before


BAD_CSV: list[tuple[str, str, str]] = [
    # (case, csv text, field prefix)
    ("missing imag column", "omega_rad_s,output,input,real\n1,y,u,0.1\n", "file"),
    ("missing output column", "omega_rad_s,input,real,imag\n1,u,0.1,0\n", "file"),
    ("no value columns", "omega_rad_s,output,input\n1,y,u\n", "file"),
    ("text in real", csv_text(["1,y,u,0.1,0", "2,y,u,abc,0"]), "real"),
    ("text in omega", csv_text(["one,y,u,0.1,0"]), "omega_rad_s"),
    ("nan value", csv_text(["1,y,u,nan,0"]), "real"),
    ("infinite value", csv_text(["1,y,u,inf,0"]), "real"),
    ("non-increasing grid", csv_text(["1,y,u,0.1,0", "3,y,u,0.1,0", "2,y,u,0.1,0"]), "omega_rad_s"),
    ("duplicated frequency", csv_text(["1,y,u,0.1,0", "1,y,u,0.2,0"]), "omega_rad_s"),
    ("channels on different grids", csv_text(["1,y,u,0.1,0", "2,y,u,0.1,0", "1,z,u,0.1,0", "3,z,u,0.1,0"]),
     "omega_rad_s"),
    ("zero frequency", csv_text(["0,y,u,0.1,0", "1,y,u,0.1,0"]), "omega_rad_s"),
    ("negative frequency", csv_text(["-1,y,u,0.1,0", "1,y,u,0.1,0"]), "omega_rad_s"),
    ("header only", "omega_rad_s,output,input,real,imag\n", "file"),
    ("empty file", "", "file"),
    ("short row", csv_text(["1,y,u,0.1"]), "file"),
    ("empty channel name", csv_text(["1,,u,0.1,0"]), "output"),
    ("coherence above one", csv_text(["1,y,u,0.1,0,1.5"], "omega_rad_s,output,input,real,imag,coherence"),
     "coherence"),
    ("negative std", csv_text(["1,y,u,0.1,0,-1"], "omega_rad_s,output,input,real,imag,std"), "std"),
    ("std on some rows only", csv_text(["1,y,u,0.1,0,0.1", "2,y,u,0.1,0,"], "omega_rad_s,output,input,real,imag,std"),
     "std"),
    ("negative magnitude", csv_text(["1,y,u,-1,0"], "omega_rad_s,output,input,magnitude,phase_deg"), "magnitude"),
    ("duplicate header", "omega_rad_s,output,input,real,imag,real\n1,y,u,0.1,0,0.1\n", "file"),
    ("NUL in a channel name", csv_text(["1,y\x00,u,0.1,0"]), "file"),
]


@pytest.mark.parametrize("case,text,field", BAD_CSV, ids=[c[0] for c in BAD_CSV])
def test_bad_csv_is_422_and_writes_nothing(client: TestClient, row_counts, case: str, text: str, field: str) -> None:
    before = row_counts()
    r = upload(client, text)
    assert r.status_code == 422, r.text
    got = r.json()
    assert set(got) == {"error", "detail", "field"} and got["detail"]
    assert got["field"] is not None and got["field"].startswith(field), got
    assert row_counts() == before


BAD_UPLOADS: list[tuple[str, dict[str, Any], int, str]] = [
    ("unknown length unit", {"units": '{"length": "furlong"}'}, 422, "units.length"),
    ("units not JSON", {"units": "mm"}, 422, "units"),
    ("blank name", {"name": "  "}, 422, "name"),
    ("rig id not a number", {"rig_id": "x"}, 422, "rig_id"),
    ("unknown rig", {"rig_id": "42"}, 404, "id"),
]


@pytest.mark.parametrize("case,data,status,field", BAD_UPLOADS, ids=[c[0] for c in BAD_UPLOADS])
def test_bad_upload_fields(client: TestClient, row_counts, case: str, data: dict[str, Any], status: int,
                           field: str) -> None:
    before = row_counts()
    form = {"name": "m", **data}
    r = client.post("/api/v1/measurements", files={"file": ("m.csv", two_channel_csv().encode(), "text/csv")},
                    data=form)
    assert r.status_code == status, r.text
    assert r.json()["field"].startswith(field), r.json()
    assert row_counts() == before


def test_upload_without_file_or_binary_file(client: TestClient, row_counts) -> None:
    before = row_counts()
    r = client.post("/api/v1/measurements", data={"name": "m"}, files={"other": ("x", b"1", "text/plain")})
    assert r.status_code == 422 and r.json()["field"] == "file"
    r = client.post("/api/v1/measurements", data={"name": "m"}, files={"file": ("x.csv", b"\xff\xfe\x00bad", "text/csv")})
    assert r.status_code == 422 and r.json()["field"] == "file"
    r = client.post("/api/v1/measurements", content=b"omega_rad_s", headers={"content-type": "text/csv"})
    assert r.status_code == 415 and r.json()["error"] == "UnsupportedMediaType"
    assert row_counts() == before


GOOD_JSON = {"name": "j", "omega_rad_s": [1.0, 2.0], "channels": [
    {"output": "y_t", "input": "w", "real": [0.1, 0.2], "imag": [0.0, 0.1]}]}

BAD_JSON: list[tuple[str, dict[str, Any], str]] = [
    ("duplicate channel", {"channels": GOOD_JSON["channels"] * 2}, "channels"),
    ("length mismatch", {"channels": [{"output": "y", "input": "u", "real": [0.1], "imag": [0.0]}]}, "channels[0]"),
    ("no values", {"channels": [{"output": "y", "input": "u"}]}, "channels[0]"),
    ("text in values", {"channels": [{"output": "y", "input": "u", "real": ["a", 1], "imag": [0, 0]}]},
     "channels[0].real[0]"),
    ("decreasing grid", {"omega_rad_s": [2.0, 1.0]}, "omega_rad_s"),
    ("zero frequency", {"omega_rad_s": [0.0, 1.0]}, "omega_rad_s"),
    ("missing grid", {"omega_rad_s": None}, "omega_rad_s"),
    ("empty channels", {"channels": []}, "channels"),
    ("unknown units", {"units": {"force": "lbf"}}, "units.force"),
    ("unknown field", {"colour": "red"}, "colour"),
    ("NUL in a channel name", {"channels": [{"output": "y\u0000", "input": "u", "real": [1.0, 2.0],
                                             "imag": [0.0, 0.0]}]}, "channels[0].output"),
    ("levels and grid", {"levels": [{"excitation_level": 1.0, "omega_rad_s": [1.0],
                                     "channels": [{"output": "y", "input": "u", "real": [1.0], "imag": [0.0]}]}]},
     "levels"),
]


@pytest.mark.parametrize("case,changes,field", BAD_JSON, ids=[c[0] for c in BAD_JSON])
def test_bad_json_measurement_is_422_and_writes_nothing(client: TestClient, row_counts, case: str,
                                                       changes: dict[str, Any], field: str) -> None:
    body = {**GOOD_JSON, **changes}
    body = {k: v for k, v in body.items() if v is not None}
    before = row_counts()
    r = client.post("/api/v1/measurements", json=body)
    assert r.status_code == 422, r.text
    assert r.json()["field"] is not None and r.json()["field"].startswith(field), r.json()
    assert row_counts() == before


def test_non_finite_json_values_are_422(client: TestClient, row_counts) -> None:
    raw = b'{"name": "nf", "omega_rad_s": [1.0, 2.0], "channels": [{"output": "y", "input": "u", ' \
          b'"real": [NaN, 1.0], "imag": [0.0, 0.0]}]}'
    before = row_counts()
    r = client.post("/api/v1/measurements", content=raw, headers={"content-type": "application/json"})
    assert r.status_code == 422 and r.json()["error"] == "NonFiniteValue"
    assert row_counts() == before
    r = client.post("/api/v1/measurements", content=b"{bad", headers={"content-type": "application/json"})
    assert r.status_code == 422 and r.json()["field"] == "body"


def test_limits_give_413(make_client, row_counts) -> None:
    c = make_client(MAX_FREQUENCY_POINTS=4)
    before = row_counts()
    r = upload(c, two_channel_csv(points=5))
    assert r.status_code == 413 and r.json()["error"] == "PayloadTooLarge"
    r = c.post("/api/v1/measurements", json={**GOOD_JSON, "omega_rad_s": [1.0, 2.0, 3.0, 4.0, 5.0]})
    assert r.status_code == 413
    c2 = make_client(MAX_UPLOAD_BYTES=1024)
    r = upload(c2, two_channel_csv(points=100))
    assert r.status_code == 413 and r.json()["field"] == "body"
    assert row_counts() == before
