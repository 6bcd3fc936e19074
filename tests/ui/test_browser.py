"""End to end in Chromium against a live server on SQLite (issue 11).

Library, design page (keyboard slider; poles against POST /rigs/{id}/root-locus, b_max
against POST /models/{id}/stability and the pd-optimum figures; PNG/SVG/CSV downloads),
diagnosis by drag and drop of a CSV generated from a known model with a known delay,
model and synthesis pages (an API refusal shown with its field), sessions saved, restored
in a fresh context and shared read-only. Every page: no console error, no request off
127.0.0.1, a screenshot in the screenshot folder (not in the repository).
"""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from tests.engine.diagnose.diagnose_cases import CHANNELS, channel_matrix, eq520, noisy

pytestmark = pytest.mark.timeout(300)

DELAY_S = 0.8e-3
W = np.geomspace(20.0, 3000.0, 300)


@pytest.fixture(scope="module")
def rig(http: httpx.Client) -> dict[str, Any]:
    r = http.post("/rigs", json={"preset": "seed-rig"})
    assert r.status_code == 201, r.text
    rig_id = r.json()["id"]
    b = http.post(f"/rigs/{rig_id}/build")
    assert b.status_code == 200, b.text
    return {"id": rig_id, "fe_model_id": b.json()["model_id"]}


def ready(page: Any, url: str) -> None:
    page.goto(url)
    page.wait_for_selector("body[data-ready='1']", timeout=90_000)


UNLABELLED = """() => [...document.querySelectorAll("input, select, textarea, button")].filter((e) => {
    if (e.type === "hidden") return false;
    const named = (e.labels && e.labels.length) || e.getAttribute("aria-label") || e.getAttribute("aria-labelledby")
      || (e.tagName === "BUTTON" && e.textContent.trim());
    return !named; }).map((e) => e.outerHTML.slice(0, 120))"""


def labelled(page: Any) -> None:
    """Every control has a name a screen reader can read (label, aria-label or text)."""
    assert page.evaluate(UNLABELLED) == []


def design_index(page: Any) -> int:
    return int(page.get_attribute("#kd-value", "data-index"))


def press_and_wait(page: Any, key: str) -> int:
    before = design_index(page)
    page.keyboard.press(key)
    page.wait_for_function(f"document.body.dataset.kdIndex !== '{before}'")
    page.wait_for_function("document.getElementById('kd-value').dataset.index === document.body.dataset.kdIndex")
    return design_index(page)


def page_poles(page: Any) -> np.ndarray:
    rows = page.eval_on_selector_all("#pole-table tbody tr", "rs => rs.map(r => [r.dataset.real, r.dataset.imag])")
    return np.array([float(a) + 1j * float(b) for a, b in rows])


def test_library_lists_the_rig_models_and_links(browse, server: str, rig: dict[str, Any], shots: Path) -> None:
    rec = browse()
    page = rec.page()
    ready(page, f"{server}/ui/")
    labelled(page)
    assert page.inner_text("#rigs-table").count("seed-rig") >= 1
    link = page.get_attribute("#rigs-table a.design-link", "href")
    assert link == f"/ui/rigs/{rig['id']}/design"
    models = page.inner_text("#models-table")
    assert f"rig {rig['id']}" in models and "fe" in models  # lineage: rig -> built
    page.screenshot(path=str(shots / "library.png"), full_page=True)
    page.fill("#search", "no-such-name-xyz")
    assert page.locator("#rigs-table tbody tr").count() == 0
    page.fill("#search", "seed")
    assert page.locator("#rigs-table tbody tr").count() >= 1


def test_design_page_slider_matches_root_locus_and_stability(browse, server: str, http: httpx.Client,
                                                              rig: dict[str, Any], shots: Path) -> None:
    rec = browse()
    page = rec.page()
    ready(page, f"{server}/ui/rigs/{rig['id']}/design")
    labelled(page)
    assert page.get_attribute("#kd-slider", "aria-valuetext").startswith("K_D ")
    sweep = page.evaluate("window.hilstabDesign.sweep.kd_Ns_per_m.length")
    opt = http.post(f"/rigs/{rig['id']}/pd-optimum", json={}).json()
    # the page opens at the base K_D with the pd-optimum figures
    np.testing.assert_allclose(float(page.get_attribute("#kd-value", "data-kd")), opt["kd_base"], rtol=1e-12)
    np.testing.assert_allclose(float(page.get_attribute("#bmax-value", "data-value")), opt["b_max_base"], rtol=1e-6)
    page.focus("#kd-slider")
    start = design_index(page)
    for _ in range(7):
        i = press_and_wait(page, "ArrowRight")
    assert i == start + 7 < sweep
    kd = float(page.get_attribute("#kd-value", "data-kd"))
    shown = page_poles(page)
    b_shown = float(page.get_attribute("#bmax-value", "data-value"))
    assert kd > opt["kd_base"] and shown.size >= 4

    locus = http.post(f"/rigs/{rig['id']}/root-locus",
                      json={"kd_min": kd, "kd_max": kd + 1e-3, "points": 2, "radius_rad_s": None}).json()
    g = locus["gains"].index(kd)
    ref = np.array([b["real"][g] + 1j * b["imag"][g] for b in locus["branches"]])
    for p in shown:
        assert np.min(np.abs(ref - p) / np.abs(ref)) < 1e-6, f"pole {p} not in the root locus at K_D = {kd}"
    radius = page.evaluate("window.hilstabDesign.sweep.radius_rad_s")
    assert np.sum(np.abs(ref) <= radius) == shown.size  # every pole of the band is marked

    page.click("#store-model")
    page.wait_for_selector("#stored-model-link")
    mid = int(page.get_attribute("#stored-model-link", "data-model-id"))
    assert float(page.get_attribute("#stored-model-link", "data-kd")) == kd
    stab = http.post(f"/models/{mid}/stability", json={}).json()
    np.testing.assert_allclose(b_shown, stab["b_max"], rtol=1e-6)

    # the optimal-damping button: b_max of pd-optimum there
    page.click("#go-opt")
    page.wait_for_function(f"document.getElementById('kd-value').dataset.kd === '{opt['kd_opt']!r}'")
    np.testing.assert_allclose(float(page.get_attribute("#bmax-value", "data-value")), opt["b_max_at_opt"], rtol=1e-6)
    np.testing.assert_allclose(float(page.get_attribute("#zeta-value", "data-value")), opt["zeta_opt"], rtol=1e-6)
    page.screenshot(path=str(shots / "design.png"), full_page=True)

    # downloads: PNG and SVG from Plotly's toImage, CSV of the traces
    fig = page.locator("#plot-bmax ~ .downloads")
    for fmt, check in (("PNG", lambda b: b[:8] == b"\x89PNG\r\n\x1a\n"), ("SVG", lambda b: b"<svg" in b[:400]),
                       ("CSV", lambda b: b.startswith(b"trace,x,y\n"))):
        with page.expect_download() as info:
            fig.get_by_role("button", name=f"as {fmt}").click()
        data = Path(info.value.path()).read_bytes()
        assert check(data), (fmt, data[:80])
        if fmt == "CSV":
            rows = list(csv_rows(data))
            curve = [r for r in rows if r[0] == "b_max"]
            assert len(curve) == sweep
            np.testing.assert_allclose([float(r[2]) for r in curve],
                                       page.evaluate("window.hilstabDesign.sweep.b_max"), rtol=1e-12)


def csv_rows(data: bytes) -> Any:
    import csv

    reader = csv.reader(io.StringIO(data.decode()))
    next(reader)
    yield from reader


def test_diagnosis_page_finds_the_known_delay_in_a_dropped_csv(browse, server: str, http: httpx.Client,
                                                               shots: Path) -> None:
    model = {**eq520().to_dict(), "name": "eq520 for the browser"}
    r = http.post("/models", json=model)
    assert r.status_code == 201, r.text
    mid = r.json()["id"]
    # the measurement in mm/N (the units selector must say so), with a 0.8 ms input delay
    G = channel_matrix(eq520(), W) * np.exp(-1j * W * DELAY_S)
    Gm, sigma = noisy(G, np.random.default_rng(11))
    lines = ["omega_rad_s,output,input,real,imag,std"]
    for k, (o, i) in enumerate(CHANNELS):
        for j, w in enumerate(W):
            z = Gm[k, j] * 1e3
            lines.append(f"{float(w)!r},{o},{i},{float(z.real)!r},{float(z.imag)!r},{float(sigma[k, j]) * 1e3!r}")
    csv_text = "\n".join(lines) + "\n"

    rec = browse()
    page = rec.page()
    ready(page, f"{server}/ui/diagnose?model_id={mid}")
    assert page.input_value("#diag-model") == str(mid)
    labelled(page)
    with page.expect_file_chooser() as chooser:  # the drop zone opens the file dialog from the keyboard
        page.focus("#drop")
        page.keyboard.press("Enter")
    assert not chooser.value.is_multiple()
    dt = page.evaluate_handle("""([text, name]) => { const dt = new DataTransfer();
        dt.items.add(new File([text], name, { type: "text/csv" })); return dt; }""", [csv_text, "delayed.csv"])
    page.dispatch_event("#drop", "drop", {"dataTransfer": dt})
    page.wait_for_function("document.body.dataset.file === 'delayed.csv'")
    page.select_option("#unit-length", "mm")
    page.focus("#run-diag")
    page.keyboard.press("Enter")
    page.wait_for_function("document.body.dataset.diagnosed === '1' || document.body.dataset.diagnosed === 'error'",
                           timeout=120_000)
    assert page.evaluate("document.body.dataset.diagnosed") == "1", page.inner_text("#messages")
    kinds = page.eval_on_selector_all("#effects-table tbody tr", "rs => rs.map(r => r.dataset.kind)")
    assert kinds[0] == "time_delay", kinds
    params = json.loads(page.get_attribute("#effects-table tbody tr[data-kind='time_delay']", "data-params"))
    np.testing.assert_allclose(params["tau_s"], DELAY_S, rtol=0.02)
    assert "tau_s" in page.inner_text("#effects-table")  # its interval is listed
    assert page.inner_text("#bmax-before") != "–" and page.inner_text("#bmax-after") != "–"
    aug = int(page.get_attribute("#augmented-link", "data-model-id"))
    assert http.get(f"/models/{aug}").json()["source"] == "augmented"
    page.screenshot(path=str(shots / "diagnose.png"), full_page=True)

    # the saved view restores from the stored report (no second diagnosis, no new model)
    page.fill("#session-name", "delay found")
    page.click("#session-save")
    page.wait_for_selector("#session-link")
    url = page.get_attribute("#session-link", "href")
    n_models = http.get("/models").json()["total"]
    p2 = browse().page()
    ready(p2, f"{server}{url}")
    assert p2.eval_on_selector_all("#effects-table tbody tr", "rs => rs.map(r => r.dataset.kind)") == kinds
    assert p2.input_value("#unit-length") == "mm"
    assert http.get("/models").json()["total"] == n_models


def test_model_page_and_synthesis_error_names_the_field(browse, server: str, http: httpx.Client,
                                                         rig: dict[str, Any], shots: Path) -> None:
    rec = browse(allowed_console=["status of 422"])
    page = rec.page()
    mid = rig["fe_model_id"]
    ready(page, f"{server}/ui/models/{mid}")
    labelled(page)
    assert page.locator("#poles-table tbody tr").count() > 0
    stab = http.post(f"/models/{mid}/stability", json={"output": "y_t", "input": "w", "envelope_points": 2}).json()
    np.testing.assert_allclose(float(page.get_attribute("#model-bmax", "data-value")), stab["b_max"], rtol=1e-12)
    assert page.locator("#modes-fig").is_visible()
    page.screenshot(path=str(shots / "model.png"), full_page=True)

    ready(page, f"{server}/ui/models/{mid}/synthesize")
    labelled(page)
    page.fill("#role-control", "no_such_input")
    page.click("#run-syn")
    box = page.wait_for_selector("#messages .error")
    field = box.get_attribute("data-field")
    assert field and box.get_attribute("data-error"), box.inner_text()
    assert field in box.inner_text()

    # a design on the 4-state eq. 5.14 model: the table row and the closed-loop Bode,
    # checked against numpy (u = K y: A + B_u K C_y, then C_t (jwI - A_cl)^-1 B_w)
    seed = http.get("/models", params={"name": "eq-5.14-fe-reduced"}).json()["items"][0]["id"]
    ready(page, f"{server}/ui/models/{seed}/synthesize")
    page.select_option("#syn-method", "hinf")
    page.focus("#run-syn")
    page.keyboard.press("Enter")
    page.wait_for_function("document.body.dataset.bode === '1'", timeout=120_000)
    row = page.inner_text("#designs-table tbody tr")
    assert "yes" in row and "hinf" in row
    cid = int(page.inner_text("#designs-table tbody tr td"))
    ctrl = http.get(f"/controllers/{cid}").json()
    m = http.get(f"/models/{seed}").json()
    A, B, C = (np.array(m[k]) for k in ("A", "B", "C"))
    K = np.array(ctrl["controller"]["K"])
    iy = [m["outputs"].index(y) for y in ctrl["controller"]["inputs"]]
    Acl = A + B[:, [m["inputs"].index("u")]] @ K @ C[iy, :]
    want = np.sort_complex(np.array([complex(*p) for p in ctrl["result"]["closed_loop_poles"]]))
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(Acl)), want, rtol=1e-6)
    tr = page.evaluate("(() => { const d = document.getElementById('plot-bode').data[1]; return [d.x, d.y]; })()")
    w, mag = np.array(tr[0]), np.array(tr[1])
    bw, ct = B[:, m["inputs"].index("w")], C[m["outputs"].index("y_t"), :]
    ref = np.array([abs(ct @ np.linalg.solve(1j * x * np.eye(A.shape[0]) - Acl, bw)) for x in w])
    np.testing.assert_allclose(mag, ref, rtol=1e-8)
    page.screenshot(path=str(shots / "synthesize.png"), full_page=True)


def test_session_saved_restored_in_a_fresh_context_and_shared_read_only(browse, server: str, http: httpx.Client,
                                                                        rig: dict[str, Any], shots: Path) -> None:
    rec = browse()
    page = rec.page()
    ready(page, f"{server}/ui/rigs/{rig['id']}/design")
    page.focus("#kd-slider")
    page.keyboard.press("End")
    page.wait_for_function("document.body.dataset.kdIndex === String(window.hilstabDesign.sweep.kd_Ns_per_m.length - 1)")
    idx = press_and_wait(page, "ArrowLeft")
    kd = page.get_attribute("#kd-value", "data-kd")
    page.fill("#zeta-min", "0.03")
    page.dispatch_event("#zeta-min", "change")
    page.fill("#notes", "optimum looks good; check pinning")
    page.fill("#session-name", "browser test session")
    page.click("#session-save")
    page.wait_for_selector("#session-link")
    url = page.get_attribute("#session-link", "href")
    sid = int(page.get_attribute("#session-link", "data-session-id"))
    saved = http.get(f"/sessions/{sid}").json()
    assert saved["state"]["kd_index"] == idx and saved["state"]["zeta_min"] == 0.03

    fresh = browse()
    p2 = fresh.page()
    ready(p2, f"{server}{url}")
    assert p2.get_attribute("#kd-value", "data-kd") == kd
    assert p2.input_value("#zeta-min") == "0.03"
    assert p2.input_value("#notes") == "optimum looks good; check pinning"
    assert p2.input_value("#session-name") == "browser test session"
    p2.screenshot(path=str(shots / "session.png"), full_page=True)

    page.click("#session-share")
    page.wait_for_selector("#share-link")
    share = page.get_attribute("#share-link", "href")
    token = share.rsplit("/", 1)[1]
    assert len(token) >= 40

    viewer = browse()
    p3 = viewer.page()
    ready(p3, f"{server}{share}")
    assert p3.locator("#readonly-banner").is_visible()
    assert p3.get_attribute("#kd-value", "data-kd") == kd
    assert p3.is_disabled("#session-save") and p3.is_disabled("#session-share") and p3.is_disabled("#store-model")
    assert sid not in [int(x) for x in p3.evaluate("JSON.stringify(JSON.parse(document.getElementById('boot').textContent))").split() if x.isdigit()]
    p3.screenshot(path=str(shots / "shared.png"), full_page=True)
    for method in ("PUT", "DELETE"):
        resp = viewer.context.request.fetch(f"{server}/api/v1/shared-sessions/{token}", method=method,
                                            data=json.dumps({"name": "hijack", "state": {}}),
                                            headers={"content-type": "application/json"})
        assert resp.status == 403 and resp.json()["error"] == "ReadOnlySession" and resp.json()["field"] == "token"
    assert http.get(f"/sessions/{sid}").json()["state"] == saved["state"]


def test_a_token_server_asks_for_the_token_once_and_the_pages_then_work(browser: Any, tmp_path: Path,
                                                                         shots: Path) -> None:
    from tests.ui.conftest import Recorder
    from tests.ui.live import live_server

    with live_server(tmp_path, AUTH_MODE="token", API_TOKEN="s3cret-token-for-the-ui-test") as base:
        rec = Recorder(browser, base)
        try:
            page = rec.page()
            ready(page, f"{base}/ui/")
            box = page.locator("#messages .error[data-error='Unauthorized']").first
            assert box.get_attribute("data-field") == "Authorization"
            page.screenshot(path=str(shots / "token.png"), full_page=True)
            box.get_by_label("API token").fill("s3cret-token-for-the-ui-test")
            box.get_by_role("button", name="Use this token").click()
            page.wait_for_load_state()
            page.wait_for_selector("body[data-ready='1']")
            assert page.locator("#messages .error").count() == 0
            assert page.locator("#models-table tbody tr").count() >= 3  # the reference models
            assert rec.foreign_requests() == []
            assert all("status of 401" in m for m in rec.console_errors), rec.console_errors
        finally:
            rec.context.close()
