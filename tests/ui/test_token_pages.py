"""With ``HILSTAB_AUTH_MODE=token`` no /ui/ page discloses stored data without a token (issue 15).

Pages are served without a bearer (a browser navigation sends none), so their HTML holds only
what their URL says: a saved session's page is a shell with its id, and its JavaScript loads
the session from ``/api/v1/sessions/{id}`` with the token the user logged in with. Checked over
plain HTTP on both databases (no name, no marker from the state's notes, and the same HTML
whether the session, model or rig exists or not) and in Chromium (no token: a "log in with a
token" message and no data; a read token: the state restored; the share link still opens
without a token; a missing session: the API's 404 in the page).
"""

from __future__ import annotations

import uuid
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.api.conftest import ClientFactory
from tests.engine.diagnose.diagnose_cases import eq520

ADMIN = "admin-token-for-the-ui-token-pages"
MISSING = 987654321  # an id that no test stores (and no other number in a page contains)


def _auth(tok: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {tok}"}


def _stored(api: Any, marker: str, name: str) -> dict[str, Any]:
    """A rig, a model and a design session whose notes hold ``marker``; ``api`` posts with the admin token."""
    rig = api("POST", "/rigs", {"preset": "seed-rig", "name": f"rig {name}"})
    model = api("POST", "/models", {**eq520().to_dict(), "name": f"model {name}"})
    state = {"page": "design", "rig_id": rig["id"], "zeta_min": 0.03, "notes": marker}
    sid = api("POST", "/sessions", {"name": name, "state": state})["id"]
    share = api("POST", f"/sessions/{sid}/share", None)
    return {"rig": rig, "model_id": model["id"], "session_id": sid, "share_url": share["url"], "state": state}


def test_no_page_shows_stored_data_or_existence_without_a_token(make_client: ClientFactory) -> None:
    client = make_client(AUTH_MODE="token", API_TOKEN=ADMIN)

    def api(method: str, path: str, body: Any) -> Any:
        r = client.request(method, f"/api/v1{path}", json=body, headers=_auth(ADMIN))
        assert r.status_code == 201, r.text
        return r.json()

    marker, name = f"private-notes-{uuid.uuid4().hex}", f"secret-session-{uuid.uuid4().hex[:12]}"
    s = _stored(api, marker, name)
    assert client.get(f"/api/v1/sessions/{s['session_id']}").status_code == 401  # the API itself wants the token
    secrets = [marker, name, f"model {name}", f"rig {name}"]
    pairs = {"/ui/sessions/{}": s["session_id"], "/ui/models/{}": s["model_id"],
             "/ui/models/{}/synthesize": s["model_id"], "/ui/rigs/{}/design": s["rig"]["id"]}
    for pattern, stored_id in pairs.items():
        there, missing = client.get(pattern.format(stored_id)), client.get(pattern.format(MISSING))
        assert there.status_code == missing.status_code == 200, pattern
        assert "text/html" in there.headers["content-type"]
        # the page of a stored object is the page of a missing one with the id swapped: nothing else is told
        assert missing.text.replace(str(MISSING), str(stored_id)) == there.text, pattern
        assert not [x for x in secrets if x in there.text], pattern
    page = client.get(f"/ui/sessions/{s['session_id']}").text
    assert f'{{"page": "session", "session_id": {s["session_id"]}, "read_only": false}}' in page
    for path in ("/ui/", "/ui/diagnose"):
        r = client.get(path)
        assert r.status_code == 200 and not [x for x in secrets if x in r.text], path
    # the share link is the read credential of its one session: its page shows it, without a bearer
    shared = client.get(s["share_url"])
    assert shared.status_code == 200 and marker in shared.text and '"read_only": true' in shared.text


# ------------------------------------------------------------------------------------ browser

ALLOWED_CONSOLE = ("status of 401", "status of 403", "status of 404")


def _notes_are(page: Any, marker: str) -> None:
    page.wait_for_function("(m) => { const n = document.getElementById('notes'); return n && n.value === m; }",
                           arg=marker)


@pytest.mark.timeout(300)
def test_browser_session_page_needs_a_token_and_restores_with_a_read_one(browser: Any, tmp_path: Path,
                                                                         shots: Path) -> None:
    from tests.ui.conftest import Recorder
    from tests.ui.live import live_server

    marker, name = f"private-notes-{uuid.uuid4().hex}", f"secret-session-{uuid.uuid4().hex[:12]}"
    with live_server(tmp_path, AUTH_MODE="token", API_TOKEN=ADMIN) as base, \
            httpx.Client(base_url=base, timeout=120) as http:

        def api(method: str, path: str, body: Any) -> Any:
            r = http.request(method, f"/api/v1{path}", json=body, headers=_auth(ADMIN))
            assert r.status_code == 201, r.text
            return r.json()

        s = _stored(api, marker, name)
        read = api("POST", "/tokens", {"name": "ui-reader", "scope": "read"})["token"]
        url = f"/ui/sessions/{s['session_id']}"
        html = http.get(url)
        assert html.status_code == 200 and marker not in html.text and name not in html.text

        recs = [Recorder(browser, base) for _ in range(2)]
        try:
            page = recs[0].page()
            page.goto(f"{base}{url}")
            page.wait_for_selector("body[data-session='login']")
            assert "Log in with a token" in page.inner_text("#login-needed")
            box = page.locator("#messages .error[data-error='Unauthorized']")
            assert box.count() == 1 and box.get_attribute("data-field") == "Authorization"
            assert "log in with a token" in box.inner_text()
            dom = page.content()
            assert marker not in dom and name not in dom and page.input_value("#session-name") == ""
            page.screenshot(path=str(shots / "session-login.png"), full_page=True)

            box.get_by_label("API token").fill(read)  # the token form: kept for the tab, then the page reloads
            box.get_by_role("button", name="Use this token").click()
            page.wait_for_selector("body[data-session='restored']")
            _notes_are(page, marker)
            assert page.input_value("#session-name") == name and page.input_value("#zeta-min") == "0.03"
            assert page.inner_text("h1") == f"Session: {name}" and page.title().startswith(f"Session: {name}")
            page.wait_for_function("document.getElementById('rig-title').textContent.includes('rig ')")
            assert f"(rig {s['rig']['id']}," in page.inner_text("#rig-title")  # GET /rigs/{id} with the read token
            # the sweep is a POST: a read token is refused there, and the page says so in place of the plots
            page.wait_for_selector("#plot-locus .error[data-error]")
            page.screenshot(path=str(shots / "session-read-token.png"), full_page=True)

            page.goto(f"{base}/ui/sessions/{MISSING}")  # same tab: the token is still there
            page.wait_for_selector("body[data-session='error']")
            err = page.locator("#messages .error[data-error='NotFound']")
            assert err.get_attribute("data-field") == "id" and f"session {MISSING} does not exist" in err.inner_text()

            viewer = recs[1].page()  # the share link, in a context with no token
            viewer.goto(f"{base}{s['share_url']}")
            _notes_are(viewer, marker)
            assert viewer.locator("#readonly-banner").is_visible() and viewer.is_disabled("#session-save")
            assert viewer.input_value("#session-name") == name
            for rec in recs:
                assert rec.foreign_requests() == []
                assert [m for m in rec.console_errors if not any(a in m for a in ALLOWED_CONSOLE)] == []
        finally:
            for rec in recs:
                rec.context.close()
