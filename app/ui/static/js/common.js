// Shared helpers of the hilstab pages: the JSON API, error messages, plots with downloads,
// and the design-session bar (save, share, restore, read-only links).

export const boot = JSON.parse(document.getElementById("boot").textContent);

const TOKEN_KEY = "hilstab-api-token";

export class ApiError extends Error {
  constructor(status, body, path) {
    const code = (body && body.error) || `HTTP ${status}`;
    const detail = (body && body.detail) || "the server gave no detail";
    super(`${code}: ${detail}`);
    this.status = status; this.code = code; this.detail = detail;
    this.field = body ? body.field ?? null : null; this.path = path;
  }
}

// fetch /api/v1<path>; JSON in and out; a refusal becomes an ApiError carrying the field.
export async function api(method, path, body, { form = false } = {}) {
  const opts = { method, headers: {} };
  const token = sessionStorage.getItem(TOKEN_KEY);  // servers with HILSTAB_AUTH_MODE=token
  if (token) opts.headers.authorization = `Bearer ${token}`;
  if (form) { opts.body = body; }
  else if (body !== undefined) { opts.headers["content-type"] = "application/json"; opts.body = JSON.stringify(body); }
  let resp;
  try { resp = await fetch(`/api/v1${path}`, opts); }
  catch (e) { throw new ApiError(0, { error: "NetworkError", detail: `the server did not answer (${e.message})`, field: null }, path); }
  if (resp.status === 204) return null;
  let data = null;
  const text = await resp.text();
  try { data = text ? JSON.parse(text) : null; } catch { data = { error: `HTTP ${resp.status}`, detail: text.slice(0, 300) }; }
  if (!resp.ok) throw new ApiError(resp.status, data, path);
  return data;
}

export function el(tag, attrs = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v === undefined || v === null || v === false) continue;
    if (k === "class") e.className = v; else if (k === "text") e.textContent = v;
    else if (k.startsWith("on")) e.addEventListener(k.slice(2), v);
    else if (k === "dataset") Object.assign(e.dataset, v); else e.setAttribute(k, v === true ? "" : v);
  }
  for (const c of children.flat()) if (c !== null && c !== undefined) e.append(c instanceof Node ? c : String(c));
  return e;
}

// A clear message for an API error (code, detail, the field it names), never a blank plot.
export function errorBox(err, context) {
  const box = el("div", { class: "error", role: "alert" });
  if (err instanceof ApiError) {
    box.append(el("strong", { text: context ? `${context}: ` : "" }), el("code", { text: err.code }), ` ${err.detail}`);
    if (err.field) box.append(" — field ", el("code", { class: "field", text: err.field }));
    box.dataset.error = err.code; if (err.field) box.dataset.field = err.field;
    if (err.status === 401 && !document.querySelector(".token-form")) box.append(tokenForm());  // one form a page
  } else {
    box.append(el("strong", { text: context ? `${context}: ` : "" }), String(err && err.message ? err.message : err));
  }
  return box;
}

// This server wants a bearer token: ask once, keep it for the tab (sessionStorage), reload.
function tokenForm() {
  const id = `token-${Math.random().toString(36).slice(2, 8)}`;
  const input = el("input", { id, type: "password", autocomplete: "off", size: 28 });
  const form = el("form", { class: "token-form" },
    el("p", { class: "login-hint" }, "This server needs an API token: log in with a token to see its data " +
      "(a read token shows it, saving needs a write token; it is kept for this browser tab only)."),
    el("label", { for: id }, "API token "), input, el("button", { type: "submit" }, "Use this token"));
  form.addEventListener("submit", (e) => {
    e.preventDefault();
    if (!input.value.trim()) return;
    sessionStorage.setItem(TOKEN_KEY, input.value.trim());
    location.reload();
  });
  return form;
}

export function showError(err, context, target) {
  const host = target || document.getElementById("messages");
  host.append(errorBox(err, context));
  if (!target) host.scrollIntoView({ block: "nearest" });
}

export function clearMessages() { document.getElementById("messages").replaceChildren(); }

export function fmt(x, digits = 5) {
  if (x === null || x === undefined || Number.isNaN(x)) return "–";
  const a = Math.abs(x);
  return (a !== 0 && (a < 1e-3 || a >= 1e6)) ? x.toExponential(digits - 1) : Number(x.toPrecision(digits)).toString();
}

export function table(columns, rows, attrs = {}) {
  const t = el("table", attrs);
  t.append(el("thead", {}, el("tr", {}, columns.map((c) => el("th", { scope: "col", text: c.label })))));
  const tb = el("tbody");
  for (const r of rows) tb.append(el("tr", r.__attrs || {}, columns.map((c) => {
    const v = c.get(r);
    return el("td", { class: c.num ? "num" : null }, v instanceof Node ? v : (c.num ? fmt(v) : (v ?? "–")));
  })));
  t.append(tb);
  return t;
}

const PLOT_CONFIG = { displaylogo: false, responsive: true, modeBarButtonsToRemove: ["toImage", "sendDataToCloud"] };

function csvOf(div) {
  const lines = ["trace,x,y"];
  for (const tr of div.data || []) {
    const xs = tr.x || [], ys = tr.y || [];
    const name = JSON.stringify(String(tr.name ?? ""));
    for (let i = 0; i < Math.max(xs.length, ys.length); i++) {
      if (xs[i] === null && ys[i] === null) continue;
      lines.push(`${name},${xs[i] ?? ""},${ys[i] ?? ""}`);
    }
  }
  return lines.join("\n") + "\n";
}

function download(href, filename) {
  const a = el("a", { href, download: filename }); document.body.append(a); a.click(); a.remove();
}

// A plot with PNG / SVG (Plotly.toImage) and CSV (its traces) downloads under it.
export async function plot(id, traces, layout, { filename } = {}) {
  const div = document.getElementById(id);
  const base = { margin: { l: 64, r: 20, t: 40, b: 56 }, font: { size: 12 }, legend: { orientation: "h", y: -0.3 } };
  const full = { ...base, ...layout };
  for (const [k, v] of Object.entries(full))  // Plotly.js 3 takes axis titles only as {text}
    if (/^[xy]axis\d*$/.test(k) && v && typeof v.title === "string") full[k] = { ...v, title: { text: v.title } };
  await Plotly.react(div, traces, full, PLOT_CONFIG);
  if (!div.dataset.downloads) {
    div.dataset.downloads = "1";
    const name = filename || id.replace(/^plot-/, "");
    const title = div.getAttribute("aria-label") || name;
    const bar = el("div", { class: "downloads", role: "group", "aria-label": `Download ${title}` },
      el("button", { type: "button", "aria-label": `Download ${title} as PNG`, onclick: async () =>
        download(await Plotly.toImage(div, { format: "png", width: 1000, height: 560 }), `${name}.png`) }, "PNG"),
      el("button", { type: "button", "aria-label": `Download ${title} as SVG`, onclick: async () =>
        download(await Plotly.toImage(div, { format: "svg", width: 1000, height: 560 }), `${name}.svg`) }, "SVG"),
      el("button", { type: "button", "aria-label": `Download the data of ${title} as CSV`, onclick: () =>
        download(URL.createObjectURL(new Blob([csvOf(div)], { type: "text/csv" })), `${name}.csv`) }, "CSV"));
    div.after(bar);
  }
  return div;
}

export function plotError(id, err, context) {
  const div = document.getElementById(id);
  if (window.Plotly) Plotly.purge(div);
  div.replaceChildren(errorBox(err, context));
  div.style.height = "auto";
}

// ---------------------------------------------------------------- design sessions

let sessionId = boot.session_id || null;

// A read-only view keeps every button that would store or delete something disabled,
// including ones a page enables later (data-writes marks them).
function lockWrites() {
  const lock = () => document.querySelectorAll("[data-writes]").forEach((b) => {
    if (!b.disabled) { b.disabled = true; b.title = "read-only shared link"; }
  });
  lock();
  new MutationObserver(lock).observe(document.body, { subtree: true, attributes: true, attributeFilter: ["disabled"], childList: true });
}

export function setupSession({ getState, applyState }) {
  const name = document.getElementById("session-name");
  const save = document.getElementById("session-save");
  const share = document.getElementById("session-share");
  const status = document.getElementById("session-status");
  if (boot.session_name) name.value = boot.session_name;
  if (boot.read_only) {
    document.getElementById("readonly-banner").hidden = false;
    for (const b of [save, share]) { b.disabled = true; b.title = "read-only shared link"; }
    name.readOnly = true;
    lockWrites();
  }
  save.addEventListener("click", async () => {
    status.textContent = "";
    const body = { name: name.value.trim() || `session ${new Date().toISOString().slice(0, 16)}`, state: getState() };
    try {
      if (boot.read_only) { await api("PUT", `/shared-sessions/${boot.share_token}`, body); return; }
      if (sessionId) { await api("PUT", `/sessions/${sessionId}`, body); }
      else { const r = await api("POST", "/sessions", body); sessionId = r.id; }
      name.value = body.name;
      const url = `/ui/sessions/${sessionId}`;
      status.replaceChildren("Saved: ", el("a", { href: url, id: "session-link", dataset: { sessionId: String(sessionId) } }, url));
    } catch (e) { showError(e, "Saving the session"); }
  });
  share.addEventListener("click", async () => {
    try {
      if (!sessionId) { showError(new Error("save the session first, then share it"), "Sharing"); return; }
      const r = await api("POST", `/sessions/${sessionId}/share`);
      const full = new URL(r.url, location.origin).href;
      status.replaceChildren("Read-only link: ", el("a", { href: r.url, id: "share-link" }, full));
    } catch (e) { showError(e, "Sharing the session"); }
  });
  if (boot.state) applyState(boot.state);
}
