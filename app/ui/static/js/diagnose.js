// The diagnosis page: pick a model, drop a measurement CSV (with its units), run the
// diagnosis; residual before/after per channel, effects with intervals, rejected
// candidates, b_max before/after, the stored augmented model.
import { api, boot, el, fmt, plot, setupSession, showError, table } from "./common.js";

const $ = (id) => document.getElementById(id);
let file = null, lastReport = null, lastMeasurement = null;
const LEN = { m: 1, mm: 1e-3, um: 1e-6 }, FORCE = { N: 1, kN: 1e3 };

function setFile(f) {
  file = f;
  $("drop-text").textContent = f ? `${f.name} (${f.size} bytes) — ready` : "Drop a CSV file here, or press Enter to choose one";
  if (f && !$("diag-name").value) $("diag-name").value = f.name.replace(/\.csv$/i, "");
  document.body.dataset.file = f ? f.name : "";
}

function paramText(params) {
  return Object.entries(params).map(([k, v]) => `${k} = ${typeof v === "number" ? fmt(v, 6) : Array.isArray(v) ? `[${v.length}]` : v}`).join(", ");
}
function ciText(conf) {
  return Object.entries(conf || {}).filter(([, c]) => c && !Array.isArray(c)).map(([k, c]) =>
    c.ci95_low !== undefined && c.ci95_low !== null ? `${k}: ${fmt(c.ci95_low, 5)} … ${fmt(c.ci95_high, 5)}` : `${k}: ± ${fmt(c.std, 3)}`).join("; ");
}

// G of the model in the measurement's units (length and force unit factors).
function factor(modelUnits, measUnits) {
  const lm = LEN[modelUnits.length || "m"] ?? 1, fm = FORCE[modelUnits.force || "N"] ?? 1;
  const lx = LEN[measUnits.length || "m"] ?? 1, fx = FORCE[measUnits.force || "N"] ?? 1;
  return (lm / lx) * (fx / fm);
}

async function residualPlots(modelId, augId, meas) {
  const model = await api("GET", `/models/${modelId}`);
  $("bmax-unit-note").textContent = `b_max in the model's force per length, ${model.units.force || "N"}/${model.units.length || "m"}.`;
  const shared = meas.channels.filter((c) => model.outputs.includes(c.output) && model.inputs.includes(c.input));
  const w = meas.omega_rad_s;
  const ids = [["before", modelId, model]];
  if (augId) ids.push(["after", augId, await api("GET", `/models/${augId}`)]);
  const mag = [], ph = [];
  for (const [when, id, m] of ids) {
    const fr = await api("POST", `/models/${id}/frequency-response`, { omega_rad_s: w, outputs: [...new Set(shared.map((c) => c.output))], inputs: [...new Set(shared.map((c) => c.input))] });
    const fa = factor(m.units, meas.units);
    for (const c of shared) {
      const g = fr.channels.find((x) => x.output === c.output && x.input === c.input);
      const dB = [], dp = [];
      for (let k = 0; k < w.length; k++) {
        const gr = g.real[k] * fa, gi = g.imag[k] * fa, mr = c.real[k], mi = c.imag[k];
        const den = mr * mr + mi * mi, qr = (gr * mr + gi * mi) / den, qi = (gi * mr - gr * mi) / den;
        dB.push(20 * Math.log10(Math.hypot(qr, qi))); dp.push(Math.atan2(qi, qr) * 180 / Math.PI);
      }
      const dash = when === "before" ? "dot" : "solid";
      mag.push({ x: w, y: dB, mode: "lines", name: `${c.output}/${c.input} ${when}`, line: { dash } });
      ph.push({ x: w, y: dp, mode: "lines", name: `${c.output}/${c.input} ${when}`, line: { dash } });
    }
  }
  await plot("plot-res-mag", mag, { title: { text: "Magnitude error model/measured (dB)" }, xaxis: { title: "ω (rad/s)", type: "log" }, yaxis: { title: "dB" } });
  await plot("plot-res-phase", ph, { title: { text: "Phase error model − measured (deg)" }, xaxis: { title: "ω (rad/s)", type: "log" }, yaxis: { title: "deg" } });
}

let modelUnits = null;
function showReport(rep, modelId) {
  $("diag-result").hidden = false;
  $("verdict").textContent = rep.verdict;
  const imp = rep.impact, u = modelUnits || {};
  const unit = ` ${u.force || "N"}/${u.length || "m"}` + (imp.b_max_channel ? ` (${imp.b_max_channel.output}/${imp.b_max_channel.input})` : "");
  $("bmax-before").textContent = imp.b_max_before === null ? `– (${imp.b_max_note})` : `${fmt(imp.b_max_before, 6)}${unit}`;
  $("bmax-after").textContent = imp.b_max_after === null ? `– (${imp.b_max_note || "no augmented model"})` : `${fmt(imp.b_max_after, 6)}${unit}`;
  $("effects").replaceChildren(rep.effects.length ? table([
    { label: "Effect", get: (e) => e.kind }, { label: "Parameters", get: (e) => paramText(e.parameters) },
    { label: "95 % intervals", get: (e) => ciText(e.confidence) }, { label: "p", num: true, get: (e) => e.p_value },
    { label: "Evidence", get: (e) => e.evidence },
  ], rep.effects.map((e) => ({ ...e, __attrs: { dataset: { kind: e.kind, params: JSON.stringify(e.parameters) } } })), { id: "effects-table" })
    : el("p", { id: "no-effects" }, "No effect: the residual is explained by the noise."));
  $("rejected").replaceChildren(rep.rejected.length ? table([
    { label: "Candidate", get: (e) => e.kind }, { label: "Round", get: (e) => e.round }, { label: "Parameters", get: (e) => paramText(e.parameters) },
    { label: "Score (BIC)", num: true, get: (e) => e.score }, { label: "p", num: true, get: (e) => e.p_value }, { label: "Reason", get: (e) => e.reason },
  ], rep.rejected, { id: "rejected-table" }) : el("p", {}, "None."));
  const before = rep.error_before.per_channel || [], after = rep.error_after.per_channel || [];
  $("channels").replaceChildren(table([
    { label: "Channel", get: (c) => `${c.output}/${c.input}` },
    { label: "NRMSE before", num: true, get: (c) => c.nrmse }, { label: "NRMSE after", num: true, get: (c) => (after.find((a) => a.output === c.output && a.input === c.input) || {}).nrmse },
    { label: "dB rms before", num: true, get: (c) => c.db_rms }, { label: "dB rms after", num: true, get: (c) => (after.find((a) => a.output === c.output && a.input === c.input) || {}).db_rms },
    { label: "phase rms before (deg)", num: true, get: (c) => c.phase_rms_deg }, { label: "phase rms after (deg)", num: true, get: (c) => (after.find((a) => a.output === c.output && a.input === c.input) || {}).phase_rms_deg },
  ], before));
  const aug = $("augmented");
  if (rep.augmented_model_id) {
    aug.replaceChildren("The augmented model (model + effects) is stored as ",
      el("a", { href: `/ui/models/${rep.augmented_model_id}`, id: "augmented-link", dataset: { modelId: String(rep.augmented_model_id) } }, `model ${rep.augmented_model_id}`), ". ",
      el("button", { type: "button", id: "discard-aug", "data-writes": true, onclick: async () => {
        try { await api("DELETE", `/models/${rep.augmented_model_id}`); aug.textContent = `Model ${rep.augmented_model_id} deleted.`; }
        catch (e) { showError(e, "Discarding the augmented model"); }
      } }, "Discard it"));
  } else aug.textContent = "Nothing was added, so no augmented model was stored.";
}

async function run(ev) {
  ev.preventDefault();
  const status = $("diag-status");
  const modelId = Number($("diag-model").value);
  if (!modelId) { showError(new Error("choose a model first"), "Model"); return; }
  if (!file) { showError(new Error("drop or choose a measurement CSV first"), "File"); return; }
  const units = { length: $("unit-length").value, force: $("unit-force").value, time: $("unit-time").value };
  const form = new FormData();
  form.append("file", file); form.append("name", $("diag-name").value || file.name); form.append("units", JSON.stringify(units));
  $("run-diag").disabled = true; document.body.dataset.diagnosed = "";
  try {
    status.textContent = "Uploading the measurement…";
    const m = await api("POST", "/measurements", form, { form: true });
    lastMeasurement = m.id;
    status.textContent = `Stored as measurement ${m.id}; diagnosing…`;
    const rep = await api("POST", `/models/${modelId}/diagnose`, { measurement_id: m.id });
    lastReport = rep;
    status.textContent = `Done (${fmt(rep.analysis.duration_ms / 1000, 3)} s).`;
    modelUnits = (await api("GET", `/models/${modelId}`)).units;
    showReport(rep, modelId);
    await residualPlots(modelId, rep.augmented_model_id, await api("GET", `/measurements/${m.id}`));
    document.body.dataset.diagnosed = "1";
  } catch (e) { status.textContent = ""; showError(e, "Diagnosis"); document.body.dataset.diagnosed = "error"; }
  finally { $("run-diag").disabled = false; }
}

async function main() {
  setupSession({
    getState: () => ({ page: "diagnose", model_id: Number($("diag-model").value) || null, measurement_id: lastMeasurement,
      analysis_id: lastReport ? lastReport.analysis.analysis_id : null,
      units: { length: $("unit-length").value, force: $("unit-force").value, time: $("unit-time").value } }),
    applyState: (st) => { pendingState = st; },
  });
  try {
    const models = await api("GET", "/models?limit=500");
    for (const m of models.items) $("diag-model").append(el("option", { value: m.id }, `${m.id}: ${m.name} (${m.n_states} states, ${Object.values(m.units).join("/")})`));
  } catch (e) { showError(e, "Listing models"); }
  const want = new URLSearchParams(location.search).get("model_id");
  if (want) $("diag-model").value = want;
  if (pendingState) {
    const st = pendingState;
    if (st.model_id) $("diag-model").value = String(st.model_id);
    for (const k of ["length", "force", "time"]) if (st.units && st.units[k]) $(`unit-${k}`).value = st.units[k];
    if (Number.isInteger(st.analysis_id) && st.model_id) {
      try {
        // the stored report (a read: a restored or shared view never runs the diagnosis again)
        const stored = await api("GET", `/analyses/${st.analysis_id}`);
        const rep = { ...stored.result, analysis: { analysis_id: stored.id, duration_ms: stored.duration_ms } };
        lastReport = rep; lastMeasurement = stored.measurement_id;
        modelUnits = (await api("GET", `/models/${st.model_id}`)).units;
        showReport(rep, st.model_id);
        await residualPlots(st.model_id, rep.augmented_model_id, await api("GET", `/measurements/${stored.measurement_id}`));
      } catch (e) { showError(e, "Restoring the diagnosis"); }
    }
  }
  const drop = $("drop");
  drop.addEventListener("dragover", (e) => { e.preventDefault(); drop.classList.add("over"); });
  drop.addEventListener("dragleave", () => drop.classList.remove("over"));
  drop.addEventListener("drop", (e) => { e.preventDefault(); drop.classList.remove("over"); if (e.dataTransfer.files.length) setFile(e.dataTransfer.files[0]); });
  drop.addEventListener("keydown", (e) => { if (e.target === drop && (e.key === "Enter" || e.key === " ")) { e.preventDefault(); $("diag-file").click(); } });
  $("diag-file").addEventListener("change", () => setFile($("diag-file").files[0] || null));
  $("diag-form").addEventListener("submit", run);
  document.body.dataset.ready = "1";
}
let pendingState = null;
main().catch((e) => showError(e, "The diagnosis page"));
