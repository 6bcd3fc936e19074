// The library: rigs, models with their lineage, measurements, sessions, analyses; search by name.
import { api, el, fmt, setupSession, showError, table } from "./common.js";

const $ = (id) => document.getElementById(id);
const data = { rigs: [], models: [], measurements: [], sessions: [], analyses: [] };

function lineage(m) {
  const parts = [];
  if (m.rig_id) parts.push(el("a", { href: `/ui/rigs/${m.rig_id}/design` }, `rig ${m.rig_id}`));
  if (m.parent_id) parts.push(el("a", { href: `/ui/models/${m.parent_id}` }, `model ${m.parent_id}`));
  if (m.measurement_id) parts.push(`measurement ${m.measurement_id}`);
  const span = el("span");
  parts.forEach((p, i) => { if (i) span.append(" + "); span.append(p); });
  span.append(parts.length ? ` → ${m.source}` : m.source);
  return span;
}

function render() {
  const q = $("search").value.trim().toLowerCase();
  const keep = (r) => !q || String(r.name || r.kind || "").toLowerCase().includes(q);
  $("rigs").replaceChildren(table([
    { label: "Id", get: (r) => r.id }, { label: "Name", get: (r) => r.name }, { label: "Version", get: (r) => r.version },
    { label: "Description", get: (r) => (r.description || "").slice(0, 120) },
    { label: "Open", get: (r) => el("a", { href: `/ui/rigs/${r.id}/design`, class: "design-link" }, "design page") },
  ], data.rigs.filter(keep), { id: "rigs-table" }));
  $("models").replaceChildren(table([
    { label: "Id", get: (m) => m.id }, { label: "Name", get: (m) => el("a", { href: `/ui/models/${m.id}` }, m.name) },
    { label: "States", get: (m) => m.n_states }, { label: "Inputs", get: (m) => m.inputs.join(", ") },
    { label: "Outputs", get: (m) => m.outputs.join(", ") }, { label: "Source and lineage", get: lineage },
    { label: "Synthesis", get: (m) => el("a", { href: `/ui/models/${m.id}/synthesize` }, "synthesize") },
  ], data.models.filter(keep), { id: "models-table" }));
  $("measurements").replaceChildren(table([
    { label: "Id", get: (m) => m.id }, { label: "Name", get: (m) => m.name },
    { label: "Channels", get: (m) => `${m.outputs.join(", ")} / ${m.inputs.join(", ")}` },
    { label: "ω range (rad/s)", get: (m) => `${fmt(m.omega_min_rad_s)} – ${fmt(m.omega_max_rad_s)}` },
    { label: "Points", get: (m) => m.points }, { label: "Units", get: (m) => Object.values(m.units).join(", ") },
  ], data.measurements.filter(keep), { id: "measurements-table" }));
  $("sessions").replaceChildren(table([
    { label: "Id", get: (s) => s.id }, { label: "Name", get: (s) => el("a", { href: s.url }, s.name) },
    { label: "Page", get: (s) => s.page }, { label: "Shared", get: (s) => (s.shared ? "yes" : "no") },
    { label: "Updated", get: (s) => s.updated_at.slice(0, 19).replace("T", " ") },
  ], data.sessions.filter(keep), { id: "sessions-table" }));
  $("analyses").replaceChildren(table([
    { label: "Id", get: (a) => a.id }, { label: "Kind", get: (a) => a.kind },
    { label: "Subject", get: (a) => [a.model_id && `model ${a.model_id}`, a.rig_id && `rig ${a.rig_id}`,
      a.measurement_id && `measurement ${a.measurement_id}`, a.controller_id && `controller ${a.controller_id}`].filter(Boolean).join(", ") },
    { label: "Time (ms)", num: true, get: (a) => a.duration_ms },
    { label: "Created", get: (a) => a.created_at.slice(0, 19).replace("T", " ") },
  ], data.analyses.filter(keep), { id: "analyses-table" }));
}

async function load() {
  const jobs = [["rigs", "/rigs?limit=500"], ["models", "/models?limit=500"], ["measurements", "/measurements?limit=500"],
    ["sessions", "/sessions?limit=500"], ["analyses", "/analyses?limit=500"]];
  await Promise.all(jobs.map(async ([key, path]) => {
    try { data[key] = (await api("GET", path)).items; }
    catch (e) { data[key] = []; showError(e, `Listing ${key}`); }
  }));
  render();
  document.body.dataset.ready = "1";
}

setupSession({ getState: () => ({ page: "library", search: $("search").value }),
  applyState: (st) => { if (typeof st.search === "string") $("search").value = st.search; } });
$("search").addEventListener("input", render);
$("new-seed-rig").addEventListener("click", async () => {
  try { const r = await api("POST", "/rigs", { preset: "seed-rig" }); location.href = `/ui/rigs/${r.id}/design`; }
  catch (e) { showError(e, "Adding the seed rig"); }
});
load();
