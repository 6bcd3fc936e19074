// A saved session (/ui/sessions/{id}). The server sends only the id from the URL; this module
// loads the session from /api/v1/sessions/{id} with the tab's token (none is asked for when the
// server has no auth), builds the session's page from that page's own shell (same server; a
// shell holds only ids from its URL), then loads the page's module, which restores the state
// through setupSession like any page. Without a token nothing of the session is shown.
import { api, ApiError, boot, el, showError } from "./common.js";

const $ = (id) => document.getElementById(id);
const positive = (x) => Number.isInteger(x) && x >= 1;
// state.page -> the URL of that page's shell (false when the state lacks the id it needs)
const SHELLS = {
  library: () => "/ui/",
  diagnose: () => "/ui/diagnose",
  model: (s) => positive(s.model_id) && `/ui/models/${s.model_id}`,
  synthesize: (s) => positive(s.model_id) && `/ui/models/${s.model_id}/synthesize`,
  design: (s) => positive(s.rig_id) && `/ui/rigs/${s.rig_id}/design`,
};

function shellOf(state) {
  const page = typeof state.page === "string" && Object.hasOwn(SHELLS, state.page) && SHELLS[state.page](state)
    ? state.page : "library";
  return { page, url: SHELLS[page](state) };
}

async function fetchShell(url) {
  const resp = await fetch(url);
  if (!resp.ok) throw new Error(`the page ${url} answered HTTP ${resp.status}`);
  const doc = new DOMParser().parseFromString(await resp.text(), "text/html");
  const main = doc.querySelector("main"), script = doc.querySelector('script[type="module"]');
  const bootEl = doc.getElementById("boot");
  const src = script && script.getAttribute("src");
  if (!main || !bootEl || !src || !src.startsWith("/ui/static/js/")) throw new Error(`${url} is not a hilstab page`);
  return { main, src, boot: JSON.parse(bootEl.textContent) };
}

function refused(err) {
  const status = $("session-loading");
  if (err instanceof ApiError && err.status === 401) {
    document.body.dataset.session = "login";
    status.replaceChildren(el("strong", { id: "login-needed" },
      `Log in with a token to open session ${boot.session_id}: this server shows nothing of a session without one.`));
  } else {
    document.body.dataset.session = "error";
    status.replaceChildren(el("a", { href: "/ui/" }, "Back to the library"));
  }
  showError(err, `Opening session ${boot.session_id}`);
}

async function restore() {
  let view;
  try { view = await api("GET", `/sessions/${boot.session_id}`); }
  catch (e) { refused(e); return; }
  const state = view.state && typeof view.state === "object" ? view.state : {};
  const { page, url } = shellOf(state);
  const shell = await fetchShell(url);
  const main = $("main");
  main.replaceChildren(...[...shell.main.childNodes].map((n) => document.importNode(n, true)));
  const title = `Session: ${view.name}`;
  const h1 = main.querySelector("h1");
  if (h1) h1.textContent = title;
  document.title = `${title} · hilstab`;
  Object.assign(boot, shell.boot, { page, state, session_name: view.name, session_id: boot.session_id, read_only: false });
  document.body.dataset.session = "restored";
  await import(shell.src);
}

restore().catch((e) => { document.body.dataset.session = "error"; showError(e, "Restoring the session"); });
