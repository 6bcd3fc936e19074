"""Files in and out over HTTP, on SQLite and PostgreSQL: UFF 58 / .mat / wide-CSV uploads (and their
refusals, which store nothing), model and measurement exports, controller discretisation."""

from __future__ import annotations

import io
import json
import runpy
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pyuff
import scipy.io
from fastapi.testclient import TestClient

from app.db.arrays import pack
from app.db.tables import Controller
from app.engine.core.frequency import frequency_response
from app.engine.io.uff import _write
from tests.helpers import lightly_damped

SYS = lightly_damped(2, seed=3, omega_range_rad_s=(200.0, 900.0))
F_HZ = np.linspace(5.0, 250.0, 120)
W = 2 * np.pi * F_HZ


def _uff(**over: object) -> bytes:
    g = frequency_response(SYS, W, outputs=["y_t"], inputs=["w"])[0, 0] * (1j * W) ** 2 * 1e-3  # m/s^2 per N
    kw = dict(func_type=4, rsp_node=2, rsp_dir=1, ref_node=12, ref_dir=1, data=g, x=F_HZ, binary=1,
              ordinate_spec_data_type=12, orddenom_spec_data_type=13, abscissa_spec_data_type=18,
              ordinate_axis_units_lab="m/s^2", orddenom_axis_units_lab="N", abscissa_axis_units_lab="Hz")
    kw.update(over)
    coh = pyuff.prepare_58(func_type=6, rsp_node=2, rsp_dir=1, ref_node=12, ref_dir=1, data=np.full(F_HZ.size, 0.97),
                           x=F_HZ, binary=1, abscissa_spec_data_type=18, ordinate_spec_data_type=0,
                           orddenom_spec_data_type=0)
    return _write([pyuff.prepare_58(**kw), coh])


def _upload(client: TestClient, content: bytes, filename: str, name: str = "modal-test", **data: str):
    return client.post("/api/v1/measurements", files={"file": (filename, content, "application/octet-stream")},
                       data={"name": name, **data})


def test_uff58_upload_converts_accelerance_and_maps_channels(client: TestClient) -> None:
    r = _upload(client, _uff(), "test.unv", units=json.dumps({"length": "mm"}),
                channel_map=json.dumps({"12:+1": "w", "2:+1": "y_t"}))
    assert r.status_code == 201, r.text
    body = r.json()
    assert body["outputs"] == ["y_t"] and body["inputs"] == ["w"] and body["units"]["length"] == "mm"
    got = client.get(f"/api/v1/measurements/{body['id']}").json()
    ch = got["channels"][0]
    want = frequency_response(SYS, np.array(got["omega_rad_s"]), outputs=["y_t"], inputs=["w"])[0, 0]
    np.testing.assert_allclose(np.array(ch["real"]) + 1j * np.array(ch["imag"]), want, rtol=1e-12)
    np.testing.assert_allclose(ch["coherence"], 0.97)
    assert got["meta"]["source_file"] == {"format": "uff58", "filename": "test.unv", "quantity": None,
                                          "channel_map": {"12:+1": "w", "2:+1": "y_t"}}
    # out again as UFF 58: the same receptance, read back by pyuff
    r = client.get(f"/api/v1/measurements/{body['id']}/export", params={"format": "uff58"})
    assert r.status_code == 200 and "attachment" in r.headers["content-disposition"]
    r2 = _upload(client, r.content, "back.uff", name="round-trip", units=json.dumps({"length": "mm"}))
    assert r2.status_code == 201, r2.text
    back = client.get(f"/api/v1/measurements/{r2.json()['id']}").json()["channels"][0]
    assert (back["output"], back["input"]) == ("y_t", "w")
    assert back["real"] == ch["real"] and back["imag"] == ch["imag"]
    csv = client.get(f"/api/v1/measurements/{body['id']}/export", params={"format": "csv-wide"})
    assert csv.status_code == 200 and csv.text.startswith("omega_rad_s,y_t/w.real,y_t/w.imag,y_t/w.coherence")


def test_refused_uploads_name_the_record_and_store_nothing(
        client: TestClient, row_counts: Callable[[], dict[str, int]]) -> None:
    before = row_counts()
    x = F_HZ.copy()
    x[[3, 4]] = x[[4, 3]]
    mat = io.BytesIO()
    scipy.io.savemat(mat, {"f": F_HZ, "H": np.ones((F_HZ.size + 1, 1, 1))})
    cases = [
        (_uff(func_type=1), "a.uff", {}, "record[1].func_type"),
        (_uff(ordinate_axis_units_lab="NONE"), "a.uff", {}, "record[1].ordinate_axis_units_lab"),
        (_uff(x=x), "a.uff", {}, "record[1].x"),
        (_uff(), "a.uff", {"channel_map": json.dumps({"99:+1": "w"})}, "channel_map"),
        (_uff(), "a.uff", {"channel_map": "{not json"}, "channel_map"),
        (_uff(), "a.uff", {"quantity": "velocity"}, "quantity"),
        (mat.getvalue(), "a.mat", {}, "H"),
        (b"f_hz,y/u.real,y/u.imag\n1,1,0\n1,2,0\n", "w.csv", {}, "f_hz"),
        (b"f_hz,y/u.real,y/u.imag\n1,1,0\n", "w.csv", {"quantity": "jerk"}, "quantity"),
        (b"\x00\x01binary junk", "x.bin", {}, "file"),
    ]
    for content, fname, extra, field in cases:
        r = _upload(client, content, fname, **extra)
        assert r.status_code == 422, (field, r.text)
        assert r.json()["field"] == field, (field, r.json())
        assert set(r.json()) == {"error", "detail", "field"}
    assert row_counts() == before


def _model(client: TestClient) -> int:
    r = client.post("/api/v1/models", json={"name": "export-me", **SYS.to_dict()})
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


def test_model_exports(client: TestClient, tmp_path: Path) -> None:
    mid = _model(client)
    r = client.get(f"/api/v1/models/{mid}/export", params={"format": "python-control"})
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/x-python")
    assert 'filename="export-me.py"' in r.headers["content-disposition"]
    (tmp_path / "m.py").write_bytes(r.content)
    rebuilt = runpy.run_path(str(tmp_path / "m.py"))["sys"]
    w = np.geomspace(50.0, 5000.0, 100)
    ours = frequency_response(SYS, w)
    np.testing.assert_allclose(rebuilt.frequency_response(w).complex, ours, rtol=1e-12,
                               atol=1e-12 * float(np.max(np.abs(ours))))
    r = client.get(f"/api/v1/models/{mid}/export", params={"format": "mat"})
    assert r.status_code == 200
    m = scipy.io.loadmat(io.BytesIO(r.content))
    np.testing.assert_array_equal(m["A"], SYS.A)
    assert [str(c[0]) for c in m["outputs"][:, 0]] == list(SYS.outputs)
    r = client.get(f"/api/v1/models/{mid}/export", params={"format": "json"})
    assert r.json()["A"] == SYS.A.tolist()
    bad = client.get(f"/api/v1/models/{mid}/export", params={"format": "xlsx"})
    assert bad.status_code == 422 and bad.json()["field"] == "format"
    assert client.get("/api/v1/models/999999/export").status_code == 404


def _controller(client: TestClient, model_id: int | None, K: np.ndarray) -> int:
    with client.app.state.sessionmaker.begin() as session:
        row = Controller(name=f"k-{model_id}", kind="static", method="lqr", model_id=model_id, n_states=0,
                         n_inputs=K.shape[1], n_outputs=K.shape[0], D=pack(K), inputs=list(SYS.outputs),
                         outputs=["u"], result={}, description="test gain")
        session.add(row)
        session.flush()
        return int(row.id)


def test_discretize_endpoint(client: TestClient, row_counts: Callable[[], dict[str, int]]) -> None:
    mid = _model(client)
    cid = _controller(client, mid, np.array([[0.0, 0.0]]))  # no feedback: the loop is the sampled plant
    before = row_counts()
    r = client.post(f"/api/v1/controllers/{cid}/discretize", json={"sample_time_s": 1e-6, "method": "zoh"})
    assert r.status_code == 200, r.text
    body = r.json()
    cl = body["closed_loop"]
    assert cl["model_id"] == mid and cl["stable"] and cl["delay_samples"] == 1
    # no feedback: b_max of the sampled plant approaches that of the continuous channel as T -> 0
    assert abs(cl["b_max"] / cl["b_max_continuous"] - 1) < 2e-4
    assert "rig_ctrl" not in body["code"]["source"] and "hilstab_ctrl_step" in body["code"]["source"]
    mat = client.post(f"/api/v1/controllers/{cid}/discretize",
                      json={"sample_time_s": 1e-3, "format": "mat", "prefix": "rig_ctrl"})
    assert mat.status_code == 200 and 'filename="rig_ctrl.mat"' in mat.headers["content-disposition"]
    m = scipy.io.loadmat(io.BytesIO(mat.content))
    assert float(m["Ts"][0, 0]) == 1e-3 and m["D"].shape == (1, 2)
    for req, field in [
        ({"sample_time_s": 0}, "sample_time_s"),
        ({"sample_time_s": 1e-3, "method": "prewarp"}, "prewarp_rad_s"),
        ({"sample_time_s": 1e-3, "method": "prewarp", "prewarp_rad_s": 1e4}, "prewarp_rad_s"),
        ({"sample_time_s": 1e-3, "cutting_output": "nope"}, "cutting_output"),
        ({"sample_time_s": 1e-3, "prefix": "1bad"}, "prefix"),
    ]:
        bad = client.post(f"/api/v1/controllers/{cid}/discretize", json=req)
        assert bad.status_code == 422 and bad.json()["field"] == field, (req, bad.json())
    assert client.post("/api/v1/controllers/999999/discretize", json={"sample_time_s": 1e-3}).status_code == 404
    assert row_counts() == before
