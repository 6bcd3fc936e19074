"""``/api/v1/jobs`` on SQLite and PostgreSQL: lifecycle, progress events, cancel, restart,
stored results, refusals."""

from __future__ import annotations

import json
import time
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.db.base import utcnow
from app.db.tables import Job
from app.engine.stability.delay import single_mode
from app.engine.stability.milling import MillingSetup
from app.engine.stability.semidiscretisation import depth_limits, milling_plant
from tests.helpers import small_rig_doc

E_STEEL = {"dist": "normal", "mean": 2.1e11, "std": 6e9}


def rig(client: TestClient) -> int:
    r = client.post("/api/v1/rigs", json=small_rig_doc())
    assert r.status_code == 201, r.text
    return int(r.json()["id"])


def robust(rig_id: int, **over: Any) -> dict[str, Any]:
    params = {"rig_id": rig_id, "parameters": {"materials.steel.E_Pa": E_STEEL}, "samples": 30, "seed": 2,
              "depth_limit": 880.95}
    params.update(over)
    return {"kind": "robust_bmax", "params": params}


def wait(client: TestClient, job_id: int, timeout_s: float = 60.0, until: tuple[str, ...] = ("done",)) -> dict:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        job = client.get(f"/api/v1/jobs/{job_id}").json()
        if job["status"] in until or job["status"] in ("failed", "cancelled", "interrupted", "done"):
            return job
        time.sleep(0.1)
    raise AssertionError(f"job {job_id} still {job['status']}")


def test_robust_job_lifecycle_events_result_and_cache(client: TestClient) -> None:
    rig_id = rig(client)
    r = client.post("/api/v1/jobs", json=robust(rig_id))
    assert r.status_code == 202, r.text
    body = r.json()
    assert body["status_url"] == f"/api/v1/jobs/{body['id']}" == r.headers["location"]
    events: list[tuple[str, dict]] = []
    with client.stream("GET", f"/api/v1/jobs/{body['id']}/events") as s:
        assert s.headers["content-type"].startswith("text/event-stream")
        name = None
        for line in s.iter_lines():
            if line.startswith("event: "):
                name = line[7:]
            elif line.startswith("data: "):
                events.append((str(name), json.loads(line[6:])))
    assert events[-1][0] == "done"
    progress = [e[1]["progress"]["done"] for e in events if e[0] == "progress"]
    assert progress == sorted(progress) and all(e[1]["progress"]["total"] == 30 for e in events)
    job = client.get(body["status_url"]).json()
    assert job["status"] == "done" and job["progress"]["fraction"] == 1.0
    assert job["created_at"] <= job["started_at"] <= job["finished_at"]
    res = job["result"]
    assert set(res["b_max"]["percentiles"]) == {"1", "5", "50", "95", "99"}
    assert res["b_max"]["unit"] == "N/m" and res["samples"] == 30
    assert set(res["sensitivity"]) == {"materials.steel.E_Pa"}
    assert 0 <= res["probability_below"] <= 1 and sum(res["histogram"]["counts"]) == 30
    assert res["samples_csv_url"] == f"/api/v1/jobs/{job['id']}/samples.csv"
    csv = client.get(res["samples_csv_url"])
    assert csv.status_code == 200 and csv.headers["content-type"].startswith("text/csv")
    lines = csv.text.strip().splitlines()
    assert lines[0] == "sample,materials.steel.E_Pa,b_max,chatter_frequency_rad_s,status" and len(lines) == 31
    b = np.array([float(x.split(",")[2]) for x in lines[1:]])
    assert np.percentile(b, 50) == pytest.approx(res["b_max"]["percentiles"]["50"], rel=1e-15)
    # the result is an analysis; an identical job is answered from it at once
    analysis = client.get(f"/api/v1/analyses/{job['analysis_id']}").json()
    assert analysis["kind"] == "robust_bmax" and analysis["rig_id"] == rig_id
    n_analyses = client.get("/api/v1/analyses").json()["total"]
    again = client.post("/api/v1/jobs", json=robust(rig_id))
    assert again.status_code == 202 and again.json()["status"] == "done"
    job2 = client.get(again.json()["status_url"]).json()
    assert job2["analysis_id"] == job["analysis_id"]
    assert {**job2["result"], "samples_csv_url": None} == {**res, "samples_csv_url": None}
    assert client.get("/api/v1/analyses").json()["total"] == n_analyses
    listing = client.get("/api/v1/jobs", params={"status": "done", "kind": "robust_bmax"}).json()
    assert listing["total"] == 2 and [i["id"] for i in listing["items"]] == [job2["id"], job["id"]]
    assert client.get("/api/v1/jobs", params={"kind": "sweep"}).json()["total"] == 0
    # a finished job cannot be cancelled
    r = client.delete(body["status_url"])
    assert r.status_code == 409 and r.json()["field"] == "id"


def test_milling_chart_and_sweep_jobs(client: TestClient) -> None:
    sys = single_mode(0.03993, 922 * 2 * np.pi, 0.011, units={"length": "m", "force": "N", "time": "s"})
    d = sys.to_dict()
    r = client.post("/api/v1/models", json={"name": "sdof", "A": d["A"], "B": d["B"], "C": d["C"],
                                            "inputs": ["F"], "outputs": ["x"], "units": {"length": "m", "force": "N"}})
    assert r.status_code == 201, r.text
    model_id = r.json()["id"]
    milling = {"teeth": 2, "K_t_N_per_mm2": 600.0, "K_r": 1 / 3, "radial_immersion": 0.05, "mode": "down",
               "x_channel": {"output": "x", "input": "F"}}
    r = client.post("/api/v1/jobs", json={"kind": "milling_chart", "params": {
        "model_id": model_id, "milling": milling, "spindle_speed_rpm": [16000, 17500], "points": 4,
        "grid_depths": [0.0, 1e-3, 6e-3]}})
    assert r.status_code == 202, r.text
    job = wait(client, r.json()["id"])
    assert job["status"] == "done", job
    res = job["result"]
    assert res["method"] == "semi-discretisation" and res["depth_unit"] == "m"
    assert len(res["depth_limit"]) == len(res["boundary"]) == len(res["steps_per_period"]) == 4
    assert res["spindle_speed_rpm"] == pytest.approx([16000, 16500, 17000, 17500])
    setup = MillingSetup(2, 6e8, 1 / 3, 0.05, "down")
    ref = depth_limits(milling_plant(sys, ("x", "F")), setup, [17000.0], 0.005, 3e-3)
    assert res["depth_limit"][2] == pytest.approx(ref.depth_limit[0], rel=0.01)
    assert res["boundary"][2] == "flip"
    rho = np.array(res["grid"]["spectral_radius"])
    assert rho.shape == (4, 3) and np.all(rho[:, 0] < 1)  # depth 0: free vibration
    assert np.all((rho[:, 2] > 1) == (np.array(res["depth_limit"]) < 6e-3))

    rig_id = rig(client)
    r = client.post("/api/v1/jobs", json={"kind": "sweep", "params": {
        "rig_id": rig_id, "axes": [{"path": "actuators[0].kd_Ns_per_m", "values": [20, 40]},
                                   {"path": "actuators[0].kp_N_per_m", "min": 5e4, "max": 7e4, "points": 3}]}})
    assert r.status_code == 202, r.text
    job = wait(client, r.json()["id"])
    assert job["status"] == "done", job
    v = np.array(job["result"]["values"])
    assert v.shape == (2, 3) and np.all(v > 0)
    assert job["result"]["axes"][1]["values"] == pytest.approx([5e4, 6e4, 7e4])


@pytest.mark.parametrize("over,field", [
    ({"samples": 1}, "params.samples"),
    ({"parameters": {"materials.nope.E_Pa": E_STEEL}}, "params.parameters.materials.nope.E_Pa"),
    ({"parameters": {"materials.steel.E_Pa": {"dist": "normal", "mean": 1.0}}}, "params.parameters.materials.steel.E_Pa"),
    ({"parameters": {"materials.steel": E_STEEL}}, "params.parameters.materials.steel"),
    ({"preset": "seed-rig"}, "params"),
    ({"output": "nope"}, "params.output"),
    ({"sampling": "sobol"}, "params.sampling"),
])
def test_bad_params_are_422_naming_the_field_and_store_nothing(client: TestClient, row_counts, over, field) -> None:
    rig_id = rig(client)
    before = row_counts()
    r = client.post("/api/v1/jobs", json=robust(rig_id, **over))
    assert r.status_code == 422, r.text
    assert set(r.json()) == {"error", "detail", "field"} and r.json()["field"] == field
    assert row_counts() == before


def test_other_refusals(client: TestClient, row_counts) -> None:
    before = row_counts()
    r = client.post("/api/v1/jobs", json=robust(999))
    assert r.status_code == 404 and r.json()["field"] == "params.rig_id"
    r = client.post("/api/v1/jobs", json={"kind": "teleport", "params": {}})
    assert r.status_code == 422 and r.json()["field"] == "kind"
    r = client.post("/api/v1/jobs", json={"kind": "milling_chart", "params": {"model_id": 5}})
    assert r.status_code == 422 and r.json()["field"] == "params.milling"
    assert row_counts() == before
    assert client.get("/api/v1/jobs/77").status_code == 404
    assert client.get("/api/v1/jobs/77/events").status_code == 404
    assert client.delete("/api/v1/jobs/77").status_code == 404
    assert client.get("/api/v1/jobs", params={"status": "sleeping"}).status_code == 422


def test_failed_job_has_the_error_shape(client: TestClient) -> None:
    rig_id = rig(client)
    r = client.post("/api/v1/jobs", json=robust(rig_id, parameters={
        "materials.steel.E_Pa": {"dist": "uniform", "low": -2.0, "high": -1.0}}))
    assert r.status_code == 202
    job = wait(client, r.json()["id"])
    assert job["status"] == "failed" and "result" not in job
    assert job["error"]["error"] == "InvalidParameter" and "fewer than two samples" in job["error"]["detail"]
    assert job["analysis_id"] is None


def test_cancel_a_running_job(client: TestClient) -> None:
    rig_id = rig(client)
    r = client.post("/api/v1/jobs", json=robust(rig_id, samples=5000))
    job_id = r.json()["id"]
    wait(client, job_id, until=("running",))
    deadline = time.monotonic() + 30
    while client.get(f"/api/v1/jobs/{job_id}").json()["progress"]["done"] == 0:
        assert time.monotonic() < deadline
        time.sleep(0.05)
    r = client.delete(f"/api/v1/jobs/{job_id}")
    assert r.status_code == 202 and r.json()["cancel_requested"] is True
    t0 = time.monotonic()
    job = wait(client, job_id, until=("cancelled",))
    assert job["status"] == "cancelled" and time.monotonic() - t0 < 5.0
    assert job["progress"]["done"] < 5000 and job["analysis_id"] is None


def test_jobs_left_running_are_interrupted_at_start_up(make_client) -> None:
    first = make_client()
    with first.app.state.sessionmaker.begin() as s:
        row = Job(kind="robust_bmax", status="running", params={"samples": 10}, request_hash="x" * 64,
                  progress_done=3, progress_total=10, stage="samples", started_at=utcnow())
        s.add(row)
        s.flush()
        job_id = row.id
    second = make_client()  # a new server process on the same database
    job = second.get(f"/api/v1/jobs/{job_id}").json()
    assert job["status"] == "interrupted" and job["finished_at"] is not None
    assert job["error"]["error"] == "Interrupted" and "submit it again" in job["error"]["detail"]
    assert job["progress"]["done"] == 3


def test_existing_long_endpoints_run_as_jobs(client: TestClient, row_counts) -> None:
    from tests.api.test_identification import upload

    mid = upload(client)
    r = client.post(f"/api/v1/measurements/{mid}/identify", json={"order": "auto", "max_order": 6,
                                                                    "run_as_job": True})
    assert r.status_code == 202, r.text
    assert r.headers["location"] == r.json()["status_url"]
    job = wait(client, r.json()["id"])
    assert job["status"] == "done" and job["kind"] == "identify", job
    direct = client.post(f"/api/v1/measurements/{mid}/identify", json={"order": "auto", "max_order": 6})
    assert direct.status_code == 201
    assert job["result"]["fit"]["order"] == direct.json()["fit"]["order"]
    assert client.get(f"/api/v1/models/{job['result']['model_id']}").status_code == 200
    again = client.post(f"/api/v1/measurements/{mid}/identify", json={"order": "auto", "max_order": 6,
                                                                        "run_as_job": True})
    assert again.json()["status"] == "done"  # the identical job's stored answer

    rig_id = rig(client)
    r = client.post(f"/api/v1/rigs/{rig_id}/pd-optimum", json={"points": 11, "run_as_job": True})
    assert r.status_code == 202, r.text
    job = wait(client, r.json()["id"])
    assert job["status"] == "done", job
    direct = client.post(f"/api/v1/rigs/{rig_id}/pd-optimum", json={"points": 11})
    assert direct.status_code == 200
    assert direct.json()["analysis"]["cached"] is True  # the job stored the same analysis
    assert job["analysis_id"] == direct.json()["analysis"]["analysis_id"]
    before = row_counts()
    r = client.post("/api/v1/rigs/999/pd-optimum", json={"run_as_job": True})
    assert r.status_code == 404 and row_counts() == before
    r = client.post("/api/v1/models/999/diagnose", json={"measurement_id": mid, "run_as_job": True})
    assert r.status_code == 404 and row_counts() == before


@pytest.fixture(scope="module")
def dask_url(tmp_path_factory: pytest.TempPathFactory):
    from app.jobs.executor import close_shared
    from tests.jobs.cluster import dask_cluster

    with dask_cluster(tmp_path_factory.mktemp("dask-api")) as (url, _workers):
        yield url
        close_shared()  # the servers' clients of this cluster, before it stops


def test_the_same_job_on_a_dask_cluster_by_one_setting(make_client, dask_url) -> None:
    """HILSTAB_DASK_SCHEDULER sends the chunks to a real scheduler with two workers; the
    answer equals the in-process server's bit for bit (the same analysis is reused)."""
    local = make_client()
    rig_id = rig(local)
    job = wait(local, local.post("/api/v1/jobs", json=robust(rig_id, samples=40)).json()["id"])
    assert job["status"] == "done"
    with local.app.state.sessionmaker.begin() as s:  # forget the stored answer: recompute on the cluster
        s.query(Job).delete()
        from app.db.tables import AnalysisResult

        s.query(AnalysisResult).delete()
    remote = make_client(DASK_SCHEDULER=dask_url)
    job2 = wait(remote, remote.post("/api/v1/jobs", json=robust(rig_id, samples=40)).json()["id"])
    assert job2["status"] == "done", job2
    from app.jobs.executor import shared_executor

    assert shared_executor(dask_url).describe()["workers"] == 2
    strip = {"samples_csv_url": None}
    assert {**job2["result"], **strip} == {**job["result"], **strip}
